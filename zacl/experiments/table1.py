"""The paper's Table 1 in one command: exploitability of the prey for every method.

For each method (ZACL, self-play, FSP, PFSP, R-NaD, PSRO, PSRO-3x) ``table1`` trains on
predator-prey for ``steps`` env steps per seed (PSRO-3x: three times as many, as in the
paper), freezes the prey and trains ``br_seeds`` independent MAPPO best-response predator
teams against it, each for ``br_mult`` times the method's own training samples (PSRO-3x's
best responses get 3x as many as the others'), each evaluated on 1000 episodes per seed
(:mod:`zacl.evaluation.exploit`). Per training seed the strongest best response counts
(the exploitability is a maximum over responses; a weak one only bounds it from below).
Once every method is done, each frozen policy is also played against every other response
the table trained (cross-play, :mod:`zacl.experiments.crossplay`; off with
``cross=False``): per training seed the larger of its own strongest response and the best
of the others, re-evaluated on fresh episodes, is the figure; its own responses' figure is
kept beside it. (The table of 2026-12-18 found a PFSP prey whose own responses reached 324
and an FSP response 444.)

The frozen prey is what the method outputs: the latest policy for ZACL, self-play, R-NaD
and PFSP (PFSP, as in AlphaStar's league, trains a main agent against a prioritised pool
and deploys that agent), the Nash meta-strategy mixture for PSRO, and for FSP the uniform
mixture of its snapshot pool (fictitious play converges in its average strategy, not in
its latest best response). FSP and PFSP are measured both ways; the other way is a second
row. It writes

- ``OUT/table1.md``: per method and frozen policy the mean over seeds of the strongest
  best response's return (lower is better) with its 95% bootstrap interval, ranks beside
  the paper's, training samples (payoff-estimation steps included), best-response
  budget and how many best responses were still improving, and ZACL against every other
  method (the difference, its interval and Welch's p; "tied" when the two methods'
  intervals overlap, ``stats.verdict``);
- ``OUT/table1.json``: the same, plus every figure per best-response and training seed;
- ``OUT/table1.png``: a bar chart of ours (95% intervals) beside the paper's;
  ``OUT/curves.png``: the training curves of every method.

Every method's run lives in ``OUT/<method>`` and its best responses in
``OUT/<method>/br-<policy>-<r>``. Everything that can be checked before training is
checked for every method first (configs, PSRO's budget, a run trained for another budget,
the best responses' configs, the team name): a bad option fails in seconds and leaves
``OUT`` untouched. Running the same command again resumes: finished runs and best
responses are kept, interrupted ones continue from their checkpoints. A run made for
another budget is never reused: PSRO plans its generations over its budget, so another
``--steps`` is refused; another method's run is extended to a larger budget (resuming is
exact) and refused for a smaller one.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from zacl.config import (
    SCHEMES,
    ConfigError,
    TrainConfig,
    apply_overrides,
    same_settings,
    validate,
)
from zacl.experiments.responses import (
    DEFAULT_BR_MAX_MULT,
    best_response,
    br_seed,
    difference,
    strongest,
    trained_on_text,
)
from zacl.experiments.stats import p_text

#: key, label, algo, steps multiplier, paper mean, paper std (paper Table 1; 3 seeds), and
#: whether to measure the frozen prey both ways (FSP, PFSP: also the policy they do not output)
METHODS = (
    ("zacl", "ZACL", "zacl", 1, 96.1, 7.6, False),
    ("selfplay", "Self-play", "selfplay", 1, None, None, False),
    ("fsp", "FSP", "fsp", 1, 114.9, 7.7, True),
    ("pfsp", "PFSP", "pfsp", 1, 109.2, 10.1, True),
    ("rnad", "R-NaD", "rnad", 1, 109.0, 7.6, False),
    ("psro", "PSRO", "psro", 1, 306.4, 8.1, False),
    ("psro3x", "PSRO (3x)", "psro", 3, 176.6, 9.2, False),
)
DEFAULT_STEPS = 1_000_000
PAPER_STEPS = 15_000_000
#: the env of the paper's Table 1; on any other the paper's numbers are not shown
PAPER_ENV = "predator-prey"


def _plan_training(cfg, seeds, steps, out):
    """What training ``out`` needs, built (and so checked) without writing anything:
    ``("kept", summary, run)`` for a run finished at this budget, ``("resume", None, run)``
    or ``("new", None, run)``. A run made for another budget is refused (PSRO: any other;
    the others: a larger one), and so is one made with another env, seed count or settings:
    never silently reused."""
    from zacl.train import CONFIG_FILE, SUMMARY_FILE, Run, load_run

    if os.path.isfile(os.path.join(out, CONFIG_FILE)):
        with open(os.path.join(out, CONFIG_FILE)) as f:
            made_for = int(json.load(f).get("total_steps", 0))
        if made_for != steps and (cfg.algo == "psro" or made_for > steps):
            why = ("PSRO plans its generations over its budget" if cfg.algo == "psro"
                   else "a run cannot be shortened")
            raise ConfigError("--steps", f"{out} was trained for {made_for:,} env steps per "
                              f"seed, not {steps:,} ({why}); use the same --steps or another "
                              "--out")
        have = load_run(out, steps)
        want = Run(cfg, seeds, steps, out).cfg
        if have.seeds != seeds or not same_settings(have.cfg, want):
            what = (f"{have.seeds} seed(s), not {seeds}" if have.seeds != seeds else
                    f"env {have.cfg.env}, not {want.env}" if have.cfg.env != want.env else
                    "other settings")
            raise ConfigError("--set", f"{out} was trained with {what}; use the options it "
                              "was made with (--env, --seeds, --set) or another --out")
        summary = None
        if os.path.isfile(os.path.join(out, SUMMARY_FILE)):
            with open(os.path.join(out, SUMMARY_FILE)) as f:
                summary = json.load(f)
        return ("kept", summary, have) if summary is not None and made_for == steps else \
            ("resume", None, have)
    try:
        return "new", None, Run(cfg, seeds, steps, out)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError("--steps" if "steps" in str(e) else "--set env.*", str(e)) from None


def _br_dir(run_dir: str, policy: str, r: int) -> str:
    return os.path.join(run_dir, f"br-{policy}-{r}")


def _preflight(out, chosen, env, team, steps, seeds, br_mult, br_seeds, overrides):
    """Every check that does not need a trained policy, for every method, before any
    training: each method's config, its run (PSRO's budget, a run made for another budget),
    the team, and the best responses' configs and runs. Raises ConfigError or RunDirError
    naming the method."""
    from zacl.evaluation.exploit import br_config, frozen_capacity, output_policy
    from zacl.train import Run, RunDirError

    if br_seeds < 1 or br_mult <= 0:
        raise ConfigError("--br-seeds", f"need --br-seeds >= 1 and --br-mult > 0, got "
                          f"{br_seeds} and {br_mult}")
    plans = []
    for key, label, algo, mult, paper, paper_std, both in chosen:
        # the method's output first (the ranked row), then the other policy if asked
        out_pol = output_policy(SCHEMES[algo])
        policies = (out_pol, "latest" if out_pol == "mixture" else "mixture")[:1 + both]
        try:
            cfg = apply_overrides(TrainConfig.for_env(env, algo), overrides or [])
            validate(cfg)
            run_dir = os.path.join(out, key)
            state, summary, run = _plan_training(cfg, seeds, steps * mult, run_dir)
            names = run.env.team_names
            if team not in names:
                raise ConfigError("--team", f"{env} has teams {names[0]!r} and "
                                  f"{names[1]!r}, not {team!r}")
            f = names.index(team)
            br_steps = int(round(br_mult * steps * mult))
            for policy in policies:
                cap = frozen_capacity(run.trainer, f, policy)
                Run(br_config(run.cfg, cap), run.seeds, br_steps, _br_dir(run_dir, policy, 0),
                    frozen=(f, cap))
        except ConfigError as e:
            msg = str(e)[len(e.option) + 2:]
            raise ConfigError(e.option, f"method {key}: {msg}") from None
        except RunDirError as e:
            raise RunDirError(f"method {key}: {e}") from None
        if env != PAPER_ENV:
            paper = paper_std = None  # the paper's numbers are for its predator-prey
        plans.append({"key": key, "label": label, "algo": algo, "mult": mult, "paper": paper,
                      "paper_std": paper_std, "policies": policies, "run_dir": run_dir,
                      "state": state, "summary": summary, "run": run})
    return plans


def _best_responses(p, team, br_steps, br_seeds, progress, log, max_steps=None):
    """Every best response of method plan ``p`` (per frozen policy, ``br_seeds`` of them),
    trained or resumed, trained on while improving up to ``max_steps``; their results per
    policy."""
    return {policy: [best_response(
        p["run_dir"], team, br_steps, _br_dir(p["run_dir"], policy, r),
        br_seed(p["run"].cfg.seed, r), policy=policy, progress=progress, log=log,
        max_steps=max_steps,
        what=f"{p['label']}: best response {r + 1}/{br_seeds} to the frozen {team} ({policy}) "
        f"for {br_steps:,} env steps") for r in range(br_seeds)] for policy in p["policies"]}


def _row(p, policy, brs, summary):
    s = strongest(brs)
    primary = policy == p["policies"][0]
    return {
        "key": p["key"], "method": p["label"] if primary else f"{p['label']} ({policy})",
        "algo": p["algo"], "policy": policy, "primary": primary,
        "frozen_policy": s["frozen_policy"], "mean": s["max_mean"], "ci": s["max_ci"],
        "std": s["max_std"], "per_seed": s["max_br"], "per_br_seed": s["per_br_seed"],
        "mean_br": s["mean_mean"], "br_seeds": s["br_seeds_done"],
        "still_improving": s["still_improving"], "from_earlier": s["from_earlier"],
        "samples": int(summary["env_steps"]), "payoff_samples": summary.get("payoff_steps", 0),
        "br_samples": s["br_steps"], "br_samples_min": s["br_steps_min"],
        "paper": p["paper"] if primary else None, "paper_std": p["paper_std"] if primary
        else None,
    }


def table1(out: str, steps: int = DEFAULT_STEPS, seeds: int = 3, br_mult: float = 2.0,
           br_seeds: int = 3, methods: list[str] | None = None,
           overrides: list[str] | None = None, env: str = "predator-prey", team: str = "prey",
           progress: bool = True, log=print,
           br_max_mult: float = DEFAULT_BR_MAX_MULT, cross: bool = True) -> dict:
    from zacl.train import train

    chosen = [m for m in METHODS if methods is None or m[0] in methods]
    if not chosen:
        raise ConfigError("--methods", f"none chosen (known: {', '.join(m[0] for m in METHODS)})")
    if br_max_mult < br_mult:
        raise ConfigError("--br-max-mult", f"must be >= --br-mult ({br_mult:g}), got "
                          f"{br_max_mult:g}")
    plans = _preflight(out, chosen, env, team, steps, seeds, br_mult, br_seeds, overrides)
    from zacl.rundir import RunLock

    with RunLock(out):  # one process on a comparison at a time
        rows = []
        for p in plans:
            t0 = time.perf_counter()
            log(f"{p['label']}: training {p['algo']} for {steps * p['mult']:,} env steps x "
                f"{seeds} seed(s)")
            summary = p["summary"]
            if p["state"] == "kept":
                log(f"  {p['run_dir']}: already trained, kept")
            else:
                if p["state"] == "resume":
                    log(f"  {p['run_dir']}: resuming from its checkpoint")
                summary = train(p["run"], resume=p["state"] == "resume", progress=progress,
                                evaluate=False, log=log)
            br_steps = int(round(br_mult * summary["env_steps"]))
            max_steps = int(round(br_max_mult * summary["env_steps"]))
            for policy, brs in _best_responses(p, team, br_steps, br_seeds, progress,
                                               log, max_steps).items():
                row = _row(p, policy, brs, summary)
                row["wall_s"] = round(time.perf_counter() - t0, 1)
                rows.append(row)
                log(f"{row['method']}: strongest best-response return {row['mean']:.1f} "
                    f"[{row['ci'][0]:.1f}, {row['ci'][1]:.1f}]")
            result = {"env": env, "team": team, "steps": steps, "br_mult": br_mult,
                      "br_max_mult": br_max_mult,
                      "br_seeds": br_seeds, "seeds": seeds,
                      "overrides": list(overrides or []), "rows": rows}
            _write(out, result)  # after every method, so partial results can be read
        if cross and len(rows) > 1:
            from zacl.experiments.crossplay import CrossPlayError

            try:
                _cross_check(out, plans, rows, team, br_seeds, log)
            except (CrossPlayError, OSError, ValueError, KeyError) as e:
                # the table stands without it: say so in it rather than lose the run
                result["cross_error"] = f"{type(e).__name__}: {e}"
                log(f"cross-play not done: {result['cross_error']}")
            _write(out, result)
        return result


CROSS_FILE = "crossplay.json"


def _cross_check(out, plans, rows, team, br_seeds, log):
    """Every row's figure checked against every response of the table
    (:mod:`zacl.experiments.crossplay`): per training seed the larger of the row's own
    strongest response and the best re-evaluated response of any method. The own figures
    stay in ``own_*``; the result is cached in ``OUT/crossplay.json`` (keyed by every
    response's record) so a finished table is not played again."""
    from zacl.experiments.crossplay import cross_play, record_key
    from zacl.experiments.stats import bootstrap_ci

    by_key = {p["key"]: p for p in plans}
    dirs, targets = [], []
    for r in rows:
        run_dir = by_key[r["key"]]["run_dir"]
        own = []
        for k in range(br_seeds):
            own.append(len(dirs))
            dirs.append(_br_dir(run_dir, r["policy"], k))
        targets.append((run_dir, r["policy"], own))
    from zacl.experiments.crossplay import CROSS_KEY, EPISODES, SCREEN, TOP

    key = [[SCREEN, TOP, EPISODES, CROSS_KEY]]
    for d in dirs:
        with open(os.path.join(d, "exploit.json")) as fh:
            key.append(record_key(json.load(fh)))
    path = os.path.join(out, CROSS_FILE)
    res = None
    if os.path.isfile(path):
        with open(path) as fh:
            kept = json.load(fh)
        if kept.get("key") == key and kept.get("targets") == [list(t) for t in targets]:
            res = kept["result"]
    if res is None:
        log(f"cross-play: {len(dirs)} best responses against {len(targets)} frozen "
            f"{team} policies")
        res = cross_play(dirs, targets, log=log)
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump({"key": key, "targets": [list(t) for t in targets], "result": res}, fh,
                      indent=2)
        os.replace(tmp, path)
    for r, c in zip(rows, res, strict=True):
        own = list(r.get("own_per_seed", r["per_seed"]))
        cross = [s["cross"] for s in c["per_seed"]]
        best = [max(a, b) for a, b in zip(own, cross, strict=True)]
        lo, hi = bootstrap_ci(best)
        r.update(own_per_seed=own, own_mean=float(np.mean(own)),
                 own_ci=list(bootstrap_ci(own)), cross_per_seed=cross,
                 cross_by=[s["by"] for s in c["per_seed"]], per_seed=best,
                 mean=float(np.mean(best)), ci=[lo, hi], std=float(np.std(best)))


def _rank(values):
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [0] * len(values)
    for r, i in enumerate(order):
        ranks[i] = r + 1
    return ranks


def _against_zacl(rows):
    """ZACL's strongest-BR figures against every other method's ranked row."""
    z = next((r for r in rows if r["key"] == "zacl" and r["primary"]), None)
    if z is None:
        return []
    out = []
    for r in rows:
        d = None if r is z or not r["primary"] else \
            difference(z["per_seed"], r["per_seed"], ("ZACL", r["method"]))
        if d is not None:
            out.append({"method": r["method"], **d})
    return out


def _br_samples(r: dict) -> str:
    lo = r.get("br_samples_min", r["br_samples"])
    return f"{r['br_samples']:,}" if lo == r["br_samples"] else f"{lo:,}-{r['br_samples']:,}"


def _write(out: str, result: dict) -> None:
    rows = result["rows"]
    result["against_zacl"] = _against_zacl(rows)
    tmp = os.path.join(out, "table1.json.tmp")
    with open(tmp, "w") as f:
        json.dump(result, f, indent=2)
    os.replace(tmp, os.path.join(out, "table1.json"))
    ranked = [i for i, r in enumerate(rows) if r["primary"]]
    ours = dict(zip(ranked, _rank([rows[i]["mean"] for i in ranked]), strict=True))
    with_paper = [i for i in ranked if rows[i]["paper"] is not None]
    paper_rank = dict(zip(with_paper, _rank([rows[i]["paper"] for i in with_paper]),
                          strict=True))
    ours_sub = dict(zip(with_paper, _rank([rows[i]["mean"] for i in with_paper]), strict=True))
    lines = [
        f"# Table 1: exploitability of the {result['team']} ({result['env']})",
        "",
        f"Return of the strongest of {result['br_seeds']} best responses (MAPPO predators, "
        f"from the default initial distribution, {result['br_mult']:g}x the method's own "
        f"training samples{trained_on_text(result)}) against the frozen {result['team']}, per "
        f"training seed; mean over "
        f"{result['seeds']} seed(s) [95% bootstrap interval], 1000 evaluation episodes per seed "
        f"and best response; lower is better. Training: {result['steps']:,} env steps per "
        "seed (PSRO-3x: 3x). One sample = one joint step of one environment; PSRO's "
        "payoff-estimation steps are included in its samples. Ranks are over each method's "
        "own output (the first row of a method). " + (
            "Paper: 15M samples, 3 seeds, mean (std)." if result["env"] == PAPER_ENV else
            f"The paper has no numbers for {result['env']}."),
    ]
    earlier = sum(r.get("from_earlier", 0) for r in rows)
    if earlier:
        lines[-1] += (
            " A response trained on keeps its evaluation at each budget, and per training "
            "seed its best one counts (each is a lower bound): "
            f"{earlier} of the table's per-training-seed figures are from an earlier "
            "budget than their response's last.")
    crossed = all("own_mean" in r for r in rows) and len(rows) > 1
    if crossed:
        lines[-1] += (
            " Cross-play: every row's figure is also checked against every other response "
            "of the table (each response's seeds screened on 200 episodes against each "
            "training seed's frozen policy, the best 3 re-evaluated on 1000 fresh "
            "episodes); per training seed the larger of the row's own strongest response "
            "and that re-evaluation counts ('ours'), the row's own responses alone are in "
            "'own responses only', and 'cross-play's best' names where the best "
            "re-evaluated response came from (its budget may differ from the row's: 'BR "
            "steps' and 'BRs still improving' are the row's own responses').")
    elif result.get("cross_error"):
        lines[-1] += (" Cross-play (every frozen policy against every response of the "
                      f"table) was not done: {result['cross_error']}")
    own_col = " own responses only |" if crossed else ""
    lines += [
        "",
        "| method | frozen policy | ours: mean [95% CI] |" + own_col + " rank | paper | "
        "paper rank | samples | BR steps | BRs still improving |" +
        (" cross-play's best |" if crossed else ""),
        "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if crossed else ""),
    ]
    for i, r in enumerate(rows):
        paper = "-" if r["paper"] is None else f"{r['paper']:.1f} ({r['paper_std']:.1f})"
        prank = "-" if i not in paper_rank else f"{paper_rank[i]} (ours {ours_sub[i]})"
        own = (f" {r['own_mean']:.1f} [{r['own_ci'][0]:.1f}, {r['own_ci'][1]:.1f}] |"
               if crossed else "")
        by = ""
        if crossed:
            src = [os.path.basename(os.path.dirname(b.rsplit("[", 1)[0])) + "/" +
                   os.path.basename(b.rsplit("[", 1)[0]) for b in r["cross_by"]]
            by = " " + ", ".join(dict.fromkeys(src)) + " |"
        lines.append(f"| {r['method']} | {r['frozen_policy']} | {r['mean']:.1f} "
                     f"[{r['ci'][0]:.1f}, {r['ci'][1]:.1f}] |{own} {ours.get(i, '-')} | "
                     f"{paper} | {prank} | {r['samples']:,} | {_br_samples(r)} | "
                     f"{r['still_improving']}/{r['br_seeds']} |{by}")
    agree = [rows[i]["method"] for i in with_paper if paper_rank[i] == ours_sub[i]]
    lines += ["", f"Methods whose rank among the paper's six matches the paper's: "
              f"{', '.join(agree) if agree else 'none'}."]
    if result["against_zacl"]:
        lines += ["", "Verdict: 'tied' when the two methods' 95% intervals overlap.", "",
                  "| ZACL - method | difference | 95% CI | Welch p | verdict |",
                  "|---|---|---|---|---|"]
        for c in result["against_zacl"]:
            lines.append(f"| ZACL - {c['method']} | {c['diff']:.1f} | [{c['diff_ci'][0]:.1f}, "
                         f"{c['diff_ci'][1]:.1f}] | {p_text(c.get('welch_p'))} | "
                         f"{c['verdict']} |")
    with open(os.path.join(out, "table1.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    try:
        from zacl.viz.plots import plot_runs, plot_table1

        plot_table1([{"method": r["method"], "mean": r["mean"], "ci": r["ci"],
                      "paper": r["paper"], "samples": r["samples"],
                      "own": r.get("own_mean")} for r in rows],
                    os.path.join(out, "table1.png"),
                    title=f"Exploitability of the {result['team']}, {result['env']} (lower is "
                    "better)")
        plot_runs([os.path.join(out, k) for k in dict.fromkeys(r["key"] for r in rows)],
                  os.path.join(out, "curves.png"),
                  labels=[r["method"] for r in rows if r["primary"]])
    except ImportError as e:  # matplotlib missing: the table is still written
        print(f"table1: no plots ({e})")


def format_table(out: str) -> str:
    with open(os.path.join(out, "table1.md")) as f:
        return f.read()


__all__ = ["DEFAULT_STEPS", "METHODS", "PAPER_ENV", "PAPER_STEPS", "format_table", "table1"]
