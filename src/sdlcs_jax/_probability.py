r"""Binomial estimates at a fixed sample count: the exact (Clopper-Pearson) and Wilson intervals.

Clopper-Pearson: the interval $\{p: \Pr_p(S \ge k) > \alpha/2 \text{ and }
\Pr_p(S \le k) > \alpha/2\}$, whose ends are beta quantiles; its coverage is at least
$1 - \alpha$ for every $p$ (it inverts two exact one-sided binomial tests). Wilson inverts the
normal approximation of the score test: closer to nominal on average, without a guarantee.
Both are for a sample count fixed in advance; the sequential check, which stops when it has
decided, uses the confidence sequence of `sdlcs_jax._sequential` instead.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats


def _check(k: int, n: int, confidence: float) -> None:
    if not (isinstance(n, (int, np.integer)) and n >= 0):
        raise ValueError(f"samples: expected a non-negative integer, got {n!r}")
    if not (0 <= k <= n):
        raise ValueError(f"violations: expected 0 <= k <= n = {n}, got {k!r}")
    if not (0 < confidence < 1):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval for a binomial proportion, k of n."""
    _check(k, n, confidence)
    if n == 0:
        return 0.0, 1.0
    a = 1 - confidence
    low = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    high = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return low, high


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion, k of n."""
    _check(k, n, confidence)
    if n == 0:
        return 0.0, 1.0
    z = float(stats.norm.ppf(1 - (1 - confidence) / 2))
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)
