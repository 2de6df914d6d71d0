"""Cross-play over comparison directories that ``zacl table1`` did not write as one table.

``zacl table1`` checks every frozen policy against every response of its table once all are
done (:mod:`zacl.experiments.crossplay`). This script does the same over any
``METHOD/br-POLICY-R`` directories with an ``exploit.json``, e.g. over the two lanes of
``benchmarks/table1.sh`` while they are still running (their finished responses only),
and prints each policy's own figure (the strongest of its own responses, as the table
reports it) beside the cross-play's.

    python benchmarks/cross_br.py /work/runs/table1-15M-lane1 \\
        /work/runs/table1-15M-lane2 --out /work/runs/table1-cross

Writes ``cross.json`` and ``cross.md`` to ``--out``. Inference only; all responses must
share one network (the table's MLP).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np


def finished_responses(table_dirs, log=print):
    """{(method dir, policy): [response dirs]} of every best response with an exploit.json,
    less those being trained on now (``crossplay.matches_record``)."""
    from zacl.experiments.crossplay import matches_record

    out = {}
    for t in table_dirs:
        for d in sorted(glob.glob(os.path.join(t, "*", "br-*-*"))):
            if not os.path.isfile(os.path.join(d, "exploit.json")):
                continue
            if not matches_record(d):
                log(f"{d}: being trained on (or unreadable), left out")
                continue
            policy = os.path.basename(d).split("-")[1]
            out.setdefault((os.path.dirname(d), policy), []).append(d)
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
    if min(args.screen, args.top, args.chunk) < 1:
        ap.error("--screen, --top and --chunk must be >= 1")

    from zacl.experiments.crossplay import cross_play
    from zacl.experiments.responses import load_record, strongest
    from zacl.experiments.stats import bootstrap_ci

    found = finished_responses(args.tables)
    if not found:
        print(f"no finished best response under {', '.join(args.tables)}", file=sys.stderr)
        return 1
    dirs, targets, owns = [], [], []
    for (run_dir, policy), brs in found.items():
        targets.append((run_dir, policy, list(range(len(dirs), len(dirs) + len(brs)))))
        recs = [load_record(d) for d in brs]
        owns.append(strongest(recs)["max_br"])
        dirs += brs
    print(f"{len(dirs)} best responses against {len(targets)} frozen policies", flush=True)
    res = cross_play(dirs, targets, screen=args.screen, top=args.top, episodes=args.episodes,
                     chunk=args.chunk, log=lambda m: print(m, flush=True))

    rows, report = [], []
    for (run_dir, policy, _), own, c in zip(targets, owns, res, strict=True):
        method = os.path.basename(run_dir)
        cross = np.array([s["cross"] for s in c["per_seed"]])
        best = np.maximum(cross, own)
        lo, hi = bootstrap_ci(best)
        src = sorted({"/".join(s["by"].rsplit("[", 1)[0].split(os.sep)[-2:])
                      for s in c["per_seed"]})
        report.append({"method": method, "policy": policy, "frozen": c["frozen"],
                       "own": list(own), "cross": cross.tolist(), "per_seed": c["per_seed"],
                       "own_mean": float(np.mean(own)), "cross_mean": float(cross.mean()),
                       "max_mean": float(best.mean()), "max_ci": [lo, hi]})
        rows.append(f"| {method} | {policy} | {', '.join(f'{v:.1f}' for v in own)} | "
                    f"{', '.join(f'{v:.1f}' for v in cross)} | {best.mean():.1f} "
                    f"[{lo:.1f}, {hi:.1f}] | {', '.join(src)} |")
    md = ["# Every finished best response against every frozen policy", "",
          f"{len(dirs)} best responses (each with its seeds); screening {args.screen} "
          f"episodes per pair, the top {args.top} per policy and seed re-evaluated on "
          f"{args.episodes} fresh episodes. 'own': the strongest of the policy's own "
          "responses (the table's figure); 'cross': the best re-evaluated response of any "
          "method; 'max': the larger of the two per training seed, mean and 95% bootstrap "
          "CI over training seeds. Lower is better.", "",
          "| method | frozen | own, per training seed | cross, per training seed | "
          "max: mean [95% CI] | cross's best came from |",
          "|---|---|---|---|---|---|", *rows]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "cross.json"), "w") as fh:
        json.dump({"tables": [os.path.abspath(t) for t in args.tables], "screen": args.screen,
                   "top": args.top, "episodes": args.episodes, "responses": dirs,
                   "policies": report}, fh, indent=2)
    with open(os.path.join(args.out, "cross.md"), "w") as fh:
        fh.write("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
