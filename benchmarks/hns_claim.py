"""The curriculum issue's hide-and-seek comparisons, with the buffer live.

- ``ramp``: cooperative Ramp-Use. Uniform starts (MAPPO: rho_0, whose spawns are uniform)
  against ZACL with the easy prior (``prior_states=200``) and the same with ``drop_solved``
  (VACL-style: no candidate in which a seeker is inside the room or sees the hider enters
  the buffer). The measure is the success rate from rho_0: along training from the
  evaluation episodes every log point plays (``eval/ep/success``, 64 per seed), and at the
  end from 1000 episodes per seed.
- ``hns``: the hide-and-seek quadrant game, ZACL against MAPPO at equal samples; the
  phases each seed reached (detected on the evaluation episodes from rho_0) and the teams'
  returns from rho_0 at the end (1000 episodes per seed).

Both use the MLP setting (``network=mlp hidden=64,64``: the attention network runs at
about 1k env steps/s on 2 CPU cores) and 3 seeds, vmapped in one process per method.

    python benchmarks/hns_claim.py ramp --out /work/runs/ramp-claim [--steps 3e6]
    python benchmarks/hns_claim.py hns --out /work/runs/hns-claim [--steps 3e6]

Resumable: run the same command again and finished methods are kept, interrupted ones
continue from their checkpoints. Writes OUT/report.md, OUT/report.json and OUT/curves.png
(means over seeds with 95% bootstrap bands). Not part of CI.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import jax
import numpy as np

from zacl.config import TrainConfig, apply_overrides, validate
from zacl.experiments.compare import _train_to, parse_method
from zacl.experiments.stats import bootstrap_ci, bootstrap_diff_ci, p_text, verdict, welch_p

COMMON = ["network=mlp", "hidden=64,64"]
STUDIES = {
    "ramp": {
        "env": "hide-and-seek-ramp-use",
        "methods": ["uniform=mappo", "zacl=zacl,prior_states=200",
                    "zacl-drop=zacl,prior_states=200,drop_solved=true"],
        "baseline": "uniform",
        "measures": ["ep/success", "ep/ramp_max_move", "ep/seeker_max_height"],
    },
    "hns": {
        "env": "hide-and-seek",
        "methods": ["mappo", "zacl"],
        "baseline": "mappo",
        "measures": ["hider_return", "seeker_return", "ep/hiders_in_room_frac",
                     "ep/door_sealed_prep"],
    },
}
PHASES = ("running_and_chasing", "fort_building", "ramp_use", "ramp_defense")
FINAL_EPISODES = 1000


def _records(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def _final_eval(run_dir, seeds):
    """Per seed the mean of every episode statistic over FINAL_EPISODES episodes from rho_0
    with the trained policies (cached in run_dir/final_eval.json)."""
    path = os.path.join(run_dir, "final_eval.json")
    if os.path.isfile(path):
        with open(path) as f:
            return json.load(f)
    from zacl.evaluation.play import make_episode_stats
    from zacl.train import load_run, load_state

    run = load_run(run_dir)
    ts, _ = load_state(run)
    stats = make_episode_stats(run.trainer, FINAL_EPISODES)
    keys = jax.random.split(jax.random.PRNGKey(20_000), seeds)
    out = {k: [float(x) for x in np.asarray(v)] for k, v in stats(keys, ts.actor_params).items()}
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    return out


def _per_seed(rec, key, seeds):
    """``key`` of one log record per seed: from ``per_seed`` where logged, else the
    record's mean (runs before per-seed evaluation values were logged), else None."""
    v = (rec.get("per_seed") or {}).get(key)
    if v is not None:
        return v
    return None if rec.get(key) is None else [rec[key]] * seeds


def _curve(records, key, seeds):
    """(steps, (seeds, points)) of ``key`` over the log points that have it."""
    steps, vals = [], []
    for r in records:
        v = _per_seed(r, key, seeds)
        if v is not None:
            steps.append(r["env_steps"])
            vals.append(v)
    return np.asarray(steps), np.asarray(vals, np.float64).reshape(len(vals), seeds).T


def _phases(env_name, records, seeds):
    """Per seed: the env step at which each phase was first reached (None if never), by
    the phase detector run on that seed's evaluation episodes from rho_0 (training logs
    the detector's reading of the mean over seeds)."""
    from zacl.envs import make
    from zacl.evaluation.phases import detector_for

    out = []
    for s in range(seeds):
        det = detector_for(make(env_name))
        got = {}
        for r in records:
            keys = [k for k in (r.get("per_seed") or {}) if k.startswith("eval/")]
            if not keys:
                continue
            rec = {"env_steps": r["env_steps"],
                   **{k[len("eval/"):]: r["per_seed"][k][s] for k in keys}}
            for k, v in det.update(rec).items():
                if k.endswith("_step") and v is not None and v >= 0:
                    got.setdefault(k[len("phase/"):-len("_step")], int(v))
        out.append({n: got.get(n) for n in PHASES})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study", choices=sorted(STUDIES))
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=float, default=3e6)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", default="", help="comma-separated method names to train")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    study = STUDIES[args.study]
    env, steps, seeds = study["env"], int(args.steps), args.seeds
    os.makedirs(args.out, exist_ok=True)
    plan = []
    for spec in study["methods"]:
        name, algo, own = parse_method(spec)
        cfg = apply_overrides(TrainConfig.for_env(env, algo), COMMON + own)
        validate(cfg)
        plan.append((name, cfg, own))
    only = {x for x in args.only.split(",") if x}
    for name, cfg, _ in plan:
        if only and name not in only:
            continue
        print(f"{name}: training to {steps:,} env steps x {seeds} seeds", flush=True)
        _train_to(cfg, seeds, steps, os.path.join(args.out, name), not args.no_progress,
                  print)
    report(args.out, args.study, plan, steps, seeds)
    return 0


def report(out, study_name, plan, steps, seeds):
    study = STUDIES[study_name]
    result = {"env": study["env"], "steps": steps, "seeds": seeds, "methods": {}}
    for name, _cfg, own in plan:
        run_dir = os.path.join(out, name)
        summary = os.path.join(run_dir, "summary.json")
        if not os.path.isfile(summary):
            continue
        recs = _records(run_dir)
        final = _final_eval(run_dir, seeds)
        m = {"overrides": own, "final": final, "curves": {}}
        for key in study["measures"]:
            st, v = _curve(recs, f"eval/{key}", seeds)
            m["curves"][key] = {"steps": st.tolist(), "per_seed": v.tolist()}
        if study_name == "hns":
            m["phases"] = _phases(study["env"], recs, seeds)
        last = recs[-1]
        m["buffer"] = {k: last[k] for k in last if k.startswith("buffer/")}
        m["train_success"] = last.get("ep/success")
        result["methods"][name] = m
    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump(result, f, indent=2)
    lines = [f"# {study['env']}: {steps:,} env steps x {seeds} seeds, MLP 64-64", "",
             f"Final figures: {FINAL_EPISODES} episodes per seed from rho_0; mean over seeds "
             "[95% bootstrap interval].", ""]
    names = list(result["methods"])
    head = "| method | " + " | ".join(study["measures"]) + " |"
    lines += [head, "|" + "---|" * (len(study["measures"]) + 1)]
    for name in names:
        fin = result["methods"][name]["final"]
        cells = []
        for key in study["measures"]:
            v = np.asarray(fin[key])
            lo, hi = bootstrap_ci(v)
            cells.append(f"{v.mean():.3f} [{lo:.3f}, {hi:.3f}] (seeds: "
                         + ", ".join(f"{x:.3f}" for x in v) + ")")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    base = study["baseline"]
    if base in result["methods"]:
        lines += ["", f"Differences from {base} (method - {base}, its 95% interval and "
                  "Welch's p; 'tied' when the two methods' 95% intervals overlap):", ""]
        for name in names:
            if name == base:
                continue
            for key in study["measures"]:
                a = result["methods"][name]["final"][key]
                b = result["methods"][base]["final"][key]
                lo, hi = bootstrap_diff_ci(a, b)
                tag = verdict(a, b, ("lower", "higher"))
                tag = tag if tag == "tied" else tag.split()[0]  # "lower better" -> "lower"
                lines.append(f"- {name} {key}: {np.mean(a) - np.mean(b):+.3f} "
                             f"[{lo:+.3f}, {hi:+.3f}] (Welch p {p_text(welch_p(a, b))}) {tag}")
    if study_name == "hns":
        lines += ["", "Phases reached (env step of first detection per seed; - = never):", ""]
        for name in names:
            ph = result["methods"][name]["phases"]
            cells = ["/".join("-" if p[n] is None else f"{p[n] / 1e6:.2f}M" for p in ph)
                     for n in PHASES]
            pairs = zip(PHASES, cells, strict=True)
            lines.append(f"- {name}: " + "; ".join(f"{n} {c}" for n, c in pairs))
    lines += ["", "Buffer at the end (last log point, per seed where logged):", ""]
    for name in names:
        b = result["methods"][name]["buffer"]
        if b:
            keep = ("buffer/size", "buffer/evicted", "buffer/score_ratio",
                    "buffer/solved_candidates", "buffer/rho0_dist")
            lines.append(f"- {name}: " + ", ".join(
                f"{k[7:]} {np.round(np.asarray(b[k], float), 2).tolist()}" for k in keep
                if k in b))
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    _plot(out, result, study)
    print("\n".join(lines))


def _plot(out, result, study):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    keys = study["measures"]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.5 * len(keys), 3.4), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        for name, m in result["methods"].items():
            c = m["curves"][key]
            st, v = np.asarray(c["steps"]), np.asarray(c["per_seed"])
            if v.size == 0:
                continue
            mean = v.mean(0)
            band = np.array([bootstrap_ci(v[:, j]) for j in range(v.shape[1])])
            ax.plot(st / 1e6, mean, label=name)
            ax.fill_between(st / 1e6, band[:, 0], band[:, 1], alpha=0.2)
        ax.set_xlabel("env steps (M)")
        ax.set_title(f"{key} from rho_0 (64 episodes/seed)", fontsize=9)
        ax.legend(fontsize=8)
    fig.suptitle(f"{result['env']}: mean over {result['seeds']} seeds, 95% bootstrap band",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "curves.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
