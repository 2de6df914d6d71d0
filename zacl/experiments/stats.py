"""Small statistics for comparisons over seeds: bootstrap confidence intervals.

A comparison of methods is a claim about noise. These helpers give the 95% percentile
bootstrap interval of a mean over seeds, and of a difference of two means (the two samples
resampled independently), with a fixed resampling seed so reports are reproducible.
"""

from __future__ import annotations

import numpy as np


def bootstrap_ci(values, level: float = 0.95, n: int = 10_000, seed: int = 0):
    """``(lo, hi)``: the percentile bootstrap interval of the mean of ``values``."""
    x = np.asarray(values, np.float64).ravel()
    if x.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (n, x.size))].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def bootstrap_diff_ci(a, b, level: float = 0.95, n: int = 10_000, seed: int = 0):
    """``(lo, hi)``: the percentile bootstrap interval of ``mean(a) - mean(b)``."""
    x, y = (np.asarray(v, np.float64).ravel() for v in (a, b))
    if x.size == 0 or y.size == 0:
        raise ValueError("bootstrap_diff_ci needs at least one value on each side")
    rng = np.random.default_rng(seed)
    d = (x[rng.integers(0, x.size, (n, x.size))].mean(axis=1)
         - y[rng.integers(0, y.size, (n, y.size))].mean(axis=1))
    q = (1 - level) / 2
    return float(np.quantile(d, q)), float(np.quantile(d, 1 - q))


def verdict(a, b, names=("A", "B"), lower_is_better: bool = True) -> str:
    """"tied" when the interval of ``mean(a) - mean(b)`` holds 0, else which is better."""
    lo, hi = bootstrap_diff_ci(a, b)
    if lo <= 0.0 <= hi:
        return "tied"
    a_lower = hi < 0.0
    better = names[0] if a_lower == lower_is_better else names[1]
    return f"{better} better"


__all__ = ["bootstrap_ci", "bootstrap_diff_ci", "verdict"]
