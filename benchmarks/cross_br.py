"""Every finished best response of a comparison against every frozen policy of it.

A best response is trained against one frozen policy, but its return against any other
frozen policy of the same team is also a lower bound on that policy's exploitability
(exploitability is a maximum over all responses). This script plays every finished
response (every ``METHOD/br-POLICY-R`` with an ``exploit.json``, each of its seeds) against
every frozen policy (each method's latest policy and/or mixture, each training seed), so
that each frozen policy's figure can be checked against the strongest response anyone
trained, not only against its own.

Protocol, per frozen policy and training seed:

1. screening: every response (all methods, all response seeds, all training seeds' copies)
   plays ``--screen`` episodes against it;
2. the ``--top`` best of the screening play ``--episodes`` (>= 1000) fresh episodes (other
   keys), so the reported maximum is not the screening's luckiest draw;
3. "cross" is the best of those; "own" is the table's figure (the strongest of the
   policy's own responses, from their ``exploit.json``, 1000 episodes each).

A cross figure well above the own one says the policy's own responses were weak (the
table's number is a loose lower bound); close to it, that they were about as strong as
any response trained in the comparison.

    PYTHONPATH=/work/t1-code python benchmarks/cross_br.py /work/runs/table1-15M-lane1 \\
        /work/runs/table1-15M-lane2 --out /work/runs/table1-cross

Writes ``cross.json`` and ``cross.md`` to ``--out`` and prints the table. Inference only
(no training); all responses must share one network (the table's MLP).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np


def _finished_responses(table_dirs):
    """[(method, policy, r, dir)] of every best response with an exploit.json."""
    out = []
    for t in table_dirs:
        for d in sorted(glob.glob(os.path.join(t, "*", "br-*-*"))):
            if not os.path.isfile(os.path.join(d, "exploit.json")):
                continue
            method = os.path.basename(os.path.dirname(d))
            _, policy, r = os.path.basename(d).split("-")
            out.append((method, policy, int(r), d))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tables", nargs="+", help="comparison directories (METHOD/br-POLICY-R)")
    ap.add_argument("--out", required=True, help="where cross.json and cross.md go")
    ap.add_argument("--screen", type=int, default=200, help="screening episodes per pair")
    ap.add_argument("--top", type=int, default=3, help="responses re-evaluated per policy")
    ap.add_argument("--episodes", type=int, default=1000, help="final episodes (>= 1000)")
    ap.add_argument("--chunk", type=int, default=20, help="responses per screening call")
    args = ap.parse_args(argv)
    if args.episodes < 1000:
        ap.error("--episodes must be >= 1000")
    if args.screen < 1 or args.top < 1 or args.chunk < 1:
        ap.error("--screen, --top and --chunk must be >= 1")

    import jax
    import jax.numpy as jnp

    from zacl.evaluation.exploit import frozen_policy
    from zacl.evaluation.play import make_matchup
    from zacl.experiments.responses import strongest
    from zacl.experiments.stats import bootstrap_ci
    from zacl.train import load_run, load_state

    found = _finished_responses(args.tables)
    if not found:
        print(f"no finished best response under {', '.join(args.tables)}", file=sys.stderr)
        return 1

    # The responders: every seed of every finished response (the responding team's actor).
    resp_params, resp_names, trainer, br_team, frozen_team = [], [], None, None, None
    targets = {}  # (method, policy) -> (method dir, [exploit records])
    for method, policy, r, d in found:
        rec = json.load(open(os.path.join(d, "exploit.json")))
        run = load_run(d)
        ts, _ = load_state(run)
        names = run.env.team_names
        b = names.index(rec["br_team"])
        if br_team is None:
            trainer, br_team, frozen_team = run.trainer, b, 1 - b
        elif b != br_team:
            raise SystemExit(f"{d}: responds as {rec['br_team']}, the others as "
                             f"{names[br_team]}")
        seeds = ts.actor_params[b]
        n = jax.tree.leaves(seeds)[0].shape[0]
        for s in range(n):
            resp_params.append(jax.tree.map(lambda x, s=s: x[s], seeds))
            resp_names.append(f"{method}/br-{policy}-{r}[seed {s}]")
        targets.setdefault((method, policy), (os.path.dirname(d), [], []))
        targets[(method, policy)][1].append(rec)
        targets[(method, policy)][2].append(len(resp_names) - n)  # its seed 0's index
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *resp_params)
    n_resp = len(resp_names)
    print(f"{n_resp} responders ({len(found)} best responses) against "
          f"{len(targets)} frozen policies")

    def play_against(key, frozen_p, frozen_w, idx, episodes):
        """Returns (len(idx), episodes): responders idx vs the frozen mixture (one seed)."""
        k = len(idx)
        total = k * episodes
        play = make_matchup(trainer, total)
        cap = frozen_w.shape[0]
        slots = jax.random.choice(jax.random.fold_in(key, 1), cap, (total,),
                                  p=jnp.asarray(frozen_w / frozen_w.sum()))
        fr = jax.tree.map(lambda x: x[slots], frozen_p)
        rows = jnp.repeat(jnp.asarray(idx), episodes)
        br = jax.tree.map(lambda x: x[rows], stacked)
        pair = (br, fr) if br_team == 0 else (fr, br)
        return np.asarray(play(key, *pair))[:, br_team].reshape(k, episodes)

    rows, report = [], []
    worst_replay = 0.0
    for (method, policy), (mdir, recs, first) in targets.items():
        run = load_run(mdir)
        ts, _ = load_state(run)
        params, weights, label = frozen_policy(run, ts, frozen_team, policy)
        seeds = weights.shape[0]
        own = strongest(recs)["max_br"]
        per_seed = []
        for s in range(seeds):
            fp = jax.tree.map(lambda x, s=s: x[s], params)
            fw = np.asarray(weights[s], np.float64)
            # the plumbing check: each own response replayed with its evaluation's keys
            # (zacl.evaluation.exploit) must give its recorded figure
            for rec, i0 in zip(recs, first, strict=True):
                got = play_against(jax.random.PRNGKey(20_000 + s), fp, fw, [i0 + s],
                                   int(rec["episodes_per_seed"])).mean()
                worst_replay = max(worst_replay, abs(float(got) - rec["per_seed"][s]))
                if abs(float(got) - rec["per_seed"][s]) > 1e-3 * max(1.0, abs(got)):
                    raise SystemExit(f"{resp_names[i0 + s]}: replayed against its own "
                                     f"frozen policy it returns {got:.3f}, its record says "
                                     f"{rec['per_seed'][s]:.3f}: the responders or the "
                                     "frozen policies are not the ones evaluated")
            key = jax.random.PRNGKey(50_000 + 7 * s)
            screen = np.concatenate([
                play_against(jax.random.fold_in(key, c), fp, fw,
                             list(range(c, min(c + args.chunk, n_resp))), args.screen)
                for c in range(0, n_resp, args.chunk)]).mean(axis=1)
            top = np.argsort(-screen)[:args.top]
            final = play_against(jax.random.fold_in(key, 10_000), fp, fw, list(top),
                                 args.episodes).mean(axis=1)
            best = int(np.argmax(final))
            per_seed.append({"cross": float(final[best]),
                             "by": resp_names[int(top[best])],
                             "own": float(own[s]),
                             "screen_top": {resp_names[int(i)]: float(screen[i])
                                            for i in top}})
            print(f"  {method} ({policy}) seed {s}: own {own[s]:.1f}, cross "
                  f"{final[best]:.1f} by {resp_names[int(top[best])]}", flush=True)
        cross = np.array([p["cross"] for p in per_seed])
        own_v = np.array([p["own"] for p in per_seed])
        lo, hi = bootstrap_ci(np.maximum(cross, own_v))
        report.append({"method": method, "policy": policy, "frozen": label,
                       "per_seed": per_seed, "own_mean": float(own_v.mean()),
                       "cross_mean": float(cross.mean()),
                       "max_mean": float(np.maximum(cross, own_v).mean()),
                       "max_ci": [float(lo), float(hi)]})
        rows.append(f"| {method} | {policy} | {', '.join(f'{v:.1f}' for v in own_v)} | "
                    f"{', '.join(f'{v:.1f}' for v in cross)} | "
                    f"{np.maximum(cross, own_v).mean():.1f} [{lo:.1f}, {hi:.1f}] | "
                    f"{', '.join(sorted({p['by'].split('[')[0] for p in per_seed}))} |")

    print(f"own records replayed: largest difference {worst_replay:.2g}")
    md = ["# Every finished best response against every frozen policy", "",
          f"{n_resp} responders ({len(found)} best responses x their seeds); screening "
          f"{args.screen} episodes per pair, the top {args.top} per policy and seed "
          f"re-evaluated on {args.episodes} fresh episodes. 'own': the strongest of the "
          "policy's own responses (the table's figure); 'cross': the best re-evaluated "
          "responder of any method; 'max': the larger of the two per training seed, mean "
          "and 95% bootstrap CI over training seeds. Lower is better.", "",
          "| method | frozen | own, per training seed | cross, per training seed | "
          "max: mean [95% CI] | cross's best came from |",
          "|---|---|---|---|---|---|", *rows]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "cross.json"), "w") as fh:
        json.dump({"tables": [os.path.abspath(t) for t in args.tables],
                   "screen": args.screen, "top": args.top, "episodes": args.episodes,
                   "responders": resp_names, "replay_max_diff": worst_replay,
                   "policies": report}, fh, indent=2)
    with open(os.path.join(args.out, "cross.md"), "w") as fh:
        fh.write("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
