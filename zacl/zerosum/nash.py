"""Exact Nash equilibria of two-player zero-sum matrix games by linear programming.

The row player receives ``x^T A y`` and maximises it, the column player minimises it. The
row player's maximin strategy solves

    max_{x, v}  v   s.t.  (x^T A)_j >= v  for every column j,  sum(x) = 1,  x >= 0,

and by LP duality the multipliers of the column constraints are the column player's minimax
strategy ``y``, with ``max_i (A y)_i = min_j (x^T A)_j = v`` (the value of the game).

The payoff is rescaled to ``[0, 1]`` before solving (the equilibria are invariant under
positive affine maps of the payoff) so the solver's tolerances are relative to the payoff's
range. If the solver does not report usable multipliers, ``y`` comes from a second LP
solved from the column player's side. Returned strategies are probability vectors: tiny
negative entries from the solver are clipped and the vector renormalised.
"""

from __future__ import annotations

import numpy as np


def _as_payoff(payoff) -> np.ndarray:
    a = np.asarray(payoff, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"payoff must be a non-empty 2-D matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("payoff holds NaN or inf")
    return a


def _to_simplex(p: np.ndarray) -> np.ndarray:
    p = np.clip(np.asarray(p, np.float64), 0.0, None)
    s = p.sum()
    if not np.isfinite(s) or s <= 0:
        return np.full(p.shape, 1.0 / p.size)
    return p / s


def _maximin(a: np.ndarray):
    """The row player's maximin LP on ``a``; returns ``(x, v, column multipliers or None)``."""
    from scipy.optimize import linprog  # lazy: scipy is only needed here

    n, m = a.shape
    # variables z = (x_1..x_n, v); minimise -v
    c = np.zeros(n + 1)
    c[-1] = -1.0
    a_ub = np.hstack([-a.T, np.ones((m, 1))])  # v - (x^T A)_j <= 0
    b_ub = np.zeros(m)
    a_eq = np.zeros((1, n + 1))
    a_eq[0, :n] = 1.0
    bounds = [(0.0, None)] * n + [(None, None)]
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=bounds,
                  method="highs")
    if res.status != 0:
        raise RuntimeError(f"linprog failed on a {n}x{m} zero-sum game: {res.message}")
    duals = None
    ineq = getattr(res, "ineqlin", None)
    if ineq is not None and getattr(ineq, "marginals", None) is not None:
        duals = -np.asarray(ineq.marginals, np.float64)
    return res.x[:n], float(res.x[-1]), duals


def solve_zero_sum(payoff) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve the zero-sum game with row-player payoff ``payoff`` (shape ``(n, m)``).

    Returns ``(x, y, value)``: the row player's maximin strategy (length ``n``), the column
    player's minimax strategy (length ``m``) and the value ``x^T A y``. A 1-D payoff is read
    as a single row. For a constant matrix both strategies are uniform. When the equilibrium
    is not unique, any one of them is returned.
    """
    a = _as_payoff(payoff)
    n, m = a.shape
    lo, hi = float(a.min()), float(a.max())
    scale = hi - lo
    if scale <= 1e-300 * max(1.0, abs(lo)):  # constant matrix: every profile is a Nash
        return np.full(n, 1.0 / n), np.full(m, 1.0 / m), lo
    a01 = (a - lo) / scale
    x, _, duals = _maximin(a01)
    x = _to_simplex(x)
    y = None
    if duals is not None and duals.shape == (m,) and np.all(duals > -1e-6):
        total = duals.sum()
        if abs(total - 1.0) < 1e-6:
            y = _to_simplex(duals)
    if y is None:  # solve from the column player's side: maximin of -A^T
        y, _, _ = _maximin(1.0 - a01.T)
        y = _to_simplex(y)
    value = float(x @ a @ y)
    return x, y, value


def game_value(payoff) -> float:
    """The value of the zero-sum game ``payoff`` (row player maximises)."""
    return solve_zero_sum(payoff)[2]
