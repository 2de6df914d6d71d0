"""Where the curriculum starts episodes: the paper's Fig. 4 picture.

:func:`plot_density` reads a run's buffer snapshots (``RUN_DIR/buffers/it-*.npz``, written
every ``buffer_snapshot_every`` iterations by :func:`zacl.train.buffer_snapshotter`) and
draws, for one entity (default: the prey, or a hider), the marginal density of its
position over the buffer's states weighted by their sampling weights (``max(score, 0) +
floor``, as :func:`zacl.curriculum.buffer.sample_weights` draws them), at several points
of training, beside the same density under the default start distribution rho_0. All seeds
of the run are pooled. One panel per snapshot; darker is denser, on a square-root scale
(the score weights are heavy-tailed, so a linear scale shows only the top bins); every panel
has its own colour scale (each is a density, so they compare by shape, not by height).
"""

from __future__ import annotations

import glob
import os

import jax
import numpy as np

from zacl.viz.plots import _matplotlib

FLOOR = 1e-8  # the sampling weights' floor (zacl.curriculum.buffer.sample_weights)


class DensityError(ValueError):
    """The run cannot be drawn (no snapshots, unknown entity); one-line message."""


def snapshots(run_dir: str) -> list[str]:
    return sorted(glob.glob(os.path.join(run_dir, "buffers", "it-*.npz")))


def _default_entity(names) -> str:
    for prefix in ("prey", "hider"):
        for n in names:
            if n.startswith(prefix):
                return n
    return names[0]


def _rho0_positions(env, draws: int, seed: int = 0) -> np.ndarray:
    keys = jax.random.split(jax.random.PRNGKey(seed), draws)
    pos = jax.jit(jax.vmap(lambda k: env.entity_positions(env.sample_initial_state(k))))(keys)
    return np.asarray(pos)


def plot_density(run_dir: str, out: str | None = None, entity: str | None = None,
                 points: int = 4, bins: int = 30, rho0_draws: int = 20000) -> str:
    """Draw the density figure of ``run_dir``; returns the PNG's path (default
    ``RUN_DIR/density-<entity>.png``)."""
    from zacl.train import load_run

    files = snapshots(run_dir)
    if not files:
        raise DensityError(f"RUN_DIR: {run_dir} has no buffer snapshots (buffers/it-*.npz); "
                           "runs with the curriculum write them every buffer_snapshot_every "
                           "iterations since zacl 0.3 (older runs, or runs with "
                           "buffer_snapshot_every=0, have none)")
    if points < 1:
        raise DensityError(f"--points: must be >= 1, got {points}")
    run = load_run(run_dir)
    env = run.env
    names = list(env.entity_names())
    entity = entity or _default_entity(names)
    if entity not in names:
        raise DensityError(f"--entity: {run.cfg.env} has no entity {entity!r} (choose from "
                           f"{', '.join(names)})")
    e = names.index(entity)
    pick = sorted({round(i * (len(files) - 1) / max(points - 1, 1)) for i in range(points)})
    lo, hi = env.arena_bounds()
    edges = np.linspace(lo, hi, bins + 1)

    def hist(xy, w):
        h, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=(edges, edges), weights=w)
        return h.T / max(h.sum(), 1e-30)

    panels = [("rho_0 (default starts)", hist(_rho0_positions(env, rho0_draws)[:, e], None))]
    for i in pick:
        with np.load(files[i], allow_pickle=False) as z:
            steps = int(z["env_steps"])
            keys = sorted(k for k in z.files if k.startswith("pos_"))
            xy = np.concatenate([z[k][:, e] for k in keys])
            w = np.concatenate([np.maximum(z["score_" + k[4:]], 0.0) + FLOOR for k in keys])
        panels.append((f"buffer at {steps / 1e6:.2f}M steps ({len(xy)} states)", hist(xy, w)))
    from matplotlib.colors import PowerNorm

    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(3.2 * len(panels), 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (title, h) in zip(axes, panels, strict=True):
        ax.imshow(h, origin="lower", extent=(lo, hi, lo, hi), cmap="Greys",
                  interpolation="nearest", norm=PowerNorm(0.5, vmin=0.0))
        ax.set_title(title, fontsize=9)
        ax.set_xticks([lo, (lo + hi) / 2, hi])
        ax.set_yticks([lo, (lo + hi) / 2, hi])
    fig.suptitle(f"{run.cfg.env}: where episodes start, {entity}'s position (score-weighted; "
                 f"{run.seeds} seed(s) pooled)", fontsize=10)
    out = out or os.path.join(run_dir, f"density-{entity.replace(' ', '')}.png")
    fig.savefig(out)
    return out
