"""Progress scores: tiny pure functions of values, rewards and dones.

``ensemble_variance`` is ZACL's w(s) = Var_i V_i(s) (paper §4.1). The absolute TD error and
the absolute GAE of a single critic are the ablation alternatives of paper §5.3.
"""

from __future__ import annotations

import jax.numpy as jnp

SCORES = ("variance", "td", "gae")
SCORE_NORMS = ("none", "relative")
SCORE_TEAMS = ("both", "team0", "team1")


def ensemble_variance(values):
    """``values``: (m, ...) de-normalised predictions of the m critics -> (...) variance."""
    return jnp.var(values, axis=0)


def relative_variance(values, scale):
    """Ensemble disagreement relative to the value's size (``score_norm=relative``):
    ``Var_i V_i(s) / (mean_i V_i(s)^2 + scale^2)`` with ``values`` (m, ...) and ``scale``
    the spread of returns (the value normaliser's standard deviation).

    Not the paper's score. The plain variance grows with the value's magnitude, so states
    of large return (an episode already won) can dominate the buffer; divided by the squared
    value, a disagreement counts by its size relative to what is at stake. ``scale`` keeps
    states of near-zero value from dividing by zero.
    """
    mean = jnp.mean(values, axis=0)
    return jnp.var(values, axis=0) / (mean * mean + scale * scale)


def combine_teams(per_team, score_team: str = "both"):
    """``per_team``: (2, ...) team scores -> (...) by ``score_team`` (both = average)."""
    if score_team == "both":
        return jnp.mean(per_team, axis=0)
    if score_team == "team0":
        return per_team[0]
    if score_team == "team1":
        return per_team[1]
    raise ValueError(f"score_team must be one of {SCORE_TEAMS}, got {score_team!r}")


def _ranks(x, mask):
    """Ranks 0..n-1 of ``x`` among the entries where ``mask`` holds (ties by position)."""
    key = jnp.where(mask, x, jnp.inf)
    return jnp.argsort(jnp.argsort(key)).astype(jnp.float32)


def rank_correlation(x, y, mask):
    """Spearman's rank correlation of ``x`` and ``y`` (1-D) over the entries in ``mask``;
    0 where fewer than 3 entries are masked in or one side is constant there."""
    m = mask.astype(jnp.float32)
    n = jnp.sum(m)
    rx, ry = _ranks(x, mask), _ranks(y, mask)
    mx, my = jnp.sum(rx * m) / jnp.maximum(n, 1), jnp.sum(ry * m) / jnp.maximum(n, 1)
    cx, cy = (rx - mx) * m, (ry - my) * m
    den = jnp.sqrt(jnp.sum(cx * cx) * jnp.sum(cy * cy))
    return jnp.where((n >= 3) & (den > 0), jnp.sum(cx * cy) / jnp.maximum(den, 1e-30), 0.0)


def abs_td(td_errors):
    return jnp.abs(td_errors)


def abs_gae(advantages):
    return jnp.abs(advantages)
