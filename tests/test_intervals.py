"""The binomial intervals against independent references: Clopper-Pearson against the
binomial CDF inverted by bisection (pmf summed in log space here, no scipy), Wilson against
the roots of its defining quadratic, and the exact coverage of both (the binomial pmf summed
over the k whose interval covers p, no simulation) close to nominal from both sides."""

import numpy as np
import pytest
from helpers import clopper_pearson_reference, exact_coverage, wilson_reference

from sdlcs_jax import clopper_pearson, wilson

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
