"""Every finished best response of a comparison against every frozen policy of it.

A best response is trained against one frozen policy, but its return against any other
frozen policy of the same team bounds that policy's exploitability from below too (the
exploitability is a maximum over all responses). :func:`cross_play` plays every finished
response (each of its seeds) against every frozen policy (each training seed), so that a
policy's figure is checked against the strongest response anyone in the comparison
trained, not only against its own. No training; inference only.

Per frozen policy and training seed:

1. **screening**: every responder plays ``screen`` episodes against it;
2. the ``top`` best of the screening play ``episodes`` (>= 1000) fresh episodes (other
   keys than the screening's and than :func:`zacl.evaluation.exploit.exploit`'s), so the
   reported maximum is not the screening's luckiest draw;
3. ``cross`` is the best of those.

Before that, each responder is replayed against its own frozen policy with its
evaluation's keys: it must give the figure its ``exploit.json`` records (else
:class:`CrossPlayError`), which checks that the responders, their seeds and the frozen
policies are the ones the records were made with.

In Table 1 (``zacl table1``; Table 1's protocol, docs/zerosum.md) a comparison's
2026-12-18 cross-play found a PFSP prey whose own three responses reached 324 and an FSP
response 444: its own responses had all found a weaker exploit.
"""

from __future__ import annotations

import json
import os

import numpy as np

CROSS_KEY = 50_000
#: how close (relative, or absolute below 1) a replayed record must come to its figure
REPLAY_RTOL = 1e-3
#: the defaults of :func:`cross_play`, part of ``zacl table1``'s cache key
SCREEN, TOP, EPISODES = 200, 3, 1000


class CrossPlayError(RuntimeError):
    """A response replayed against its own frozen policy does not give its record."""


class Responders:
    """Every seed of every response in ``dirs`` (responder ``first[i] + s`` is seed ``s`` of
    response ``i``), stacked, with :meth:`play` to set them against a frozen side."""

    def __init__(self, dirs):
        import jax
        import jax.numpy as jnp

        from zacl.train import load_run, load_state

        params, self.names, self.recs, self.first = [], [], [], []
        self.trainer = self.br_team = None
        for d in dirs:
            with open(os.path.join(d, "exploit.json")) as fh:
                rec = json.load(fh)
            run = load_run(d)
            ts, meta = load_state(run)
            if int(meta.get("env_steps", -1)) != int(rec["br_steps"]):
                raise CrossPlayError(f"{d}: its checkpoint is at {meta.get('env_steps'):,} "
                                     f"steps, its record at {int(rec['br_steps']):,}: it is "
                                     "being trained on, not the response the record "
                                     "evaluated")
            b = run.env.team_names.index(rec["br_team"])
            if self.br_team is None:
                self.trainer, self.br_team = run.trainer, b
            elif b != self.br_team:
                raise CrossPlayError(f"{d}: responds as {rec['br_team']}, the others as "
                                     f"{run.env.team_names[self.br_team]}")
            seeds = ts.actor_params[b]
            self.first.append(len(self.names))
            self.recs.append(rec)
            for s in range(jax.tree.leaves(seeds)[0].shape[0]):
                params.append(jax.tree.map(lambda x, s=s: x[s], seeds))
                self.names.append(f"{d}[seed {s}]")
        self.stacked = jax.tree.map(lambda *x: jnp.stack(x), *params)

    def play(self, key, frozen_p, frozen_w, idx, n_ep):
        """(len(idx), n_ep) returns of responders ``idx`` against one seed's frozen side
        (params with a leading member axis, weights), which draws its member per episode
        as :func:`zacl.evaluation.exploit.exploit`'s evaluation does."""
        import jax
        import jax.numpy as jnp

        from zacl.evaluation.play import make_matchup

        total = len(idx) * n_ep
        w = np.asarray(frozen_w, np.float64)
        slots = jax.random.choice(jax.random.fold_in(key, 1), w.shape[0], (total,),
                                  p=jnp.asarray(w / w.sum()))
        fr = jax.tree.map(lambda x: x[slots], frozen_p)
        rows = jnp.repeat(jnp.asarray(idx), n_ep)
        br = jax.tree.map(lambda x: x[rows], self.stacked)
        pair = (br, fr) if self.br_team == 0 else (fr, br)
        ret = make_matchup(self.trainer, total)(key, *pair)
        return np.asarray(ret)[:, self.br_team].reshape(len(idx), n_ep)


def matches_record(d: str) -> bool:
    """Whether the response in ``d`` is the one its ``exploit.json`` evaluated: not locked
    by a process and its checkpoint at the record's step count (one being trained on
    further is not)."""
    from zacl.rundir import is_locked
    from zacl.train import load_run, read_checkpoint

    try:
        with open(os.path.join(d, "exploit.json")) as fh:
            rec = json.load(fh)
        _, meta = read_checkpoint(load_run(d))
    except (OSError, ValueError, RuntimeError):
        return False
    return not is_locked(d) and int(meta.get("env_steps", -1)) == int(rec["br_steps"])


def final_key(seed: int):
    """The key of the fresh re-evaluation against training seed ``seed`` (its screening
    uses ``fold_in(screen_key(seed), chunk start)``)."""
    import jax

    return jax.random.fold_in(screen_key(seed), 10_000)


def screen_key(seed: int):
    import jax

    return jax.random.PRNGKey(CROSS_KEY + 7 * seed)


def cross_play(br_dirs: list[str], targets: list[tuple[str, str, list[int]]],
               screen: int = SCREEN, top: int = TOP, episodes: int = EPISODES, chunk: int = 20,
               log=print) -> list[dict]:
    """Every response in ``br_dirs`` (best-response run directories with an
    ``exploit.json``) against every frozen policy in ``targets``: ``(run_dir, policy,
    own)`` with ``own`` the indices into ``br_dirs`` of that policy's own responses (each is
    replayed as a check, see the module docstring).

    Returns per target ``{"run", "policy", "frozen", "per_seed": [{"cross", "by", "top",
    "final", "screen"}]}``: per training seed the best fresh re-evaluation (``cross``), the
    responder (``DIR[seed s]``) that made it, the ``top`` responders re-evaluated (on
    :func:`final_key`, in that order, as one batch) with their ``final`` figures, and
    every responder's screening figure."""
    import jax

    from zacl.evaluation.exploit import EVAL_KEY, frozen_policy
    from zacl.train import load_run, load_state

    if episodes < 1000:
        raise ValueError(f"evaluate on at least 1000 episodes, got {episodes}")
    if screen < 1 or top < 1 or chunk < 1:
        raise ValueError("screen, top and chunk must be >= 1")
    if not br_dirs:
        raise ValueError("cross_play needs at least one best response")
    resp = Responders(br_dirs)
    names, recs, first, n_resp = resp.names, resp.recs, resp.first, len(resp.names)

    out = []
    for run_dir, policy, own in targets:
        run = load_run(run_dir)
        ts, _ = load_state(run)
        params, weights, label = frozen_policy(run, ts, 1 - resp.br_team, policy)
        per_seed = []
        for s in range(weights.shape[0]):
            fp = jax.tree.map(lambda x, s=s: x[s], params)
            fw = np.asarray(weights[s], np.float64)
            for i in own:
                rec = recs[i]
                if s >= len(rec["per_seed"]):
                    raise CrossPlayError(f"{br_dirs[i]}: has {len(rec['per_seed'])} seeds, "
                                         f"{run_dir} more")
                got = float(resp.play(jax.random.PRNGKey(EVAL_KEY + s), fp, fw,
                                      [first[i] + s], int(rec["episodes_per_seed"])).mean())
                want = float(rec["per_seed"][s])
                if abs(got - want) > REPLAY_RTOL * max(1.0, abs(want)):
                    raise CrossPlayError(
                        f"{names[first[i] + s]}: replayed against its own frozen policy it "
                        f"returns {got:.3f}, its record says {want:.3f}: the responders or the "
                        "frozen policies are not the ones evaluated")
            scr = np.concatenate([
                resp.play(jax.random.fold_in(screen_key(s), c), fp, fw,
                          list(range(c, min(c + chunk, n_resp))), screen)
                for c in range(0, n_resp, chunk)]).mean(axis=1)
            best_k = np.argsort(-scr, kind="stable")[:top]
            final = resp.play(final_key(s), fp, fw, list(best_k), episodes).mean(axis=1)
            b = int(np.argmax(final))
            per_seed.append({"cross": float(final[b]), "by": names[int(best_k[b])],
                             "top": [names[int(i)] for i in best_k],
                             "final": final.tolist(), "screen": scr.tolist()})
            log(f"  cross-play: {run_dir} ({policy}) seed {s}: {final[b]:.1f} by "
                f"{names[int(best_k[b])]}")
        out.append({"run": run_dir, "policy": policy, "frozen": label, "per_seed": per_seed})
    return out


def record_key(rec: dict) -> list:
    """What identifies a finished response for a cache of cross-play results."""
    return [rec["frozen_sha256"], int(rec["br_steps"]), [float(v) for v in rec["per_seed"]],
            int(rec["config"]["seed"])]


__all__ = ["CrossPlayError", "Responders", "cross_play", "final_key", "matches_record",
           "record_key", "screen_key"]
