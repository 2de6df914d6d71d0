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


def abs_td(td_errors):
    return jnp.abs(td_errors)


def abs_gae(advantages):
    return jnp.abs(advantages)
