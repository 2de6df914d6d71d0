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


def solve_zero_sum_batch(payoffs, chunk: int = 256
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve ``B`` zero-sum games of one shape ``(B, n, m)`` at once.

    The games are stacked into one block-diagonal LP (its optimum is optimal in every
    block, as the blocks share no variable), which is much faster than ``B`` solver calls
    for many small games. Returns ``x (B, n)``, ``y (B, m)`` and ``values (B,)``; any block
    whose multipliers are unusable is re-solved alone with :func:`solve_zero_sum`. The
    batch is cut into LPs of ``chunk`` games (HiGHS is fastest on moderate blocks).
    """
    a = np.asarray(payoffs, np.float64)
    if a.ndim != 3 or min(a.shape[1:]) < 1:
        raise ValueError(f"payoffs must have shape (B, n, m) with n, m >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("payoffs hold NaN or inf")
    b, n, m = a.shape
    x = np.full((b, n), 1.0 / n)
    y = np.full((b, m), 1.0 / m)
    lo, hi = a.min(axis=(1, 2)), a.max(axis=(1, 2))
    scale = hi - lo
    live_all = np.nonzero(scale > 1e-300 * np.maximum(1.0, np.abs(lo)))[0]
    if live_all.size:
        from scipy.optimize import linprog  # lazy: scipy is only needed here
        from scipy.sparse import coo_matrix
    step = max(1, int(chunk))
    for start in range(0, live_all.size, step):
        live = live_all[start: start + step]
        k = live.size
        a01 = (a[live] - lo[live, None, None]) / scale[live, None, None]
        # variables: block g's x at g*n .. g*n+n-1, then all blocks' v at k*n + g;
        # rows: block g's column constraints v_g - (x_g^T A_g)_j <= 0 at g*m + j
        g, i, j = np.meshgrid(np.arange(k), np.arange(n), np.arange(m), indexing="ij")
        rows = np.concatenate([(g * m + j).ravel(), np.arange(k * m)])
        cols = np.concatenate([(g * n + i).ravel(), k * n + np.repeat(np.arange(k), m)])
        vals = np.concatenate([-a01.ravel(), np.ones(k * m)])
        a_ub = coo_matrix((vals, (rows, cols)), shape=(k * m, k * n + k)).tocsr()
        a_eq = coo_matrix((np.ones(k * n), (np.repeat(np.arange(k), n), np.arange(k * n))),
                          shape=(k, k * n + k)).tocsr()
        c = np.concatenate([np.zeros(k * n), -np.ones(k)])
        bounds = [(0.0, None)] * (k * n) + [(None, None)] * k
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(k * m), A_eq=a_eq, b_eq=np.ones(k),
                      bounds=bounds, method="highs")
        if res.status != 0:
            raise RuntimeError(f"linprog failed on a batch of {k} {n}x{m} games: "
                               f"{res.message}")
        xs = res.x[: k * n].reshape(k, n)
        duals = -np.asarray(res.ineqlin.marginals, np.float64).reshape(k, m)
        xs = np.clip(xs, 0.0, None)
        x[live] = xs / xs.sum(-1, keepdims=True)
        ok = np.all(duals > -1e-6, axis=-1) & (np.abs(duals.sum(-1) - 1.0) < 1e-6)
        d = np.clip(duals[ok], 0.0, None)
        y[live[ok]] = d / d.sum(-1, keepdims=True)
        for gi in live[~ok]:
            x[gi], y[gi], _ = solve_zero_sum(a[gi])
    values = np.einsum("bi,bij,bj->b", x, a, y)
    return x, y, values


def game_value(payoff) -> float:
    """The value of the zero-sum game ``payoff`` (row player maximises)."""
    return solve_zero_sum(payoff)[2]
