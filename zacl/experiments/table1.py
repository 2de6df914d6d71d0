"""The paper's Table 1 in one command: exploitability of the prey for every method.

For each method (ZACL, self-play, FSP, PFSP, R-NaD, PSRO, PSRO-3x) ``table1`` trains on
predator-prey for ``steps`` env steps per seed (PSRO-3x: three times as many, as in the
paper), freezes the prey (its latest policy; PSRO's Nash meta-strategy mixture), trains a
MAPPO best-response predator team for ``br_steps`` and evaluates it on 1000 episodes per
seed (:mod:`zacl.evaluation.exploit`). It writes

- ``OUT/table1.md``: mean and std over seeds of the best response's return (lower is
  better), training samples per method (payoff-estimation steps included), the paper's
  numbers beside ours;
- ``OUT/table1.json``: the same, plus per-seed figures;
- ``OUT/table1.png``: a bar chart of ours beside the paper's; ``OUT/curves.png``: the
  training curves of every method.

Every method's run lives in ``OUT/<method>`` and its best response in
``OUT/<method>/exploit``. Everything that can be checked before training is checked for
every method first (configs, PSRO's budget, the best responses' configs, the team name):
a bad option fails in seconds and leaves ``OUT`` untouched. Running the same command again
resumes: finished runs and best responses are kept, an interrupted training run continues
from its checkpoint, and an interrupted best response is started again.
"""

from __future__ import annotations

import json
import os
import shutil
import time

from zacl.config import ConfigError, TrainConfig, apply_overrides, validate

#: key, label, algo, steps multiplier, paper mean, paper std (paper Table 1; 3 seeds)
METHODS = (
    ("zacl", "ZACL", "zacl", 1, 96.1, 7.6),
    ("selfplay", "Self-play", "selfplay", 1, None, None),
    ("fsp", "FSP", "fsp", 1, 114.9, 7.7),
    ("pfsp", "PFSP", "pfsp", 1, 109.2, 10.1),
    ("rnad", "R-NaD", "rnad", 1, 109.0, 7.6),
    ("psro", "PSRO", "psro", 1, 306.4, 8.1),
    ("psro3x", "PSRO (3x)", "psro", 3, 176.6, 9.2),
)
DEFAULT_STEPS = 1_000_000
PAPER_STEPS = 15_000_000


def _plan_training(cfg, seeds, steps, out, measured):
    """What training ``out`` needs, built (and so checked) without writing anything:
    ``("kept", summary, run)`` for a finished run (run None when its best response is
    ``measured`` too: nothing is left to run), ``("resume", None, run)`` or
    ``("new", None, run)``."""
    from zacl.train import SUMMARY_FILE, Run, load_run

    if os.path.isfile(os.path.join(out, SUMMARY_FILE)):
        with open(os.path.join(out, SUMMARY_FILE)) as f:
            summary = json.load(f)
        if summary.get("env_steps", 0) >= steps or cfg.algo == "psro":
            return "kept", summary, None if measured else load_run(out)
    if os.path.isfile(os.path.join(out, "config.json")):  # a checkpoint, or none yet
        return "resume", None, load_run(out, steps)
    try:
        return "new", None, Run(cfg, seeds, steps, out)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError("--set env.*", str(e)) from None


def _preflight(out, chosen, env, team, steps, seeds, br_steps, overrides):
    """Every check that does not need a trained policy, for every method, before any
    training: each method's config, its run (PSRO's budget), the team, and the best
    response's config and run. Raises ConfigError or RunDirError naming the method."""
    from zacl.evaluation.exploit import EXPLOIT_FILE, br_config, frozen_capacity
    from zacl.train import Run, RunDirError

    plans = []
    for key, label, algo, mult, paper, paper_std in chosen:
        try:
            cfg = apply_overrides(TrainConfig.for_env(env, algo), overrides or [])
            validate(cfg)
            run_dir = os.path.join(out, key)
            ex_dir = os.path.join(run_dir, "exploit")
            measured = os.path.isfile(os.path.join(ex_dir, EXPLOIT_FILE))
            state, summary, run = _plan_training(cfg, seeds, steps * mult, run_dir, measured)
            if run is not None:
                names = run.env.team_names
                if team not in names:
                    raise ConfigError("--team", f"{env} has teams {names[0]!r} and "
                                      f"{names[1]!r}, not {team!r}")
                if not measured:
                    f = names.index(team)
                    cap = frozen_capacity(run.trainer, f)
                    Run(br_config(run.cfg, cap), run.seeds, br_steps, ex_dir, frozen=(f, cap))
        except ConfigError as e:
            msg = str(e)[len(e.option) + 2:]
            raise ConfigError(e.option, f"method {key}: {msg}") from None
        except RunDirError as e:
            raise RunDirError(f"method {key}: {e}") from None
        plans.append((key, label, algo, mult, paper, paper_std, run_dir, state, summary, run))
    return plans


def table1(out: str, steps: int = DEFAULT_STEPS, seeds: int = 2, br_steps: int | None = None,
           methods: list[str] | None = None, overrides: list[str] | None = None,
           env: str = "predator-prey", team: str = "prey", progress: bool = True,
           log=print) -> dict:
    from zacl.evaluation.exploit import EXPLOIT_FILE, exploit
    from zacl.train import train

    br_steps = br_steps or steps
    chosen = [m for m in METHODS if methods is None or m[0] in methods]
    plans = _preflight(out, chosen, env, team, steps, seeds, br_steps, overrides)
    from zacl.rundir import RunLock

    with RunLock(out):  # one process on a comparison at a time
        rows = []
        for key, label, algo, mult, paper, paper_std, run_dir, state, summary, run in plans:
            t0 = time.perf_counter()
            log(f"{label}: training {algo} for {steps * mult:,} env steps x {seeds} seed(s)")
            if state == "kept":
                log(f"  {run_dir}: already trained, kept")
            else:
                if state == "resume":
                    log(f"  {run_dir}: resuming from its checkpoint")
                summary = train(run, resume=state == "resume", progress=progress, evaluate=False,
                                log=log)
            ex_dir = os.path.join(run_dir, "exploit")
            ex_file = os.path.join(ex_dir, EXPLOIT_FILE)
            if os.path.isfile(ex_file):
                with open(ex_file) as f:
                    res = json.load(f)
                log(f"  {ex_dir}: best response already measured, kept")
            else:
                if os.path.exists(ex_dir):  # an interrupted best response: start it again
                    shutil.rmtree(ex_dir)
                log(f"{label}: best response to the frozen {team} for {br_steps:,} env steps")
                res = exploit(run_dir, team, br_steps, ex_dir, progress=progress, log=log)
            rows.append({
                "key": key, "method": label, "algo": algo, "mean": res["br_return_mean"],
                "std": res["br_return_std"], "per_seed": res["per_seed"],
                "still_improving": res["still_improving"], "frozen_policy": res["frozen_policy"],
                "samples": int(summary["env_steps"]),
                "payoff_samples": summary.get("payoff_steps", 0),
                "br_samples": res["br_steps"], "paper": paper, "paper_std": paper_std,
                "wall_s": round(time.perf_counter() - t0, 1),
            })
            log(f"{label}: best-response {res['br_team']} return {res['br_return_mean']:.1f} "
                f"+- {res['br_return_std']:.1f}")
        result = {"env": env, "team": team, "steps": steps, "br_steps": br_steps, "seeds": seeds,
                  "overrides": list(overrides or []), "rows": rows}
        _write(out, result)
        return result


def _rank(values):
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [0] * len(values)
    for r, i in enumerate(order):
        ranks[i] = r + 1
    return ranks


def _write(out: str, result: dict) -> None:
    rows = result["rows"]
    with open(os.path.join(out, "table1.json"), "w") as f:
        json.dump(result, f, indent=2)
    ours = _rank([r["mean"] for r in rows])
    with_paper = [i for i, r in enumerate(rows) if r["paper"] is not None]
    paper_rank = dict(zip(with_paper, _rank([rows[i]["paper"] for i in with_paper]),
                          strict=True))
    ours_sub = dict(zip(with_paper, _rank([rows[i]["mean"] for i in with_paper]), strict=True))
    lines = [
        f"# Table 1: exploitability of the {result['team']} ({result['env']})",
        "",
        f"Best-response return of the predators against the frozen {result['team']}, mean and "
        f"std over {result['seeds']} seed(s), 1000 evaluation episodes per seed; lower is "
        f"better. Training: {result['steps']:,} env steps per seed (PSRO-3x: 3x); best "
        f"response: MAPPO, {result['br_steps']:,} env steps, from the default initial "
        "distribution. One sample = one joint step of one environment; PSRO's "
        "payoff-estimation steps are included in its samples. Paper: 15M samples, 3 seeds.",
        "",
        "| method | ours | rank | paper | paper rank | samples | BR still improving |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        paper = "-" if r["paper"] is None else f"{r['paper']:.1f} ({r['paper_std']:.1f})"
        prank = "-" if i not in paper_rank else f"{paper_rank[i]} (ours {ours_sub[i]})"
        lines.append(f"| {r['method']} | {r['mean']:.1f} ({r['std']:.1f}) | {ours[i]} | "
                     f"{paper} | {prank} | {r['samples']:,} | "
                     f"{'yes' if r['still_improving'] else 'no'} |")
    agree = [rows[i]["method"] for i in with_paper if paper_rank[i] == ours_sub[i]]
    lines += ["", f"Methods whose rank among the paper's six matches the paper's: "
              f"{', '.join(agree) if agree else 'none'}.",
              "Frozen policies: " + "; ".join(f"{r['method']}: {r['frozen_policy']}"
                                                for r in rows) + "."]
    with open(os.path.join(out, "table1.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    try:
        from zacl.viz.plots import plot_runs, plot_table1

        plot_table1([{"method": r["method"], "mean": r["mean"], "std": r["std"],
                      "paper": r["paper"], "samples": r["samples"]} for r in rows],
                    os.path.join(out, "table1.png"))
        plot_runs([os.path.join(out, r["key"]) for r in rows], os.path.join(out, "curves.png"),
                  labels=[r["method"] for r in rows])
    except ImportError as e:  # matplotlib missing: the table is still written
        print(f"table1: no plots ({e})")


def format_table(out: str) -> str:
    with open(os.path.join(out, "table1.md")) as f:
        return f.read()


__all__ = ["DEFAULT_STEPS", "METHODS", "PAPER_STEPS", "format_table", "table1"]
