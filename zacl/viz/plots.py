"""Learning-curve figures from ``zacl train`` run directories, and the Table 1 bar chart.

:func:`plot_runs` reads each run directory's ``config.json`` (optional: it gives the default
label) and ``metrics.jsonl`` (one record per host-loop call, see :mod:`zacl.train`) and draws
one figure with, as the data allow:

- the team-0 return per episode against env steps (per seed; the games are zero-sum, so the
  other team's curve is its mirror image), mean over seeds with a min-max band from
  ``per_seed``;
- for curriculum runs, the diagnostics that show the buffer at work: the mean score of the
  buffer's states against that of fresh default initial states, the buffer size against
  its capacity, inserts and evictions per iteration, the effective sample size of the
  sampling weights (as a share of the stored states), the mean age of stored and of sampled
  states, the stored states' distance from rho_0 (``buffer/rho0_dist``) and the share of
  episodes started from the buffer;
- exploitability: the best-response learning curve of every ``exploit.json`` with its final
  mean +- std;
- hide-and-seek: the current phase (``phase/current``) and every ``ep/...`` episode
  statistic (training episodes solid; where logged, the evaluation episodes from the
  default distribution, ``eval/ep/...``, dashed), with dotted vertical lines where each
  phase was first reached (``phase/<name>_step``). A statistic that holds one value in
  every record of every run (at least 2 records each) is named in the title instead.

:func:`plot_table1` draws our exploitability per method beside the paper's numbers.

matplotlib is imported lazily (``pip install '.[plot]'``) and only its Agg canvas is used,
so the global pyplot backend of an interactive session is left alone. Nothing is printed.
"""

from __future__ import annotations

import glob
import json
import math
import os
import textwrap
from collections.abc import Sequence

import numpy as np

_INSTALL_HINT = ("plotting needs matplotlib: pip install matplotlib (from a zacl checkout: "
                 "pip install '.[plot]')")


def _matplotlib():
    """Import matplotlib's object-oriented API with the Agg canvas, or explain how to get it."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ImportError(_INSTALL_HINT) from e
    return Figure, FigureCanvasAgg


# ---- reading runs ---------------------------------------------------------------------------
def read_metrics(path: str) -> list[dict]:
    """The records of a ``metrics.jsonl`` file (a truncated last line, from a run still being
    written, is skipped). Raises ``ValueError`` naming the file if it is missing or empty."""
    if not os.path.isfile(path):
        raise ValueError(f"no metrics file: {path} does not exist")
    with open(path) as f:
        lines = [ln for ln in f.read().splitlines() if ln.strip()]
    records = []
    for i, line in enumerate(lines):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            if i == len(lines) - 1 and records:
                break  # partial final write
            raise ValueError(f"{path}, line {i + 1}: not valid JSON ({e})") from e
        if not isinstance(rec, dict):
            raise ValueError(f"{path}, line {i + 1}: expected a JSON object, got {rec!r}")
        records.append(rec)
    if not records:
        raise ValueError(f"metrics file {path} is empty: the run has logged nothing yet")
    if not any("env_steps" in r for r in records):
        raise ValueError(f"metrics file {path} has no 'env_steps' field in any record")
    return records


class _Run:
    """One run directory: its label, records and the series drawn from them."""

    def __init__(self, run_dir: str, label: str | None):
        self.dir = run_dir
        self.records = read_metrics(os.path.join(run_dir, "metrics.jsonl"))
        cfg_path = os.path.join(run_dir, "config.json")
        self.config: dict = {}
        if os.path.isfile(cfg_path):
            try:
                with open(cfg_path) as f:
                    self.config = json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"{cfg_path}: not valid JSON ({e})") from e
        inner = self.config.get("config", {}) if isinstance(self.config, dict) else {}
        self.algo = inner.get("algo")
        self.curriculum = bool(inner.get("curriculum", False))
        self.score = inner.get("score") if self.curriculum else None
        base = os.path.basename(os.path.normpath(run_dir))
        self.label = label if label is not None else (f"{self.algo} {base}" if self.algo
                                                      else base)
        self.teams = self._team_names()

    def _team_names(self) -> list[str]:
        names: list[str] = []
        for rec in self.records:
            for k, v in rec.items():
                if k.endswith("_return") and "/" not in k and _is_number(v) and k not in names:
                    names.append(k)
        return [k[: -len("_return")] for k in names]

    def series(self, key: str):
        """(env_steps, values) over the records where ``key`` is a finite number."""
        xs, ys = [], []
        for rec in self.records:
            v = rec.get(key)
            if "env_steps" in rec and _is_number(v) and math.isfinite(v):
                xs.append(rec["env_steps"])
                ys.append(v)
        return np.asarray(xs, float), np.asarray(ys, float)

    def seed_band(self, key: str):
        """(env_steps, min, max) over seeds from ``per_seed[key]``, or None with one seed."""
        xs, lo, hi = [], [], []
        for rec in self.records:
            vals = (rec.get("per_seed") or {}).get(key)
            if "env_steps" not in rec or not isinstance(vals, list) or len(vals) < 2:
                continue
            arr = np.asarray([v for v in vals if _is_number(v)], float)
            if arr.size < 2:
                continue
            xs.append(rec["env_steps"])
            lo.append(arr.min())
            hi.append(arr.max())
        if not xs:
            return None
        return np.asarray(xs, float), np.asarray(lo), np.asarray(hi)

    def num_seeds(self) -> int:
        s = self.config.get("seeds") if isinstance(self.config, dict) else None
        if isinstance(s, int):
            return s
        per = self.records[-1].get("per_seed") or {}
        return max((len(v) for v in per.values() if isinstance(v, list)), default=1)

    def keys_with_prefix(self, prefix: str) -> list[str]:
        keys: list[str] = []
        for rec in self.records:
            for k, v in rec.items():
                if k.startswith(prefix) and _is_number(v) and k not in keys:
                    keys.append(k)
        return keys

    def phase_steps(self) -> dict[str, float]:
        """``{phase name: env step first reached}`` from the ``phase/<name>_step`` keys."""
        out = {}
        for key in self.keys_with_prefix("phase/"):
            if not key.endswith("_step"):
                continue
            _, y = self.series(key)
            y = y[y >= 0]
            if y.size:
                out[key[len("phase/"): -len("_step")]] = float(y.min())
        return out


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _load_exploit(path: str) -> dict:
    if not os.path.isfile(path):
        raise ValueError(f"no exploitability file: {path} does not exist")
    try:
        with open(path) as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from e
    for key in ("team", "br_team", "br_return_mean"):
        if key not in data:
            raise ValueError(f"{path}: exploitability file lacks the {key!r} field")
    return data


def _find_exploits(run_dir: str) -> list[str]:
    found = sorted(glob.glob(os.path.join(run_dir, "exploit*", "exploit.json")))
    direct = os.path.join(run_dir, "exploit.json")
    return ([direct] if os.path.isfile(direct) else []) + found


# ---- plotting -------------------------------------------------------------------------------
def plot_runs(run_dirs: Sequence[str] | str, out_png: str, labels: Sequence[str] | None = None,
              exploit: Sequence[str] | None = None) -> str:
    """Draw the learning curves of ``run_dirs`` into ``out_png``; return ``out_png``.

    ``labels`` (one per run) default to ``"<algo> <dir basename>"``. ``exploit`` is a list of
    ``exploit.json`` paths; when it is ``None`` each run's ``RUN_DIR/exploit.json`` and
    ``RUN_DIR/exploit*/exploit.json`` are used. Raises ``ValueError`` naming the file when a
    run's ``metrics.jsonl`` is missing, empty or malformed, and ``ImportError`` without
    matplotlib.
    """
    if isinstance(run_dirs, str):
        run_dirs = [run_dirs]
    if not run_dirs:
        raise ValueError("plot_runs needs at least one run directory")
    if labels is not None and len(labels) != len(run_dirs):
        raise ValueError(f"got {len(labels)} labels for {len(run_dirs)} run directories")
    Figure, FigureCanvasAgg = _matplotlib()
    runs = [_Run(d, None if labels is None else labels[i]) for i, d in enumerate(run_dirs)]
    colors = [f"C{i % 10}" for i in range(len(runs))]

    exploits: list[tuple[str, dict, str]] = []  # (path, data, colour)
    if exploit is None:
        for run, color in zip(runs, colors, strict=True):
            for p in _find_exploits(run.dir):  # labelled with the run they measure
                data = _load_exploit(p)
                data.setdefault("label", run.label)
                exploits.append((p, data, color))
    else:
        for i, p in enumerate(exploit):
            owner = [c for r, c in zip(runs, colors, strict=True)
                     if os.path.abspath(p).startswith(os.path.abspath(r.dir) + os.sep)]
            color = owner[0] if owner else f"C{(len(runs) + i) % 10}"
            exploits.append((p, _load_exploit(p), color))

    panels = []  # draw(ax) callables, in figure order
    team0 = []
    for run in runs:
        if run.teams and run.teams[0] not in team0:
            team0.append(run.teams[0])
    for team in team0:
        panels.append(lambda ax, team=team: _draw_returns(ax, runs, colors, team))
    # A run without a config says nothing about its curriculum: judge it by its buffer.
    cur_runs = [r for r in runs if r.curriculum or (
        not r.config and np.any(r.series("buffer_size")[1] > 0))]
    if cur_runs:
        cur_colors = [colors[runs.index(r)] for r in cur_runs]
        panels.append(lambda ax: _draw_scores(ax, cur_runs, cur_colors))
        panels.append(lambda ax: _draw_buffer_size(ax, cur_runs, cur_colors))
        for keys, ylabel, title in _BUFFER_PANELS:
            if any(r.series(keys[0])[0].size for r in cur_runs):
                panels.append(lambda ax, keys=keys, ylabel=ylabel, title=title: _draw_keys(
                    ax, cur_runs, cur_colors, keys, ylabel, title))
        if any(r.series("from_buffer_frac")[0].size for r in cur_runs):
            panels.append(lambda ax: _draw_series(
                ax, cur_runs, cur_colors, "from_buffer_frac",
                "fraction of episodes started from buffer",
                title="curriculum: episodes started from the buffer"))
    if exploits:
        panels.append(lambda ax: _draw_exploit(ax, exploits))
    first_phase_panel = len(panels)
    if any(r.keys_with_prefix("phase/current") for r in runs):
        panels.append(lambda ax: _draw_series(ax, runs, colors, "phase/current",
                                              "hide-and-seek phase (0-4)", step=True))
    ep_keys, constant = episode_panels(runs)
    for key in ep_keys:
        panels.append(lambda ax, key=key: _draw_series(ax, runs, colors, key,
                                                       key[len("ep/"):].replace("_", " ")
                                                       + " per episode", also=f"eval/{key}"))
    if not panels:
        raise ValueError("nothing to plot: no '<team>_return', buffer, exploitability, phase/ "
                         f"or ep/ metrics in {', '.join(r.dir for r in runs)}")

    ncols = 1 if len(panels) == 1 else 2 if len(panels) <= 4 else 3
    nrows = math.ceil(len(panels) / ncols)
    fig = Figure(figsize=(6.0 * ncols, 4.0 * nrows), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    phase_lines = [(r.phase_steps(), c) for r, c in zip(runs, colors, strict=True)]
    for i, (ax, draw) in enumerate(zip(axes, panels, strict=False)):
        draw(ax)
        if i >= first_phase_panel:
            _draw_phase_lines(ax, phase_lines)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    seeds = sorted({r.num_seeds() for r in runs})
    band = "; lines: mean over seeds, bands: min-max over seeds" if seeds[-1] > 1 else ""
    title = (f"{', '.join(r.label for r in runs)}  (seeds per run: "
             f"{', '.join(str(s) for s in seeds)}{band})")
    if constant:
        title += "\n" + textwrap.fill("constant in every run, not drawn: " + ", ".join(
            f"{k[len('ep/'):]} = {v:g}" for k, v in constant.items()), width=60 * ncols)
    fig.suptitle(title, fontsize=10)
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    fig.savefig(out_png)
    return out_png


def episode_panels(runs) -> tuple[list[str], dict[str, float]]:
    """The ``ep/...`` statistics to draw, and those left out because they hold one value in
    every record of every run, training and evaluation episodes alike (e.g. box statistics
    of the Ramp-Use task, which has no box): ``(keys, {key: value})``. A run with fewer than
    2 records of a statistic keeps it drawn (one value says nothing about constancy)."""
    keys: list[str] = []
    for run in runs:
        keys += [k for k in run.keys_with_prefix("ep/") if k not in keys]
    drawn, constant = [], {}
    for key in keys:
        per_run = [r.series(key)[1] for r in runs]
        vals = np.concatenate(per_run + [r.series(f"eval/{key}")[1] for r in runs])
        if min(v.size for v in per_run) >= 2 and np.all(vals == vals[0]):
            constant[key] = float(vals[0])
        else:
            drawn.append(key)
    return drawn, constant


def _steps_axis(ax):
    ax.set_xlabel("env steps (per seed)")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))


def _draw_returns(ax, runs, colors, team):
    for run, color in zip(runs, colors, strict=True):
        if not run.teams or run.teams[0] != team:
            continue
        key = f"{team}_return"
        x, y = run.series(key)
        n = run.num_seeds()
        ax.plot(x, y, color=color, lw=1.2,
                label=f"{run.label} ({n} seed{'s' if n != 1 else ''})")
        band = run.seed_band(key)
        if band is not None:
            ax.fill_between(band[0], band[1], band[2], color=color, alpha=0.2, lw=0)
    ax.set_title(f"{team} return during training")
    ax.set_ylabel(f"{team} return per episode")
    _steps_axis(ax)
    ax.legend(fontsize=8)


def _draw_scores(ax, runs, colors):
    for run, color in zip(runs, colors, strict=True):
        x, y = run.series("buffer_mean_score")
        if x.size:
            ax.plot(x, y, color=color, lw=1.2, label=f"{run.label}: buffer states")
        x, y = run.series("buffer/default_mean_score")
        if x.size:
            ax.plot(x, y, color=color, lw=1.0, ls="--", label=f"{run.label}: default states")
    scores = sorted({r.score for r in runs if r.score})
    ax.set_title("curriculum: mean state score" + (f" ({', '.join(scores)})" if scores else ""))
    ax.set_ylabel("mean state score")
    _steps_axis(ax)
    ax.legend(fontsize=8)


#: further curriculum panels: (keys (first solid, second dashed), y label, title)
_BUFFER_PANELS = (
    (("buffer/inserted", "buffer/evicted"), "states per iteration",
     "curriculum: inserted (solid) and evicted (dashed)"),
    (("buffer/ess_frac",), "ESS / states stored",
     "curriculum: effective sample size of the sampling weights"),
    (("buffer/age_stored", "buffer/age_sampled"), "iterations since insertion",
     "curriculum: age of stored (solid) and sampled (dashed) states"),
    (("buffer/rho0_dist",), "distance to rho_0 / rho_0's own",
     "curriculum: stored states' distance from rho_0 (1 = like rho_0)"),
)


def _draw_keys(ax, runs, colors, keys, ylabel, title):
    """Up to two metrics per run, the first solid, the second dashed."""
    for run, color in zip(runs, colors, strict=True):
        for key, ls in zip(keys, ("-", "--"), strict=False):
            x, y = run.series(key)
            if x.size:
                ax.plot(x, y, color=color, lw=1.2, ls=ls,
                        label=f"{run.label}: {key.split('/')[-1]}")
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    _steps_axis(ax)
    ax.legend(fontsize=8)


def _draw_buffer_size(ax, runs, colors):
    caps = sorted({r.config.get("config", {}).get("capacity") for r in runs
                   if r.config and r.config.get("config", {}).get("capacity")})
    for cap in caps:
        ax.axhline(cap, color="grey", ls=":", lw=1.0)
    for run, color in zip(runs, colors, strict=True):
        x, y = run.series("buffer_size")
        if not x.size:
            continue
        ax.plot(x, y, color=color, lw=1.2, label=run.label)
        band = run.seed_band("buffer_size")
        if band is not None:
            ax.fill_between(band[0], band[1], band[2], color=color, alpha=0.2, lw=0)
    ax.set_ylim(bottom=0)
    ax.set_title("curriculum buffer size" + (f" (dotted: capacity {', '.join(map(str, caps))})"
                                             if caps else ""))
    ax.set_ylabel("states in buffer")
    _steps_axis(ax)
    ax.legend(fontsize=8)


def _draw_exploit(ax, exploits):
    for path, data, color in exploits:
        name = data.get("label") or os.path.basename(os.path.dirname(os.path.abspath(path)))
        mean, std = float(data["br_return_mean"]), float(data.get("br_return_std", 0.0))
        still = " (still improving)" if data.get("still_improving") else ""
        label = (f"{name}: {data['br_team']} BR vs {data['team']}: {mean:.1f} +- {std:.1f}"
                 f"{still}")
        curve = np.asarray(data.get("curve") or [], float).reshape(-1, 2)
        if curve.size:
            ax.plot(curve[:, 0], curve[:, 1], color=color, lw=1.2, label=label)
            x_end = curve[-1, 0]
        else:
            x_end = 0.0
            ax.plot([], [], color=color, label=label)
        ax.errorbar([x_end], [mean], yerr=[std], color=color, fmt="o", capsize=4, ms=5)
    teams = sorted({d["br_team"] for _, d, _ in exploits})
    ax.set_title("exploitability: best response to the frozen policy")
    ax.set_ylabel(f"{'/'.join(teams)} best-response return per episode")
    ax.set_xlabel("best-response training env steps")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    ax.legend(fontsize=8)


def _draw_series(ax, runs, colors, key, ylabel, step=False, title=None, also=None):
    """One metric per run; ``also`` is a second key drawn dashed (the same statistic over
    the default-distribution evaluation episodes, ``eval/...``), where a run has it."""
    for run, color in zip(runs, colors, strict=True):
        x, y = run.series(key)
        if x.size:
            if step:
                ax.step(x, y, where="post", color=color, lw=1.2, label=run.label)
            else:
                ax.plot(x, y, color=color, lw=1.2, label=run.label)
        if also is not None:
            xa, ya = run.series(also)
            if xa.size:
                ax.plot(xa, ya, color=color, lw=1.0, ls="--",
                        label=f"{run.label}, episodes from rho_0")
    ax.set_title(title or key)
    ax.set_ylabel(ylabel)
    _steps_axis(ax)
    ax.legend(fontsize=8)


def _draw_phase_lines(ax, phase_lines):
    for steps, color in phase_lines:
        for name, x in steps.items():
            ax.axvline(x, color=color, ls=":", lw=1.0)
            ax.annotate(name, (x, 0.03), xycoords=("data", "axes fraction"), rotation=90,
                        va="bottom", ha="right", fontsize=8, color=color,
                        xytext=(-2, 0), textcoords="offset points")


def _fmt_samples(s) -> str:
    if _is_number(s):
        for div, unit in ((1e9, "B"), (1e6, "M"), (1e3, "k")):
            if abs(s) >= div:
                return f"{s / div:g}{unit}"
        return f"{s:g}"
    return "" if s is None else str(s)


def plot_compare(result: dict, out_png: str) -> str:
    """Exploitability against training steps from :func:`zacl.experiments.compare.collect`:
    per method the mean over training seeds of the strongest best response, with its 95%
    bootstrap band; dots are the training seeds."""
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(7.0, 4.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    spec = result["spec"]
    names = []
    for r in result["rows"]:
        if r["method"] not in names:
            names.append(r["method"])
    for i, name in enumerate(names):
        rows = sorted((r for r in result["rows"] if r["method"] == name),
                      key=lambda r: r["steps"])
        x = np.array([r["steps"] for r in rows], float)
        y = np.array([r["max_mean"] for r in rows])
        lo = np.array([r["max_ci"][0] for r in rows])
        hi = np.array([r["max_ci"][1] for r in rows])
        c = f"C{i % 10}"
        ax.plot(x, y, "-o", color=c, lw=1.5, label=name)
        ax.fill_between(x, lo, hi, color=c, alpha=0.2, lw=0)
        for r in rows:
            ax.scatter([r["steps"]] * len(r["max_br"]), r["max_br"], color=c, s=10, alpha=0.6)
    ax.set_xlabel("training env steps (per seed)")
    ax.set_ylabel(f"best-response return vs frozen {spec['team']}")
    done = sorted({r["br_seeds_done"] for r in result["rows"]})  # a run still going: fewer
    of = f"{spec['br_seeds']} BRs"
    if done and done != [spec["br_seeds"]]:
        lo, hi = done[0], done[-1]
        of = f"{lo if lo == hi else f'{lo}-{hi}'} of {of} so far"
    mult, top = spec["br_mult"], spec.get("br_max_mult") or spec["br_mult"]
    budget = f"{mult:g}x" if top <= mult else f"{mult:g}x-{top:g}x"  # trained on if improving
    ax.set_title(f"{spec['env']}: exploitability (strongest of {of} at {budget} "
                 f"budget;\n{spec['seeds']} seeds, 95% bootstrap band)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    fig.savefig(out_png)
    return out_png


def plot_table1(rows: Sequence[dict], out_png: str,
                title: str = "Exploitability per method (lower is better)",
                ylabel: str = "best-response return per episode") -> str:
    """Bar chart of our exploitability beside the paper's numbers.

    ``rows``: dicts with ``method``, ``mean``, ``ci`` (the 95% interval ``(lo, hi)``, drawn
    as the error bar) or ``std`` (mean +- std), ``paper`` (a float, or None when the paper
    has no number), ``samples`` (training env steps, shown under the method name) and
    optionally ``own`` (Table 1's figure from the row's own responses alone, when
    cross-play counts too: a white diamond on the bar).
    Returns ``out_png``.
    """
    if not rows:
        raise ValueError("plot_table1 needs at least one row")
    for i, row in enumerate(rows):
        missing = [k for k in ("method", "mean") if k not in row]
        if missing:
            raise ValueError(f"row {i} lacks {missing}: {row!r}")
    Figure, FigureCanvasAgg = _matplotlib()
    n = len(rows)
    fig = Figure(figsize=(max(5.0, 1.3 * n + 2.0), 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    x = np.arange(n)
    width = 0.38
    ours = np.asarray([float(r["mean"]) for r in rows])
    lo = np.asarray([m - float(r["ci"][0]) if r.get("ci") else float(r.get("std") or 0.0)
                     for m, r in zip(ours, rows, strict=True)])
    hi = np.asarray([float(r["ci"][1]) - m if r.get("ci") else float(r.get("std") or 0.0)
                     for m, r in zip(ours, rows, strict=True)])
    err = np.stack([np.maximum(lo, 0.0), np.maximum(hi, 0.0)])
    bars = ax.bar(x - width / 2, ours, width, yerr=err, capsize=4, color="C0", label="ours")
    for b, m, s in zip(bars, ours, err[1], strict=True):
        ax.annotate(f"{m:.1f}", (b.get_x() + b.get_width() / 2, m + s), ha="center",
                    va="bottom", fontsize=8, xytext=(0, 2), textcoords="offset points")
    own = [i for i, r in enumerate(rows) if r.get("own") is not None]
    if own:  # the row's own responses alone, where cross-play raised the bar
        ax.plot(x[own] - width / 2, [float(rows[i]["own"]) for i in own], "D", ls="none",
                mfc="white", mec="k", ms=6, zorder=3, label="own responses only")
    paper = [r.get("paper") for r in rows]
    have = [i for i, p in enumerate(paper) if p is not None]
    if have:
        pb = ax.bar(x[have] + width / 2, [float(paper[i]) for i in have], width, color="0.6",
                    hatch="//", edgecolor="0.3", label="paper")
        for b, i in zip(pb, have, strict=True):
            ax.annotate(f"{float(paper[i]):.1f}", (b.get_x() + b.get_width() / 2,
                                                   float(paper[i])),
                        ha="center", va="bottom", fontsize=8, xytext=(0, 2),
                        textcoords="offset points")
    for i, p in enumerate(paper):
        if p is None and have:  # (none at all: an env the paper has no table for)
            ax.annotate("no paper\nnumber", (x[i] + width / 2, 0.02),
                        xycoords=("data", "axes fraction"), ha="center", va="bottom",
                        fontsize=8, color="0.35", annotation_clip=False)
    ticks = [f"{r['method']}\n{_fmt_samples(r.get('samples'))}".rstrip() for r in rows]
    ax.set_xticks(x, ticks, fontsize=9)
    ax.set_xlim(-0.7, n - 0.3)
    ax.set_xlabel("method (training env steps)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.axhline(0, color="k", lw=0.6)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    fig.savefig(out_png)
    return out_png
