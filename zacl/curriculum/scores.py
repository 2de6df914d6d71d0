"""Progress scores: tiny pure functions of values, rewards and dones.

``ensemble_variance`` is ZACL's w(s) = Var_i V_i(s) (paper §4.1). The absolute TD error and
the absolute GAE of a single critic are the ablation alternatives of paper §5.3.
"""

from __future__ import annotations

import jax.numpy as jnp

SCORES = ("variance", "td", "gae")
SCORE_TEAMS = ("both", "team0", "team1")


def ensemble_variance(values):
    """``values``: (m, ...) de-normalised predictions of the m critics -> (...) variance."""
    return jnp.var(values, axis=0)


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
