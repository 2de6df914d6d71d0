"""Where a ``zacl table1`` run stands, and roughly how long it has left.

``zacl table1`` in lanes (``benchmarks/table1.sh``) runs for many sessions with
``--no-progress``; this reads its directories (nothing is locked or written) and prints per
lane each method's training and best responses: steps done of the budget, the recent rate
of the unfinished ones (env steps per second per seed over their last log records in
``metrics.jsonl``; for a paused run the rate before it stopped), finished
results, and an estimate of the hours left in each lane at the rates seen.

A finished best response's "return" is its evaluation (``exploit.json``: 1000 episodes per
training seed), averaged over the frozen run's training seeds; it is one best-response
seed's figure, at its last budget. A response trained on that has a better evaluation at an
earlier budget against some training seed says so ("best over its budgets", the figure the
table counts: ``responses.with_earlier``). Once every best-response seed of a frozen policy
is done, a "table" line gives what Table 1 reports for it as "own responses only": per
training seed the strongest response, their mean and 95% bootstrap interval
(``responses.strongest``, the function ``zacl table1`` uses). The merged table's figure may
be higher, from cross-play (``benchmarks/cross_br.py`` shows it for the finished responses).
A best response still improving at the end of its budget trains on (``--br-max-mult``), its
budget doubled each time: the line says how far it has got, and the estimate counts one more
doubling for each, so it is a lower bound where a response is still improving after that.

    python benchmarks/table1_status.py                       # /work/runs/table1-15M-lane{1,2}
    TABLE1_LANE2=rnad,fsp,pfsp TABLE1_LANE3=psro python benchmarks/table1_status.py  # 3 lanes
    python benchmarks/table1_status.py DIR [DIR ...] [--steps 15e6 --br-mult 2 --br-seeds 3
        --br-max-mult 4]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from zacl.experiments.responses import load_record, strongest
from zacl.experiments.table1 import METHODS, PAPER_STEPS

#: the lanes of benchmarks/table1.sh (its TABLE1_LANE1 / 2 / 3, read here too; a method
#: in the third lane is left out of the others' defaults, since it moved there)
_LANE3 = tuple(m for m in os.environ.get("TABLE1_LANE3", "").split(",") if m)
LANES = {"1": tuple(os.environ.get("TABLE1_LANE1", "zacl,selfplay,psro3x").split(",")),
         "2": tuple(os.environ.get("TABLE1_LANE2", "rnad,fsp,pfsp,psro").split(","))}
LANES = {k: tuple(m for m in v if m not in _LANE3) for k, v in LANES.items()}
if _LANE3:
    LANES["3"] = _LANE3
#: rates (env steps/s per seed) assumed for what has not run yet: a best response and a
#: method's training as one lane per core made them on the 2-core VM (2026-12-18)
DEFAULT_BR_RATE, DEFAULT_TRAIN_RATE = 16_000.0, 10_000.0


def _finished(d: str, budget: int) -> bool:
    """Whether the run in ``d`` ended at ``budget`` (a response trained on past its record
    still has the summary of its earlier, shorter budget)."""
    path = os.path.join(d, "summary.json")
    if not os.path.isfile(path):
        return False
    with open(path) as f:
        return int(json.load(f).get("env_steps", 0)) >= budget


def _progress(d: str) -> tuple[int, int, float | None]:
    """(steps done per seed, budget per seed, recent rate per seed or None) of the run in
    ``d``; (0, 0, None) when it has not started."""
    cfg_path, met_path = os.path.join(d, "config.json"), os.path.join(d, "metrics.jsonl")
    if not os.path.isfile(cfg_path):
        return 0, 0, None
    with open(cfg_path) as f:
        budget = int(json.load(f)["total_steps"])
    rows = []
    if os.path.isfile(met_path):
        with open(met_path) as f:
            for line in f:
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError:
                    pass  # a line being written
    if not rows:
        return 0, budget, None
    done = int(rows[-1]["env_steps"])
    rate = None
    if len(rows) >= 4 and not _finished(d, budget):
        a, b = rows[-4], rows[-1]
        if b["wall_s"] > a["wall_s"]:
            rate = (b["env_steps"] - a["env_steps"]) / (b["wall_s"] - a["wall_s"])
    return done, budget, rate


def lane_status(out: str, methods, steps: float, br_mult: float, br_seeds: int,
                br_max_mult: float = 4.0):
    """Lines describing the lane in ``out`` and its estimated seconds left (a response
    still improving counts with one more doubling of its budget, up to ``br_max_mult``)."""
    lines, left = [], 0.0
    by_key = {m[0]: m for m in METHODS}
    for key in [m[0] for m in METHODS if m[0] in methods]:  # the order table1 runs them in
        _, label, _, mult, *_, both = by_key[key]
        d = os.path.join(out, key)
        train = int(steps * mult)
        done, budget, rate = _progress(d)
        finished = os.path.isfile(os.path.join(d, "summary.json"))
        state = "done" if finished else f"{done / 1e6:.2f}M of {train / 1e6:g}M" + (
            f" at {rate / 1e3:.1f}k/s per seed" if rate else "")
        lines.append(f"  {label}: training {state}")
        if not finished:
            left += max(0, (budget or train) - done) / (rate or DEFAULT_TRAIN_RATE)
        policies = ("latest", "mixture") if both else (None,)
        for policy in policies:
            recs = []
            for r in range(br_seeds):
                br_budget = int(br_mult * train)
                if policy is None:  # its one frozen policy, whatever its name
                    found = [n for n in sorted(os.listdir(d)) if n.startswith("br-")
                             and n.endswith(f"-{r}")] if os.path.isdir(d) else []
                    name = found[0] if found else f"br-?-{r}"
                else:
                    name = f"br-{policy}-{r}"
                bd = os.path.join(d, name)
                rec_path = os.path.join(bd, "exploit.json")
                if os.path.isfile(rec_path):
                    rec = load_record(bd)
                    recs.append(rec)
                    final = rec["final_per_seed"]
                    mean = sum(final) / len(final)
                    rec_steps = int(rec["br_steps"])
                    line = (f"    {name}: done, {rec_steps / 1e6:g}M steps, return {mean:.1f}"
                            + (" (still improving)" if rec["still_improving"] else ""))
                    if rec["per_seed"] != final:  # a training seed's best is from earlier
                        line += (f", best over its budgets "
                                 f"{sum(rec['per_seed']) / len(final):.1f}")
                    cap = int(max(br_mult, br_max_mult) * train)
                    if rec["still_improving"] and rec_steps < cap:
                        # trains on (responses.best_response): its budget doubled, to the cap
                        target = min(cap, 2 * rec_steps)
                        b_done, b_budget, b_rate = _progress(bd)
                        if b_budget > rec_steps and b_done > rec_steps:  # under way
                            target = b_budget
                            line += (f"; training on: {b_done / 1e6:.2f}M of {target / 1e6:g}M"
                                     + (f" at {b_rate / 1e3:.1f}k/s per seed" if b_rate else ""))
                        else:
                            line += f"; to train on to {target / 1e6:g}M"
                        left += max(0, target - max(b_done, rec_steps)) / (
                            b_rate or DEFAULT_BR_RATE)
                    lines.append(line)
                    continue
                b_done, b_budget, b_rate = _progress(bd)
                br_budget = b_budget or br_budget  # its own config says, once it started
                left += max(0, br_budget - b_done) / (b_rate or DEFAULT_BR_RATE)
                if b_done or b_rate:
                    lines.append(f"    {name}: {b_done / 1e6:.2f}M of {br_budget / 1e6:g}M" +
                                 (f" at {b_rate / 1e3:.1f}k/s per seed" if b_rate else ""))
            if recs and len(recs) == br_seeds:
                s = strongest(recs)
                lines.append(f"    table ({policy or 'its policy'}): strongest per training seed "
                             + ", ".join(f"{v:.1f}" for v in s["max_br"]) +
                             f"; mean {s['max_mean']:.1f} [{s['max_ci'][0]:.1f}, "
                             f"{s['max_ci'][1]:.1f}], {s['still_improving']}/{br_seeds} "
                             "still improving")
    return lines, left


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="*", default=[f"/work/runs/table1-15M-lane{k}"
                                                for k in sorted(LANES)],
                    help="the lanes' directories (a name ending in -laneN takes lane N's "
                    "methods, any other all seven)")
    ap.add_argument("--steps", type=float, default=PAPER_STEPS, help="training steps per seed")
    ap.add_argument("--br-mult", type=float, default=2.0)
    ap.add_argument("--br-seeds", type=int, default=3)
    ap.add_argument("--br-max-mult", type=float, default=4.0,
                    help="the runs' --br-max-mult (default 4, zacl table1's)")
    a = ap.parse_args(argv)
    for out in a.dirs:
        lane = out.rstrip("/")[-1] if out.rstrip("/")[:-1].endswith("-lane") else None
        methods = LANES.get(lane, tuple(m[0] for m in METHODS))
        lines, left = lane_status(out, methods, a.steps, a.br_mult, a.br_seeds,
                                  a.br_max_mult)
        print(f"{out}: about {left / 3600:.1f} h left at the rates seen")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
