"""Put back the earlier-budget records of best responses trained on before they were kept.

Until 2026-12-24 a best response trained on to a larger budget (``--br-max-mult``)
overwrote its ``exploit.json``, so its evaluation at the smaller budget was lost from the
run directory; since then it is kept as ``exploit-STEPS.json``
(:data:`zacl.evaluation.exploit.EARLIER_FILE`) and counts where it is the better figure
(:func:`zacl.experiments.responses.with_earlier`). The records kept in ``results/``
(``benchmarks/keep_results.py``) were committed at each budget, so the overwritten ones
are in git's history: this writes every committed version of each ``exploit.json`` under
``results/`` whose budget is smaller than the current one's, against the same frozen
policies (``frozen_sha256``) and with the same settings, beside it as
``exploit-STEPS.json`` (one per budget, the last committed version of it). It never
overwrites a file; ``--dry-run`` lists what it would write.

    python benchmarks/earlier_from_git.py [--into results] [--dry-run]

Then ``keep_results.py restore`` copies them into the runs folder (where missing).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from zacl.evaluation.exploit import EARLIER_FILE, EXPLOIT_FILE

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", ROOT, *args], check=True, capture_output=True,
                          text=True).stdout


def earlier_versions(rel: str) -> dict[int, dict]:
    """{budget: record} of the committed versions of ``rel`` (relative to the repository)
    that are earlier budgets of its current version: the last committed one per budget."""
    with open(os.path.join(ROOT, rel)) as f:
        now = json.load(f)
    found: dict[int, dict] = {}
    for commit in _git("log", "--format=%H", "--", rel).split():  # newest first
        try:
            rec = json.loads(_git("show", f"{commit}:{rel}"))
        except (subprocess.CalledProcessError, ValueError):
            continue  # deleted in that commit, or not a record
        steps = int(rec.get("br_steps", 0))
        if steps < int(now["br_steps"]) and steps not in found and \
                rec.get("frozen_sha256") == now.get("frozen_sha256") and \
                rec.get("config") == now.get("config") and \
                len(rec["per_seed"]) == len(now["per_seed"]):  # as with_earlier counts them
            found[steps] = rec
    return found


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--into", default=os.path.join(ROOT, "results"),
                    help="the kept results (default: results/)")
    ap.add_argument("--dry-run", action="store_true", help="list, write nothing")
    a = ap.parse_args(argv)
    rel_root = os.path.relpath(os.path.abspath(a.into), ROOT)
    paths = [p for p in _git("ls-files", "--", rel_root).split()
             if os.path.basename(p) == EXPLOIT_FILE]
    wrote = 0
    for rel in paths:
        for steps, rec in sorted(earlier_versions(rel).items()):
            dst = os.path.join(ROOT, os.path.dirname(rel), EARLIER_FILE.format(steps=steps))
            if os.path.exists(dst):
                continue
            mean = sum(rec["per_seed"]) / len(rec["per_seed"])
            print(f"{os.path.relpath(dst, ROOT)}: {steps:,} steps, per training seed "
                  + ", ".join(f"{v:.1f}" for v in rec["per_seed"]) + f" (mean {mean:.1f})")
            if not a.dry_run:
                with open(dst + ".tmp", "w") as f:
                    json.dump(rec, f, indent=2)
                os.replace(dst + ".tmp", dst)
            wrote += 1
    print(f"{wrote} earlier record(s) " + ("found" if a.dry_run else "written"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
