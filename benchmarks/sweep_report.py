"""The tuning sweeps' table (benchmarks/sweeps.sh) for docs/zerosum.md.

    python benchmarks/sweep_report.py [RUNS_DIR]     # default /work/runs

Per family (RUNS_DIR/sweep-FAMILY, a `zacl compare` whose first method is the current
default) it prints every setting's strongest-best-response exploitability of the prey
(mean over training seeds [95% bootstrap interval]; lower is better), its difference from
the default with the interval, and the pick. The rule, the same for every method: a setting
replaces the default only when it is the lowest and better than the default beyond noise
(its 95% interval and the default's lie apart, `stats.verdict`); otherwise the default
stays ("tied" is not evidence for a change). Families still running are reported as far as they got.
"""

from __future__ import annotations

import json
import os
import sys

from zacl.experiments.compare import collect, parse_method, pick_setting
from zacl.experiments.responses import difference, trained_on_text
from zacl.experiments.stats import p_text

FAMILIES = ("zacl", "rnad", "fsp", "pfsp", "psro")


def default_values(out: str, default: str, knobs: list[str]) -> str:
    """``(default: k=v, ...)``: the knobs' values the default setting was trained with, read
    from its snapshot's config (so the row keeps its meaning after a default changes);
    ``(default)`` where no snapshot config is at hand (e.g. records restored from results/)."""
    import glob

    for path in sorted(glob.glob(os.path.join(out, default, "at-*", "config.json"))):
        with open(path) as f:
            cfg = json.load(f).get("config", {})
        if all(k in cfg for k in knobs):
            return "(default: " + ", ".join(f"{k}={cfg[k]}" for k in knobs) + ")"
    return "(default)"


def family_table(out: str) -> list[str]:
    result = collect(out)  # reads every finished best response, rewrites compare.md
    spec = result["spec"]
    names = [parse_method(m) for m in spec["methods"]]
    rows = {r["method"]: r for r in result["rows"] if r["steps"] == max(
        q["steps"] for q in result["rows"])} if result["rows"] else {}
    default = names[0][0]
    knobs = list(dict.fromkeys(o.split("=")[0] for _, _, over in names for o in over))
    lines = []
    for name, _algo, over in names:
        r = rows.get(name)
        setting = ", ".join(over) or default_values(out, default, knobs)
        if r is None:
            lines.append(f"| {name} | {setting} | not measured yet | | | |")
            continue
        d = None if name == default or default not in rows else \
            difference(r["max_br"], rows[default]["max_br"], (name, default))
        diff = "" if d is None else \
            f"{d['diff']:+.1f} [{d['diff_ci'][0]:+.1f}, {d['diff_ci'][1]:+.1f}] " \
            f"(p {p_text(d['welch_p'])}) {d['verdict']}"
        lines.append(f"| {name} | {setting} | {r['max_mean']:.1f} [{r['max_ci'][0]:.1f}, "
                     f"{r['max_ci'][1]:.1f}] | {r['br_seeds_done']}/{spec['br_seeds']} | "
                     f"{r['still_improving']} | {diff} |")
    pick, why = pick_setting(result, default)
    lines.append(f"\nPick: **{pick}** ({why}).")
    return lines


def main(argv: list[str]) -> int:
    runs = argv[1] if len(argv) > 1 else "/work/runs"
    for fam in FAMILIES:
        out = os.path.join(runs, f"sweep-{fam}")
        print(f"\n### {fam}\n")
        if not os.path.isfile(os.path.join(out, "compare-spec.json")):
            print("not started")
            continue
        with open(os.path.join(out, "compare-spec.json")) as f:
            spec = json.load(f)
        print(f"{spec['seeds']} seeds x {spec['steps']:,} steps; {spec['br_seeds']} best "
              f"responses per run at {spec['br_mult']:g}x its budget"
              f"{trained_on_text(spec)}.\n")
        print("| setting | overrides | exploitability [95% CI] | BRs | still improving | "
              "minus default [95% CI] |")
        print("|---|---|---|---|---|---|")
        print("\n".join(family_table(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
