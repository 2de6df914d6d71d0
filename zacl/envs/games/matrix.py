"""Two-player zero-sum matrix games and their exact exploitability.

The row player receives ``x^T A y`` and the column player its negative. For a profile
``(x, y)``: ``nash_conv = max_i (A y)_i - min_j (x^T A)_j`` (the sum of both players' best
response gains, zero exactly at a Nash equilibrium) and ``exploitability = nash_conv / 2``,
OpenSpiel's convention for two players.

``RPS`` is rock-paper-scissors (uniform Nash). ``BIASED_RPS`` is the skew-symmetric game
``[[0, -a, b], [a, 0, -c], [-b, c, 0]]`` with ``a, b, c = 1, 2, 3``, whose unique Nash is
``(c, b, a) / (a + b + c) = (1/2, 1/3, 1/6)`` for both players (``A x = 0`` there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MatrixGame:
    name: str
    payoff: np.ndarray  # (n_rows, n_cols), row player's payoff
    nash: tuple[np.ndarray, np.ndarray] | None = None  # a known equilibrium, if any


def _skew(a: float, b: float, c: float) -> np.ndarray:
    return np.array([[0.0, -a, b], [a, 0.0, -c], [-b, c, 0.0]])


RPS = MatrixGame("rps", _skew(1, 1, 1), (np.full(3, 1 / 3), np.full(3, 1 / 3)))
BIASED_RPS = MatrixGame("biased-rps", _skew(1, 2, 3),
                        (np.array([3, 2, 1]) / 6, np.array([3, 2, 1]) / 6))


def _check(game: MatrixGame, x, y):
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    n, m = game.payoff.shape
    for name, p, k in (("x", x, n), ("y", y, m)):
        if p.shape != (k,) or np.any(p < -1e-9) or abs(p.sum() - 1) > 1e-6:
            raise ValueError(f"{name} must be a probability vector of length {k}, got {p}")
    return x, y


def best_response_values(game: MatrixGame, x, y) -> tuple[float, float]:
    """Best-response payoff of the row player against ``y`` and of the column player
    against ``x`` (in the column player's own payoff)."""
    x, y = _check(game, x, y)
    a = game.payoff
    return float(np.max(a @ y)), float(np.max(-(x @ a)))


def nash_conv(game: MatrixGame, x, y) -> float:
    br_row, br_col = best_response_values(game, x, y)
    return br_row + br_col


def exploitability(game: MatrixGame, x, y) -> float:
    return nash_conv(game, x, y) / 2


def fictitious_play(game: MatrixGame, iterations: int, average: bool = True):
    """Classic simultaneous fictitious play. Each iteration both players best-respond to
    the opponent's *average* strategy (``average=True``) or to its *latest* strategy
    (naive self-play of best responses, ``average=False``). Returns the players' average
    strategies and the exploitability of the reported profile after every iteration
    (the average profile for fictitious play, the latest for naive self-play)."""
    a = game.payoff
    n, m = a.shape
    x_last, y_last = np.eye(n)[0], np.eye(m)[0]
    x_sum, y_sum = x_last.copy(), y_last.copy()
    curve = []
    for t in range(1, iterations + 1):
        x_ref = x_sum / t if average else x_last
        y_ref = y_sum / t if average else y_last
        x_last = np.eye(n)[int(np.argmax(a @ y_ref))]
        y_last = np.eye(m)[int(np.argmin(x_ref @ a))]
        x_sum += x_last
        y_sum += y_last
        report = (x_sum / (t + 1), y_sum / (t + 1)) if average else (x_last, y_last)
        curve.append(exploitability(game, *report))
    return x_sum / (iterations + 1), y_sum / (iterations + 1), np.array(curve)
