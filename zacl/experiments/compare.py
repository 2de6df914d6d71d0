"""Compare methods by exploitability along training, with strong best responses and CIs.

``compare(out, env, methods, ...)`` trains every method for ``steps`` env steps per seed
(``seeds`` seeds, vmapped) and snapshots it at ``points`` evenly spaced budgets. Against
every snapshot it trains ``br_seeds`` independent best responses (MAPPO, no curriculum,
from the default start distribution, :mod:`zacl.evaluation.exploit`) for ``br_mult`` times
the snapshot's training budget, each one vmapped over the method's seeds, and evaluates
them on 1000 episodes per seed. The frozen team is what the method outputs
(:func:`zacl.evaluation.exploit.output_policy`: the pool's mixture for FSP, the Nash
mixture for PSRO, the latest policy otherwise). PSRO plans its generations over its whole
budget, so it can be compared only at one point (``points=1``). It writes

- ``OUT/compare.json``: every figure (per method, point, training seed and BR seed);
- ``OUT/compare.md``: per method and point the best-response return against the frozen
  team, taking per training seed the strongest of its best responses (``max``) and their
  mean, with the mean over training seeds and its 95% bootstrap interval; how many best
  responses were still improving at the end of their budget; and, for every pair of
  methods, the bootstrap interval of the difference, Welch's p and the verdict ("tied"
  when the two methods' 95% intervals overlap, ``stats.verdict``);
- ``OUT/compare.png``: exploitability (strongest BR) against training steps, mean and 95%
  band per method; ``OUT/curves.png``: the training curves.

Layout: ``OUT/<method>/train`` is the training run (resumed from one point to the next:
resuming is exact, so this equals one uninterrupted run); ``OUT/<method>/at-<steps>`` holds
a snapshot (``config.json`` and ``checkpoint.npz``, a loadable run directory) and its best
responses ``br-<r>``. Running the same command again resumes: finished pieces are kept and
interrupted ones continue from their checkpoints. A method is ``NAME`` (an algo) or
``NAME=ALGO,key=value,...`` (config overrides for that method only).
"""

from __future__ import annotations

import functools
import json
import math
import os
import shutil
import time

from zacl.config import SCHEMES, ConfigError, TrainConfig, apply_overrides, same_settings, validate
from zacl.experiments.responses import (
    DEFAULT_BR_MAX_MULT,
    best_response,
    br_seed,
    difference,
    load_record,
    settled,
    strongest,
    supersede_stale,
    trained_on_text,
)
from zacl.experiments.stats import p_text

COMPARE_FILE = "compare.json"


def parse_method(spec: str) -> tuple[str, str, list[str]]:
    """``"NAME"`` or ``"NAME=ALGO,key=value,..."`` -> (name, algo, overrides)."""
    spec = spec.strip()
    if "=" not in spec.split(",")[0]:
        name, algo, rest = spec, spec, []
    else:
        head, *rest = spec.split(",")
        name, algo = (x.strip() for x in head.split("=", 1))
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError("--methods", f"bad method name {name!r} (letters, digits, - and _)")
    if algo not in SCHEMES:
        raise ConfigError("--methods", f"{spec!r}: unknown algo {algo!r} (choose from "
                          f"{', '.join(SCHEMES)})")
    return name, algo, [r.strip() for r in rest if r.strip()]


def budget_points(steps: int, points: int, steps_per_iteration: int) -> list[int]:
    """``points`` budgets evenly spaced up to ``steps``, each a whole number of iterations."""
    if points < 1:
        raise ConfigError("--points", f"must be >= 1, got {points}")
    iters = max(1, math.ceil(steps / steps_per_iteration))
    marks = sorted({max(1, round(iters * k / points)) for k in range(1, points + 1)})
    if len(marks) < points:
        raise ConfigError("--points", f"{steps:,} steps are only {iters} iterations; too few "
                          f"for {points} points")
    return [m * steps_per_iteration for m in marks]


def _plan(env, methods, steps, seeds, points, br_mult, br_seeds, overrides, team,
          br_max_mult=None, br_overrides=()):
    """Validate everything up front (nothing is trained before every check passed), the
    best responses' configs included."""
    from zacl.envs import make
    from zacl.evaluation.exploit import br_config, frozen_capacity
    from zacl.train import Run

    if seeds < 2:
        raise ConfigError("--seeds", "a comparison needs >= 2 seeds per method (3 or more "
                          f"for a confidence interval worth reading), got {seeds}")
    if br_seeds < 1 or br_mult <= 0:
        raise ConfigError("--br-seeds", "need br_seeds >= 1 and br_mult > 0")
    if br_max_mult is not None and br_max_mult < br_mult:
        raise ConfigError("--br-max-mult", f"must be >= --br-mult ({br_mult:g}), got "
                          f"{br_max_mult:g}")
    names = make(env).team_names
    if team not in names:
        raise ConfigError("--team", f"{env} has teams {names[0]!r} and {names[1]!r}, not "
                          f"{team!r}")
    parsed = [parse_method(m) for m in methods]
    names = [p[0] for p in parsed]
    if len(set(names)) != len(names):
        raise ConfigError("--methods", f"method names repeat: {', '.join(names)}")
    if points > 1 and any(SCHEMES[algo] == "psro" for _, algo, _ in parsed):
        raise ConfigError("--points", "psro plans its generations over its whole budget, so "
                          "it cannot be snapshotted along training; use --points 1")
    plan = []
    for name, algo, own in parsed:
        cfg = apply_overrides(TrainConfig.for_env(env, algo), list(overrides) + own)
        validate(cfg)
        spi = cfg.num_envs * (cfg.rollout_len or make(env, **cfg.env_kwargs).horizon)
        pts = budget_points(steps, points, spi)
        run = Run(cfg, seeds, pts[-1], "")
        try:  # the best responses' config and learner, as respond() will build them
            f = run.env.team_names.index(team)
            cap = frozen_capacity(run.trainer, f, "auto")
            Run(br_config(run.cfg, cap, list(br_overrides)), seeds,
                int(round(br_mult * pts[-1])), "", frozen=(f, cap))
        except ConfigError as e:
            msg = str(e)[len(e.option) + 2:]
            raise ConfigError(e.option, f"method {name}'s best responses: {msg}") from None
        plan.append({"name": name, "algo": algo, "cfg": cfg, "overrides": own,
                     "points": pts})
    return plan


#: the parts of the training state ``--from`` copies: the policies, critics, their optimisers
#: and value normalisers (the curriculum's and the scheme's state start fresh unless they
#: have the same structure and shapes as the source's, see :func:`start_from`)
LEARNER_FIELDS = ("actor_params", "critic_params", "actor_opt", "critic_opt", "vnorm")


def start_from(src_dir: str, cfg, seeds: int):
    """An ``init_hook`` that starts a new run of ``cfg`` from the final state of the run in
    ``src_dir``: its actors, critics, optimiser states and value normalisers, and also its
    curriculum state where that has the same structure and shapes (e.g. ZACL's buffer for a
    ``rescore`` or ``p_exp`` variant; a GMM variant starts its window fresh). Everything
    else (env states, iteration count, keys) is the new run's own. Raises ConfigError when
    the source's seeds or network shapes differ."""
    import jax

    from zacl.train import Run, load_run, load_state

    src = load_run(src_dir)
    if src.seeds != seeds:
        raise ConfigError("--from", f"{src_dir} has {src.seeds} seed(s), the comparison "
                          f"--seeds {seeds}; use the same number")
    probe = Run(cfg, seeds, 1, os.path.join(src_dir, ".probe"))
    want, have = probe.state_shapes(), src.state_shapes()

    def shapes(tree):
        return jax.tree.map(lambda x: (x.shape, str(x.dtype)), tree)

    for f in LEARNER_FIELDS:
        a, b = getattr(want, f), getattr(have, f)
        if jax.tree.structure(a) != jax.tree.structure(b) or shapes(a) != shapes(b):
            raise ConfigError("--from", f"{src_dir} has other {f} shapes than this "
                              "comparison's methods (same env, network, hidden and ensemble "
                              "sizes needed)")
    same_cur = (jax.tree.structure(want.buffer) == jax.tree.structure(have.buffer)
                and shapes(want.buffer) == shapes(have.buffer))

    def hook(ts):
        src_ts, _ = load_state(src)
        parts = {f: getattr(src_ts, f) for f in LEARNER_FIELDS}
        if same_cur:
            parts["buffer"] = src_ts.buffer
        return ts.replace(**parts)

    return hook


def _train_to(cfg, seeds, steps, run_dir, progress, log, init_hook=None):
    from zacl.train import CONFIG_FILE, SUMMARY_FILE, Run, load_run, train

    summary_path = os.path.join(run_dir, SUMMARY_FILE)
    if os.path.isfile(summary_path):
        with open(summary_path) as f:
            summary = json.load(f)
        if summary.get("env_steps", 0) == steps:
            return summary
    if os.path.isfile(os.path.join(run_dir, CONFIG_FILE)):  # a checkpoint, or none yet
        run = load_run(run_dir, steps)
        if not same_settings(run.cfg, Run(cfg, seeds, steps, run_dir).cfg):
            raise ConfigError("--methods", f"{run_dir} was trained with another config; use "
                              "another --out or the same options")
        return train(run, resume=True, progress=progress, evaluate=False, log=log)
    return train(Run(cfg, seeds, steps, run_dir, init_hook=init_hook), progress=progress,
                 evaluate=False, log=log)


def in_turn(jobs, log=print, poll_s: float = 20.0) -> None:
    """Run ``jobs``, ``(directory, fn)`` pairs, in order; one whose directory another process
    holds (a method directory two comparisons share, as the ablation families share the
    default ZACL variant) is put off until the others are done, then waited for and run
    (it then mostly reads what the other process finished)."""
    from zacl.rundir import is_locked

    later = [(d, fn) for d, fn in jobs if is_locked(d) or _run_unless_busy(fn)]
    if later:
        log(f"put off, in use by another process: {', '.join(d for d, _ in later)}")
    for d, fn in later:
        while True:
            if is_locked(d):
                log(f"{d}: in use by another process; waiting for it")
                while is_locked(d):
                    time.sleep(poll_s)
            if not _run_unless_busy(fn):
                break


def _run_unless_busy(fn) -> bool:
    """Run ``fn``; True (instead of an error) when it found its directory held by another
    process (the holder started between the check and the run)."""
    from zacl.train import RunDirError

    try:
        fn()
    except RunDirError as e:
        if "in use by another zacl run" not in str(e):
            raise
        return True
    return False


def _finished(out: str, name: str, steps: int, br_seeds: int, br_mult: float,
              br_max_mult: float) -> bool:
    """Whether every best response to ``name``'s snapshot at ``steps`` is finished: its
    record is there, says what it was trained with, and needs no more training."""
    from zacl.evaluation.exploit import EXPLOIT_FILE

    snap = os.path.join(out, name, f"at-{steps}")
    for r in range(br_seeds):
        path = os.path.join(snap, f"br-{r}", EXPLOIT_FILE)
        if not os.path.isfile(path):
            return False
        with open(path) as f:
            rec = json.load(f)
        if "config" not in rec or not settled(rec, int(round(br_mult * steps)),
                                              int(round(br_max_mult * steps))):
            return False
    return True


def _snapshot(run_dir: str, snap: str, steps: int) -> None:
    """Copy the run's checkpoint at ``steps`` into ``snap``, a loadable run directory
    (``snap`` may exist already, holding best responses restored from an archive)."""
    from zacl.train import CKPT_FILE, CONFIG_FILE

    if os.path.isfile(os.path.join(snap, CKPT_FILE)):
        return
    tmp = snap + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    with open(os.path.join(run_dir, CONFIG_FILE)) as f:
        rec = json.load(f)
    rec["total_steps"] = steps
    with open(os.path.join(tmp, CONFIG_FILE), "w") as f:
        json.dump(rec, f, indent=2)
    shutil.copy2(os.path.join(run_dir, CKPT_FILE), os.path.join(tmp, CKPT_FILE))
    for name in ("metrics.jsonl",):
        if os.path.isfile(os.path.join(run_dir, name)):
            shutil.copy2(os.path.join(run_dir, name), os.path.join(tmp, name))
    if not os.path.isdir(snap):
        os.replace(tmp, snap)
        return
    for name in sorted(os.listdir(tmp), key=lambda n: n == CKPT_FILE):  # the checkpoint last
        os.replace(os.path.join(tmp, name), os.path.join(snap, name))
    os.rmdir(tmp)


def compare(out: str, env: str = "predator-prey", methods=("zacl", "mappo"),
            steps: int = 5_000_000, seeds: int = 3, points: int = 3, br_mult: float = 2.0,
            br_seeds: int = 3, team: str = "prey", overrides=(), br_overrides=(),
            progress: bool = True, log=print, after_round=None, start: str | None = None,
            br_max_mult: float = DEFAULT_BR_MAX_MULT) -> dict:
    """See the module docstring. ``after_round()`` is called after every round of best
    responses, once compare's own report is written (``zacl ablate`` writes its own).
    ``start``: a run directory every method starts from (:func:`start_from`); ``steps``
    and the points then count from there. ``br_max_mult``: a best response still improving
    at ``br_mult`` times the snapshot's budget trains on, its budget doubled each time, up
    to this multiple (:func:`zacl.experiments.responses.best_response`)."""
    plan = _plan(env, methods, steps, seeds, points, br_mult, br_seeds, overrides, team,
                 br_max_mult, br_overrides)
    from zacl.rundir import RunLock

    with RunLock(out):  # one process on a comparison at a time
        spec = {"env": env, "methods": list(methods), "steps": steps, "seeds": seeds,
                "points": points, "br_mult": br_mult, "br_max_mult": br_max_mult,
                "br_seeds": br_seeds, "team": team,
                "overrides": list(overrides), "br_overrides": list(br_overrides)}
        if start is not None:
            spec["start"] = os.path.abspath(start)
        spec_path = os.path.join(out, "compare-spec.json")
        if os.path.isfile(spec_path):
            with open(spec_path) as f:
                old = json.load(f)
            if "br_max_mult" not in old and {**old, "br_max_mult": br_max_mult} == spec:
                # made before responses trained on while improving: they do from now on
                log(f"{out}: best responses still improving now train on up to "
                    f"{br_max_mult:g}x (--br-max-mult)")
                with open(spec_path, "w") as f:
                    json.dump(spec, f, indent=2)
                old = spec
            if old != spec:
                diff = sorted(k for k in spec if old.get(k) != spec[k])
                raise ConfigError("--out", f"{out} holds a comparison with other options "
                                  f"({', '.join(diff)}); use the same options or another --out")
        else:
            with open(spec_path, "w") as f:
                json.dump(spec, f, indent=2)
        t0 = time.perf_counter()
        # 0. Best responses trained with other settings than now are moved aside first, so
        # that no report (written after every round) mixes them with the current ones.
        from zacl.rundir import is_locked

        for m in plan:
            for p in m["points"]:
                snap = os.path.join(out, m["name"], f"at-{p}")
                for r in range(br_seeds):
                    br = os.path.join(snap, f"br-{r}")
                    if os.path.isdir(br) and not is_locked(br) and os.path.isfile(
                            os.path.join(snap, "config.json")):
                        supersede_stale(snap, team, br, "auto",
                                        [f"seed={br_seed(m['cfg'].seed, r)}", *br_overrides],
                                        log)
        # 1. Training, with a snapshot at every point.
        def train_method(m):
            mdir = os.path.join(out, m["name"])
            if all(_finished(out, m["name"], p, br_seeds, br_mult, br_max_mult)
                   for p in m["points"]):
                return  # e.g. restored from an archive: no snapshot is needed any more
            with RunLock(mdir):  # (its directory may be shared with another comparison)
                for p in m["points"]:
                    snap = os.path.join(mdir, f"at-{p}")
                    if os.path.isfile(os.path.join(snap, "checkpoint.npz")):
                        continue
                    log(f"{m['name']}: training to {p:,} env steps x {seeds} seed(s)")
                    hook = None if start is None else start_from(start, m["cfg"], seeds)
                    _train_to(m["cfg"], seeds, p, os.path.join(mdir, "train"), progress, log,
                              hook)
                    _snapshot(os.path.join(mdir, "train"), snap, p)

        in_turn([(os.path.join(out, m["name"]), lambda m=m: train_method(m)) for m in plan],
                log)
        # 2. Best responses: the last point first (the headline figure), then along training.
        def respond(m, p, r):
            snap = os.path.join(out, m["name"], f"at-{p}")
            br_steps = int(round(br_mult * p))
            best_response(snap, team, br_steps, os.path.join(snap, f"br-{r}"),
                          br_seed(m["cfg"].seed, r), overrides=br_overrides, progress=progress,
                          log=log, max_steps=int(round(br_max_mult * p)),
                          what=f"{m['name']} at {p:,}: best response {r + 1}/{br_seeds} for "
                          f"{br_steps:,} env steps")

        order = [len(plan[0]["points"]) - 1] + list(range(len(plan[0]["points"]) - 1))
        for r in range(br_seeds):
            jobs = [(os.path.join(out, m["name"], f"at-{m['points'][k]}", f"br-{r}"),
                     functools.partial(respond, m, m["points"][k], r))
                    for k in order for m in plan]
            in_turn(jobs, log)
            result = collect(out)  # a report after every round of best responses
            if after_round is not None:
                after_round()
        result = collect(out)
        result["wall_s"] = round(time.perf_counter() - t0, 1)
        return result


def collect(out: str) -> dict:
    """Read every finished best response under ``out`` and write the report."""
    from zacl.evaluation.exploit import EXPLOIT_FILE

    with open(os.path.join(out, "compare-spec.json")) as f:
        spec = json.load(f)
    rows = []
    for mspec in spec["methods"]:
        name = parse_method(mspec)[0]
        mdir = os.path.join(out, name)
        snaps = sorted((int(d[3:]), d) for d in os.listdir(mdir) if d.startswith("at-")
                       and not d.endswith(".tmp")) if os.path.isdir(mdir) else []
        for p, d in snaps:
            brs = []
            for r in range(spec["br_seeds"]):
                br_dir = os.path.join(mdir, d, f"br-{r}")
                if os.path.isfile(os.path.join(br_dir, EXPLOIT_FILE)):
                    brs.append(load_record(br_dir))
            if brs:
                rows.append({"method": name, "steps": p, **strongest(brs)})
    result = {"spec": spec, "rows": rows, "pairs": _pairs(rows)}
    with open(os.path.join(out, COMPARE_FILE + ".tmp"), "w") as f:
        json.dump(result, f, indent=2)
    os.replace(os.path.join(out, COMPARE_FILE + ".tmp"), os.path.join(out, COMPARE_FILE))
    _write_md(out, result)
    _plot(out, result)
    return result


def _pairs(rows):
    """For every point and pair of methods with the same budget: the difference, its
    interval, Welch's p and the verdict (``responses.difference``)."""
    out = []
    by_point: dict[int, list[dict]] = {}
    for r in rows:
        by_point.setdefault(r["steps"], []).append(r)
    for steps, rs in sorted(by_point.items()):
        for i in range(len(rs)):
            for j in range(i + 1, len(rs)):
                a, b = rs[i], rs[j]
                d = difference(a["max_br"], b["max_br"], (a["method"], b["method"]))
                if d is not None:
                    out.append({"steps": steps, "a": a["method"], "b": b["method"], **d})
    return out


def pick_setting(result: dict, default: str) -> tuple[str, str]:
    """A tuning sweep's choice from a comparison ``result`` whose methods are settings of
    one method: ``(setting, why)``. At the last point, the lowest (by strongest-best-response
    exploitability) of the settings better than ``default`` beyond noise replaces it
    (``stats.verdict``: the two 95% intervals apart; a tie is no evidence for a change), so
    a setting lower by mean but tied does not block one that is better beyond noise;
    ``why`` says "provisional" while best responses are still missing."""
    rows = result["rows"]
    if not rows:
        return default, "provisional: nothing measured yet"
    last = max(r["steps"] for r in rows)
    at = {r["method"]: r for r in rows if r["steps"] == last}
    names = [parse_method(m)[0] for m in result["spec"]["methods"]]
    full = sum(n in at and at[n]["br_seeds_done"] == result["spec"]["br_seeds"] for n in names)
    note = "" if full == len(names) else f" (provisional: {full}/{len(names)} settings " \
        "fully measured)"
    if default not in at:
        return default, "the default is not measured yet" + note
    best = min(at.values(), key=lambda r: r["max_mean"])
    if best["method"] == default:
        return default, "the default is lowest" + note
    better = []  # the settings better than the default beyond noise, lowest first
    for r in sorted(at.values(), key=lambda r: r["max_mean"]):
        d = None if r["method"] == default else difference(
            r["max_br"], at[default]["max_br"], (r["method"], default))
        if d is not None and d["verdict"] == f"{r['method']} better":
            better.append(r["method"])
    if better and better[0] == best["method"]:
        return best["method"], "lower than the default beyond noise" + note
    if better:
        return better[0], (f"better than the default beyond noise; {best['method']} is "
                           "lower by mean but tied with the default" + note)
    return default, f"{best['method']} is lowest but tied with the default" + note


def br_steps_text(r: dict) -> str:
    """A summary row's best-response budget: "4.00M", or "4.00M-8.00M" when some trained
    on longer than others."""
    lo, hi = r.get("br_steps_min", r["br_steps"]), r["br_steps"]
    return f"{hi / 1e6:.2f}M" if lo == hi else f"{lo / 1e6:.2f}M-{hi / 1e6:.2f}M"


def _write_md(out, result):
    spec = result["spec"]
    lines = [f"# Exploitability of the {spec['team']} along training ({spec['env']})", "",
             f"Methods: {', '.join(spec['methods'])}; {spec['seeds']} training seeds each, "
             f"{spec['steps']:,} env steps per seed, snapshots at {spec['points']} points. "
             f"Against every snapshot {spec['br_seeds']} best responses (MAPPO, no curriculum, "
             f"from the default start distribution, {spec['br_mult']:g}x the snapshot's "
             f"training steps{trained_on_text(spec)}), each evaluated on 1000 episodes per "
             "training seed. 'strongest "
             "BR' takes per training seed the best of its best responses; lower is better. "
             "Intervals: 95% bootstrap over training seeds. One sample = one joint step of "
             "one environment.", "",
             "| method | env steps | frozen | strongest BR: mean [95% CI] | mean BR: mean "
             "[95% CI] | BR seeds | BR steps | BRs still improving | per seed (strongest) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        frozen = r.get("frozen_policy", "").replace(" policy", "")
        lines.append(
            f"| {r['method']} | {r['steps']:,} | {frozen} | {r['max_mean']:.1f} "
            f"[{r['max_ci'][0]:.1f}, "
            f"{r['max_ci'][1]:.1f}] | {r['mean_mean']:.1f} [{r['mean_ci'][0]:.1f}, "
            f"{r['mean_ci'][1]:.1f}] | {r['br_seeds_done']}/{spec['br_seeds']} | "
            f"{br_steps_text(r)} | {r['still_improving']} | "
            f"{', '.join(f'{x:.1f}' for x in r['max_br'])} |")
    if result["pairs"]:
        lines += ["", "Verdict: 'tied' when the two methods' 95% intervals overlap.", "",
                  "| env steps | difference (strongest BR) | 95% CI | Welch p | verdict |",
                  "|---|---|---|---|---|"]
        for p in result["pairs"]:
            lines.append(f"| {p['steps']:,} | {p['a']} - {p['b']} = {p['diff']:.1f} | "
                         f"[{p['diff_ci'][0]:.1f}, {p['diff_ci'][1]:.1f}] | "
                         f"{p_text(p.get('welch_p'))} | {p['verdict']} |")
    with open(os.path.join(out, "compare.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def _plot(out, result):
    try:
        from zacl.viz.plots import plot_compare, plot_runs
    except ImportError:  # pragma: no cover - plots are optional
        return
    try:
        plot_compare(result, os.path.join(out, "compare.png"))
        last = f"at-{max(r['steps'] for r in result['rows'])}" if result["rows"] else ""
        runs = []
        for m in result["spec"]["methods"]:  # the training run, else its last snapshot
            d = os.path.join(out, parse_method(m)[0], "train")
            if not os.path.isfile(os.path.join(d, "metrics.jsonl")) and last:
                d = os.path.join(os.path.dirname(d), last)
            if os.path.isfile(os.path.join(d, "metrics.jsonl")):
                runs.append(d)
        if runs:
            plot_runs(runs, os.path.join(out, "curves.png"),
                      labels=[os.path.basename(os.path.dirname(d)) for d in runs],
                      exploit=[])
    except ImportError as e:
        print(f"compare: no plots ({e})")


def format_report(out: str) -> str:
    with open(os.path.join(out, "compare.md")) as f:
        return f.read()


__all__ = ["budget_points", "collect", "compare", "format_report", "parse_method",
           "pick_setting"]
