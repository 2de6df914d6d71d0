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

#: the evaluation keys of :func:`zacl.evaluation.exploit.exploit` (seed s: 20000 + s)
EXPLOIT_KEY = 20_000
CROSS_KEY = 50_000


class CrossPlayError(RuntimeError):
    """A response replayed against its own frozen policy does not give its record."""


def _load_responders(br_dirs):
    import jax

    from zacl.train import load_run, load_state

    params, names, recs, first, trainer, br_team = [], [], [], [], None, None
    for d in br_dirs:
        with open(os.path.join(d, "exploit.json")) as fh:
            rec = json.load(fh)
        run = load_run(d)
        ts, _ = load_state(run)
        b = run.env.team_names.index(rec["br_team"])
        if br_team is None:
            trainer, br_team = run.trainer, b
        elif b != br_team:
            raise CrossPlayError(f"{d}: responds as {rec['br_team']}, the others as "
                                 f"{run.env.team_names[br_team]}")
        seeds = ts.actor_params[b]
        first.append(len(names))
        recs.append(rec)
        for s in range(jax.tree.leaves(seeds)[0].shape[0]):
            params.append(jax.tree.map(lambda x, s=s: x[s], seeds))
            names.append(f"{d}[seed {s}]")
    stacked = jax.tree.map(lambda *x: jax.numpy.stack(x), *params)
    return stacked, names, recs, first, trainer, br_team


def cross_play(br_dirs: list[str], targets: list[tuple[str, str, list[int]]],
               screen: int = 200, top: int = 3, episodes: int = 1000, chunk: int = 20,
               log=print) -> list[dict]:
    """Every response in ``br_dirs`` (best-response run directories with an
    ``exploit.json``) against every frozen policy in ``targets``: ``(run_dir, policy,
    own)`` with ``own`` the indices into ``br_dirs`` of that policy's own responses (each is
    replayed as a check, see the module docstring).

    Returns per target ``{"run", "policy", "frozen", "per_seed": [{"cross", "by",
    "screen_top"}]}``: per training seed the best fresh re-evaluation and which responder
    (``DIR[seed s]``) made it."""
    import jax
    import jax.numpy as jnp

    from zacl.evaluation.exploit import frozen_policy
    from zacl.evaluation.play import make_matchup
    from zacl.train import load_run, load_state

    if episodes < 1000:
        raise ValueError(f"evaluate on at least 1000 episodes, got {episodes}")
    if screen < 1 or top < 1 or chunk < 1:
        raise ValueError("screen, top and chunk must be >= 1")
    if not br_dirs:
        raise ValueError("cross_play needs at least one best response")
    stacked, names, recs, first, trainer, br_team = _load_responders(br_dirs)
    n_resp = len(names)

    def play_against(key, frozen_p, frozen_w, idx, n_ep):
        """(len(idx), n_ep) returns of responders ``idx`` against one seed's frozen side,
        which draws its member per episode as exploit's evaluation does."""
        total = len(idx) * n_ep
        slots = jax.random.choice(jax.random.fold_in(key, 1), frozen_w.shape[0], (total,),
                                  p=jnp.asarray(frozen_w / frozen_w.sum()))
        fr = jax.tree.map(lambda x: x[slots], frozen_p)
        rows = jnp.repeat(jnp.asarray(idx), n_ep)
        br = jax.tree.map(lambda x: x[rows], stacked)
        pair = (br, fr) if br_team == 0 else (fr, br)
        ret = make_matchup(trainer, total)(key, *pair)
        return np.asarray(ret)[:, br_team].reshape(len(idx), n_ep)

    out = []
    for run_dir, policy, own in targets:
        run = load_run(run_dir)
        ts, _ = load_state(run)
        params, weights, label = frozen_policy(run, ts, 1 - br_team, policy)
        per_seed = []
        for s in range(weights.shape[0]):
            fp = jax.tree.map(lambda x, s=s: x[s], params)
            fw = np.asarray(weights[s], np.float64)
            for i in own:
                rec = recs[i]
                if s >= len(rec["per_seed"]):
                    raise CrossPlayError(f"{br_dirs[i]}: has {len(rec['per_seed'])} seeds, "
                                         f"{run_dir} more")
                got = float(play_against(jax.random.PRNGKey(EXPLOIT_KEY + s), fp, fw,
                                         [first[i] + s], int(rec["episodes_per_seed"])).mean())
                want = float(rec["per_seed"][s])
                if abs(got - want) > 1e-3 * max(1.0, abs(want)):
                    raise CrossPlayError(
                        f"{names[first[i] + s]}: replayed against its own frozen policy it "
                        f"returns {got:.3f}, its record says {want:.3f}: the responders or the "
                        "frozen policies are not the ones evaluated")
            key = jax.random.PRNGKey(CROSS_KEY + 7 * s)
            scr = np.concatenate([
                play_against(jax.random.fold_in(key, c), fp, fw,
                             list(range(c, min(c + chunk, n_resp))), screen)
                for c in range(0, n_resp, chunk)]).mean(axis=1)
            best_k = np.argsort(-scr, kind="stable")[:top]
            final = play_against(jax.random.fold_in(key, 10_000), fp, fw, list(best_k),
                                 episodes).mean(axis=1)
            b = int(np.argmax(final))
            per_seed.append({"cross": float(final[b]), "by": names[int(best_k[b])],
                             "screen_top": {names[int(i)]: float(scr[i]) for i in best_k}})
            log(f"  cross-play: {run_dir} ({policy}) seed {s}: {final[b]:.1f} by "
                f"{names[int(best_k[b])]}")
        out.append({"run": run_dir, "policy": policy, "frozen": label, "per_seed": per_seed})
    return out


def record_key(rec: dict) -> list:
    """What identifies a finished response for a cache of cross-play results."""
    return [rec["frozen_sha256"], int(rec["br_steps"]), [float(v) for v in rec["per_seed"]],
            int(rec["config"]["seed"])]


__all__ = ["CrossPlayError", "cross_play", "record_key"]
