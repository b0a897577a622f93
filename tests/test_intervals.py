"""The binomial intervals against independent references: Clopper-Pearson against the
binomial CDF inverted by bisection (pmf summed in log space here, no scipy), Wilson against
the roots of its defining quadratic, and the exact coverage of both (the binomial pmf summed
over the k whose interval covers p, no simulation) close to nominal from both sides."""

import math
from statistics import NormalDist

import numpy as np
import pytest

from sdlcs_jax import clopper_pearson, wilson


def log_pmf(n: int, p: float) -> np.ndarray:
    """log P(X = k), k = 0..n, for X ~ Binomial(n, p), 0 < p < 1 (math.lgamma, no scipy)."""
    k = np.arange(n + 1)
    lg = [math.lgamma(j + 1) for j in range(n + 1)]
    log_choose = np.array([lg[n] - lg[j] - lg[n - j] for j in range(n + 1)])
    return log_choose + k * math.log(p) + (n - k) * math.log1p(-p)


def tail_at_least(k: int, n: int, p: float) -> float:
    """P(X >= k), from the shorter of the two sums (each is accurate near 0.025 .. 0.975)."""
    if p <= 0.0:
        return float(k <= 0)
    if p >= 1.0:
        return 1.0
    pmf = np.exp(log_pmf(n, p))
    return math.fsum(pmf[k:]) if k > n / 2 else 1.0 - math.fsum(pmf[:k])


def bisect(f, lo=0.0, hi=1.0, iterations=200) -> float:
    """The root of an increasing f on [lo, hi]."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def clopper_pearson_reference(k: int, n: int, confidence: float) -> tuple[float, float]:
    r"""The exact interval by definition: $P_{p_L}(X \ge k) = \alpha/2$,
    $P_{p_U}(X \le k) = \alpha/2$, each solved by bisection (both tails are monotone in p)."""
    a = 1 - confidence
    low = 0.0 if k == 0 else bisect(lambda p: tail_at_least(k, n, p) - a / 2)
    # P(X <= k) = 1 - P(X >= k + 1) decreases in p: bisect its negative
    high = 1.0 if k == n else bisect(lambda p: a / 2 - (1.0 - tail_at_least(k + 1, n, p)))
    return low, high


def wilson_reference(k: int, n: int, confidence: float) -> tuple[float, float]:
    r"""The p with $(\hat p - p)^2 \le z^2 p (1 - p) / n$: the roots of a quadratic."""
    z = NormalDist().inv_cdf(1 - (1 - confidence) / 2)
    ph = k / n
    roots = np.sort(np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph]).real)
    return float(roots[0]), float(roots[1])


CASES = [
    (0, 10),
    (1, 10),
    (5, 10),
    (10, 10),
    (3, 100),
    (50, 100),
    (97, 100),
    (0, 1000),
    (7, 1000),
    (999, 1000),
    (12, 20_000),
]


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
@pytest.mark.parametrize("k, n", CASES)
def test_clopper_pearson_matches_inverted_binomial_cdf(k, n, confidence):
    """Catches: the beta quantiles at alpha instead of alpha/2, or the upper bound's beta
    parameters (k + 1, n - k) swapped for (k, n - k + 1)."""
    got = clopper_pearson(k, n, confidence)
    ref = clopper_pearson_reference(k, n, confidence)
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-14)


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
@pytest.mark.parametrize("k, n", CASES)
def test_wilson_matches_the_roots_of_its_quadratic(k, n, confidence):
    """Catches: z from a one-sided quantile, or the centre without its z^2 / 2n shift."""
    got = wilson(k, n, confidence)
    ref = wilson_reference(k, n, confidence)
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-12)


def exact_coverage(interval, n: int, ps: np.ndarray, confidence: float = 0.95) -> np.ndarray:
    """P_p(interval(X, n) contains p), X ~ Binomial(n, p): the pmf summed over covering k."""
    bounds = np.array([interval(k, n, confidence) for k in range(n + 1)])
    out = []
    for p in ps:
        inside = (bounds[:, 0] <= p) & (p <= bounds[:, 1])
        out.append(math.fsum(np.exp(log_pmf(n, p))[inside]))
    return np.array(out)


PS = np.linspace(0.02, 0.98, 193)


@pytest.mark.parametrize("n", [30, 100, 400])
def test_clopper_pearson_coverage_is_near_nominal_from_both_sides(n):
    """Exact: coverage >= 0.95 at every p (the theorem), and not much above it on average.

    Catches: an interval that always covers (e.g. [0, 1], or the 99 % interval returned for
    95 %): mean coverage above the bound; a 90 % interval (alpha for alpha/2): below 0.95.
    """
    cov = exact_coverage(clopper_pearson, n, PS)
    assert cov.min() >= 0.95 - 1e-12
    # Clopper-Pearson is conservative by 1 to 2.5 percentage points at these n (measured mean
    # 0.973 / 0.964 / 0.958); the 97.5 % interval averages 0.987 / 0.983 / 0.979.
    assert cov.mean() <= {30: 0.978, 100: 0.970, 400: 0.962}[n]


@pytest.mark.parametrize("n", [30, 100, 400])
def test_wilson_coverage_oscillates_around_nominal(n):
    """Exact: Wilson's coverage averages 0.95 to within a percentage point, dips below it at
    some p (it is not an exact interval) and never far below.

    Catches: Wilson made conservative (z of the 97.5 % level: mean 0.976) or too narrow
    (z of the 90 % level: mean 0.90). Measured at 95 %: mean 0.953 / 0.951 / 0.950, minimum
    0.924 / 0.928 / 0.939.
    """
    cov = exact_coverage(wilson, n, PS)
    assert abs(cov.mean() - 0.95) < 0.01
    assert cov.min() < 0.95 and cov.min() > 0.90
