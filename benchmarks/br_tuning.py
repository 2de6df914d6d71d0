"""How strong is the best response? A study of its settings against one frozen prey.

    python benchmarks/br_tuning.py run --lane 1|2 [--runs /work/runs]   # train (resumable)
    python benchmarks/br_tuning.py report [--runs /work/runs]           # table + figure
    python benchmarks/br_tuning.py protocols [--runs /work/runs]        # old vs new, ablations

Every exploitability figure in zacl is the return of a best response (MAPPO, the run's
network, no curriculum) trained against a frozen team. If the response is too weak the
figure measures the response's budget, not the frozen policy. This study trains best
responses with several settings against the same frozen prey (3 training seeds, one
response each, seeds as `zacl ablate`'s first response) for the same number of env steps,
and reports each one's evaluated return (mean over the 3 seeds, 95% bootstrap interval),
whether its training curve was still rising at the end, and its wall time. The frozen run
is RUNS/abl-metric/variance/at-2000000 (ZACL, 2M steps, 3 seeds: `benchmarks/ablations.sh`).

Lanes: run lane 1 and lane 2 side by side, one per core. Interrupt with Ctrl-C (each
response checkpoints) and run the same command again to continue.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

FROZEN = "abl-metric/variance/at-2000000"
STEPS = 4_000_000  # 2x the frozen run's training, as `zacl ablate --br-mult 2`
#: name -> --set overrides of the best response's config (each spelled out in full, so the
#: study means the same whatever predator-prey's best-response defaults are now)
VARIANTS = {
    "train-defaults": ["minibatches=2", "lr=5e-4"],  # the training's (the old default)
    "mb8": ["minibatches=8", "lr=5e-4"],
    "mb8-lr1e-3": ["minibatches=8", "lr=1e-3"],
    "mb16-lr1e-3": ["minibatches=16", "lr=1e-3"],
    "mb8-lr2e-3": ["minibatches=8", "lr=2e-3"],
    "ep8-mb8-lr1e-3": ["epochs=8", "minibatches=8", "lr=1e-3"],
}
LANES = {1: ["mb8", "mb16-lr1e-3", "ep8-mb8-lr1e-3"],
         2: ["train-defaults", "mb8-lr1e-3", "mb8-lr2e-3"]}


def run(runs: str, lane: int, steps: int) -> None:
    from zacl.experiments.responses import best_response, br_seed
    from zacl.train import load_run

    frozen = os.path.join(runs, FROZEN)
    if not os.path.isfile(os.path.join(frozen, "checkpoint.npz")):
        sys.exit(f"{frozen}: no trained run there (benchmarks/ablations.sh makes it)")
    seed = br_seed(load_run(frozen).cfg.seed, 0)
    for name in LANES[lane]:
        out = os.path.join(runs, "br-tuning", name)
        os.makedirs(os.path.dirname(out), exist_ok=True)
        rec = best_response(frozen, "prey", steps, out, seed, overrides=VARIANTS[name],
                            progress=False, what=f"best response {name}: {VARIANTS[name]}")
        print(f"{name}: {rec['br_return_mean']:.1f} ({rec['wall_s']:.0f} s)", flush=True)


def report(runs: str) -> None:
    from zacl.experiments.stats import bootstrap_ci

    rows, curves = [], {}
    for name, over in VARIANTS.items():
        path = os.path.join(runs, "br-tuning", name, "exploit.json")
        if not os.path.isfile(path):
            rows.append(f"| {name} | {', '.join(over)} | not run yet | | | | |")
            continue
        with open(path) as f:
            r = json.load(f)
        per = np.array(r["per_seed"])
        lo, hi = bootstrap_ci(per)
        c = np.array(r["curve"])
        half = c[np.searchsorted(c[:, 0], c[-1, 0] / 2), 1]
        curves[name] = c
        rows.append(f"| {name} | {', '.join(over)} | {per.mean():.1f} "
                    f"[{lo:.1f}, {hi:.1f}] | {', '.join(f'{x:.0f}' for x in per)} | "
                    f"{half:.0f} -> {c[-1, 1]:.0f} | {r['still_improving']} | "
                    f"{r['wall_s'] / 60:.1f} |")
    print(f"Best responses (predator) to the frozen prey of {FROZEN}, {STEPS:,} steps each:\n")
    print("| variant | settings | evaluated return, mean [95% CI] | per seed | training "
          "return at half -> end | still improving | wall min |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    if curves:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4.2))
        for name, c in curves.items():
            ax.plot(c[:, 0] / 1e6, c[:, 1], label=name)
        ax.set_xlabel("best-response env steps (M)")
        ax.set_ylabel("predator training return (mean of 3 seeds)")
        ax.set_title(f"Best responses to the prey of {FROZEN}")
        ax.legend()
        ax.grid(alpha=0.3)
        out = os.path.join(runs, "br-tuning", "curves.png")
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        print(f"\nfigure: {out}")


def protocols(runs: str) -> None:
    """Old against new settings wherever a comparison has both: every best response that was
    moved aside (``superseded-br-R``, trained with the old settings) beside its replacement
    (``br-R``), compared by their training return at the old one's last step (the new one's
    curve read at that step; it may have trained on further)."""
    import glob

    rows = []
    for old in sorted(glob.glob(os.path.join(runs, "abl-*", "*", "at-*", "superseded-br-*",
                                             "exploit.json"))):
        new = os.path.join(os.path.dirname(os.path.dirname(old)), os.path.basename(
            os.path.dirname(old))[len("superseded-"):], "metrics.jsonl")
        if not os.path.isfile(new) or os.path.islink(os.path.dirname(os.path.dirname(
                os.path.dirname(old)))):
            continue
        with open(old) as f:
            a = np.array(json.load(f)["curve"])
        with open(new) as f:
            b = np.array([(r["env_steps"], r["predator_return"]) for r in map(json.loads, f)
                          if r])
        end = a[-1, 0]
        if b[-1, 0] < end:
            continue  # the new one has not got that far yet
        at = b[np.searchsorted(b[:, 0], end), 1]
        rows.append((os.path.relpath(os.path.dirname(old), runs), end, a[-1, 1], at))
    print("\nOld (lr 5e-4, 2 minibatches) against new (lr 1e-3, 16 minibatches) settings, "
          "training return at the old one's budget:\n")
    print("| best response | steps | old | new | new / old |\n|---|---|---|---|---|")
    for name, end, x, y in rows:
        print(f"| {name} | {end / 1e6:.2f}M | {x:.1f} | {y:.1f} | {y / x:.2f} |")
    if rows:
        r = np.array([y / x for *_, x, y in rows])
        print(f"\n{len(rows)} pairs: new / old {r.mean():.2f} on average (min {r.min():.2f}, "
              f"max {r.max():.2f})")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("what", choices=["run", "report", "protocols"])
    p.add_argument("--lane", type=int, choices=[1, 2])
    p.add_argument("--runs", default="/work/runs")
    p.add_argument("--steps", type=float, default=STEPS)
    a = p.parse_args(argv)
    if a.what == "run":
        if a.lane is None:
            p.error("run needs --lane 1 or 2")
        run(a.runs, a.lane, int(a.steps))
    elif a.what == "protocols":
        protocols(a.runs)
    else:
        report(a.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
