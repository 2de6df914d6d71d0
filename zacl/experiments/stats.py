"""Small statistics for comparisons over seeds: bootstrap confidence intervals.

A comparison of methods is a claim about noise. These helpers give the 95% percentile
bootstrap interval of a mean over seeds, and of a difference of two means (the two samples
resampled independently), with a fixed resampling seed so reports are reproducible, and
Welch's t-test for the reader.

The verdict on two methods follows the project's rule: "tied" when their means' 95%
intervals overlap. The interval of the difference is reported beside it but decides
nothing: with 3 seeds it is too narrow. A percentile bootstrap of 3 values has only 10
distinct resamples, so a mean's 95% interval is exactly [min, max] of the seeds. In the
first two ablation families (2026-12) the difference's interval excluded 0 in 9 pairs, in
7 of which Welch's test gave p above 0.05 (up to 0.23). With 3 seeds a side, "apart" means
every seed of one method is better than every seed of the other: still weak evidence (a
rank test of 3 against 3 cannot go below p = 0.1, two-sided), so reports give Welch's p
beside the verdict.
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


def welch_p(a, b) -> float | None:
    """Two-sided p-value of Welch's t-test of ``mean(a) == mean(b)``; None when it is not
    defined (fewer than 2 values a side, no spread on either side, or a value not finite)."""
    x, y = (np.asarray(v, np.float64).ravel() for v in (a, b))
    if x.size < 2 or y.size < 2 or (x.std() == 0 and y.std() == 0) or \
            not (np.isfinite(x).all() and np.isfinite(y).all()):
        return None
    from scipy import stats  # a dependency of jax

    return float(stats.ttest_ind(x, y, equal_var=False).pvalue)


def p_text(p: float | None) -> str:
    """A p-value as a report shows it: "0.068", "<0.001", or "-" when undefined."""
    return "-" if p is None else ("<0.001" if p < 0.001 else f"{p:.3f}")


def verdict(a, b, names=("A", "B"), lower_is_better: bool = True) -> str:
    """"tied" when the 95% bootstrap intervals of ``mean(a)`` and ``mean(b)`` overlap,
    else which is better (see the module docstring)."""
    (alo, ahi), (blo, bhi) = bootstrap_ci(a), bootstrap_ci(b)
    if alo <= bhi and blo <= ahi:
        return "tied"
    a_lower = ahi < blo
    better = names[0] if a_lower == lower_is_better else names[1]
    return f"{better} better"


__all__ = ["bootstrap_ci", "bootstrap_diff_ci", "p_text", "verdict", "welch_p"]
