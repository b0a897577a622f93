"""The sequential check's statistics, against exact computations (no long simulation).

References independent of the implementation: a per-sample dynamic programme (one Bernoulli at
a time, no convolution) for the operating characteristics, numerical quadrature of the mixture
integral for the evidence, and the theorem's bound itself at the worst case p = Delta.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

import sdlcs_jax as sj
from sdlcs_jax import SequentialTest, look_schedule
from sdlcs_jax._sequential import exact_oc, fixed_n_boundaries

ALPHA = 0.05


def stopped_densities(looks, a, b, p):
    """Per look, the sub-density of S on the paths that stop there, by stepping one Bernoulli
    sample at a time (the reference for `exact_oc`; every path still running stops at the
    last look)."""
    f = np.zeros(looks[-1] + 2)
    f[0] = 1.0
    out = {}
    look = dict(zip(looks, zip(a, b, strict=True), strict=True))
    for n in range(1, looks[-1] + 1):
        f[1:] = f[1:] * (1 - p) + f[:-1] * p
        f[0] *= 1 - p
        if n in look:
            k = np.arange(len(f))
            stop = (k <= look[n][0]) | (k >= look[n][1]) | (n == looks[-1])
            out[n] = np.where(stop, f, 0.0)
            f = np.where(stop, 0.0, f)
    return out


def naive_oc(looks, a, b, p):
    """P(PASS), P(FAIL), E[N] from `stopped_densities`."""
    p_pass = p_fail = mean = 0.0
    for (n, dens), aj, bj in zip(stopped_densities(looks, a, b, p).items(), a, b, strict=True):
        k = np.arange(len(dens))
        p_pass += dens[k <= aj].sum()
        p_fail += dens[k >= bj].sum()
        mean += dens.sum() * n
    return p_pass, p_fail, mean


def quad_log_evidence(k, n, q, a, b, side):
    """log E(q) by quadrature of the truncated mixture (reference for `log_evidence`)."""
    lo, hi = (0.0, q) if side == "pass" else (q, 1.0)
    dens = stats.beta(a, b)

    def ratio(x):
        return math.exp(k * math.log(x / q) + (n - k) * math.log((1 - x) / (1 - q)))

    num = integrate.quad(
        lambda x: ratio(x) * dens.pdf(x),
        lo,
        hi,
        limit=400,
        epsabs=0,
        epsrel=1e-10,
        points=[k / n] if lo < k / n < hi else None,
    )[0]
    return math.log(num / (dens.cdf(hi) - dens.cdf(lo)))


def test_look_schedule_is_fixed_in_samples():
    """Catches: looks tied to chunks or devices, a budget look missing, unsorted looks."""
    looks = look_schedule(200_000)
    assert looks[:6] == (1024, 2048, 3072, 4096, 5120, 6144)
    assert looks[-1] == 200_000 and len(looks) == 27
    assert all(x < y for x, y in zip(looks, looks[1:], strict=False))
    assert all(n % 1024 == 0 for n in looks[:-1])
    ratios = np.diff(np.log(looks[8:-1]))
    assert np.all(np.abs(ratios - math.log(2) / 4) < 0.05)
    assert look_schedule(1000) == (1000,)
    assert look_schedule(1024) == (1024,)
    # a larger budget keeps every earlier look: a re-run with more samples continues the test
    assert look_schedule(10**6)[: len(looks) - 1] == looks[:-1]
    with pytest.raises(ValueError, match="max_samples"):
        look_schedule(0)


@pytest.mark.parametrize(
    "k, n, q, side",
    [
        (3, 1024, 0.002, "pass"),
        (9, 2048, 0.002, "fail"),
        (0, 5000, 0.001, "pass"),
        (40, 3000, 0.01, "fail"),
        (25, 2000, 0.02, "pass"),
        (300, 1024, 0.2, "pass"),
        (240, 1024, 0.2, "fail"),
    ],
)
def test_log_evidence_matches_quadrature(k, n, q, side):
    """Catches: the truncated prior not renormalised, a wrong incomplete-beta side, a wrong
    likelihood ratio (each moves the value by far more than 1e-6)."""
    test = SequentialTest(0.002 if q < 0.005 else q)
    a, b = test.prior
    got = test.log_evidence(k, n, q, side=side)
    assert got == pytest.approx(quad_log_evidence(k, n, q, a, b, side), abs=1e-6)


def test_log_evidence_in_the_far_tail_is_finite_and_monotone():
    """Catches: an underflowing incomplete beta (log 0) where the prior's truncated mass is
    below 1e-300: the evidence must stay finite and keep growing away from k / n."""
    test = SequentialTest(0.002)
    qs = [0.3, 0.5, 0.9]
    ev = [test.log_evidence(0, 1024, q, side="pass") for q in qs]
    assert all(np.isfinite(ev)) and ev[0] < ev[1] < ev[2]
    lo, hi = test.interval(1024, 1024)
    assert 0 < lo < 1 and hi == 1.0


def test_exact_oc_matches_per_sample_dp():
    """Catches: an off-by-one in the increments between looks, mass lost at the truncation,
    mean samples counted at the wrong look."""
    delta = 0.05
    looks = (37, 80, 150, 400)
    a, b = SequentialTest(delta).boundaries(looks)
    for p in (0.02, 0.05, 0.09):
        got = exact_oc(looks, a, b, p)
        ref = naive_oc(looks, a, b, p)
        assert got.p_pass == pytest.approx(ref[0], abs=1e-12)
        assert got.p_fail == pytest.approx(ref[1], abs=1e-12)
        assert got.mean_samples == pytest.approx(ref[2], rel=1e-12)


def test_boundaries_agree_with_decisions():
    """Catches: a bisection off by one (a boundary one count inside or outside)."""
    test = SequentialTest(0.02)
    looks = look_schedule(30_000)
    a, b = test.boundaries(looks)
    for n, aj, bj in zip(looks, a, b, strict=True):
        assert test.decide(int(aj), n).verdict == "PASS" if aj >= 0 else True
        assert test.decide(int(aj) + 1, n).verdict != "PASS"
        assert test.decide(int(bj), n).verdict == "FAIL" if bj <= n else True
        assert test.decide(int(bj) - 1, n).verdict != "FAIL"


@pytest.mark.parametrize("delta", [0.2, 0.02, 0.002])
def test_error_at_the_worst_case_is_at_most_alpha(delta):
    """The guarantee where it binds, computed exactly: at p = Delta (and, by the theorem's
    monotonicity, at every p on the wrong side) P(PASS) and P(FAIL) are each <= alpha.
    Catches: a threshold below log(1/alpha), e.g. the test run at 4 alpha (checked below)."""
    budget = int(400 / delta)
    looks = look_schedule(budget)
    a, b = SequentialTest(delta, 1 - ALPHA).boundaries(looks)
    at = exact_oc(looks, a, b, delta)
    assert at.p_pass <= ALPHA and at.p_fail <= ALPHA
    # not vacuous: the test does decide at the boundary now and then
    assert at.p_pass > 1e-3 and at.p_fail > 1e-3
    for r in (0.9, 0.95, 0.99):  # just below Delta a FAIL is wrong
        assert exact_oc(looks, a, b, r * delta).p_fail <= at.p_fail + 1e-12
    for r in (1.01, 1.05, 1.1):  # just above Delta a PASS is wrong
        assert exact_oc(looks, a, b, r * delta).p_pass <= at.p_pass + 1e-12
    if delta <= 0.02:  # enough looks for the mutant to show: the test run at 4 alpha
        weak = SequentialTest(delta, 1 - 4 * ALPHA).boundaries(looks)
        assert max(exact_oc(looks, *weak, delta)[:2]) > ALPHA


@pytest.mark.parametrize("delta", [0.2, 0.02, 0.002])
def test_power_target_within_400_over_delta(delta):
    """Issue 12's target: the right decision with probability >= 0.9 at p = 0.8 Delta and at
    p = 1.25 Delta within 400 / Delta samples. Catches: an over-conservative test (the
    previous prior, concentration 1, needs about 520 / Delta), a budget look dropped."""
    budget = int(400 / delta)
    looks = look_schedule(budget)
    a, b = SequentialTest(delta).boundaries(looks)
    assert exact_oc(looks, a, b, 0.8 * delta).p_pass >= 0.9
    assert exact_oc(looks, a, b, 1.25 * delta).p_fail >= 0.9
    if delta <= 0.02:  # (at 0.2 the budget holds two looks, and both priors reach 0.9)
        old = SequentialTest(delta, concentration=1.0).boundaries(looks)
        assert exact_oc(looks, *old, 0.8 * delta).p_pass < 0.9


@pytest.mark.parametrize("ratio", [0.6, 1.0, 1.4])
def test_interval_covers_at_the_stopping_time(ratio):
    """Exact coverage of the reported interval at the (random) stopping time: each end misses
    p with probability <= alpha. Catches: an interval from k / n with a fixed-n formula (it
    under-covers after optional stopping), and ends swapped. And the interval is informative:
    its mean width is below 3x that of the fixed-n Clopper-Pearson interval at the same n
    (catches [0, 1])."""
    delta = 0.05
    p = ratio * delta
    test = SequentialTest(delta)
    looks = look_schedule(8000)
    a, b = test.boundaries(looks)
    miss_low = miss_high = width = 0.0
    for n, dens in stopped_densities(looks, a, b, p).items():
        for k in np.nonzero(dens > 1e-14)[0]:
            lo, hi = test.interval(int(k), n)
            cp = sj.clopper_pearson(int(k), n, 0.9)
            miss_low += dens[k] * (lo > p)
            miss_high += dens[k] * (hi < p)
            width += dens[k] * (hi - lo) / (cp[1] - cp[0])
    assert miss_low <= ALPHA and miss_high <= ALPHA
    assert width < 3.0


def test_interval_is_consistent_with_the_verdict():
    """PASS exactly when the upper end is below Delta, FAIL when the lower end is above.
    Catches: a decision and an interval computed from different statistics."""
    test = SequentialTest(0.002)
    for n in (1024, 30_720, 200_000):
        for k in range(0, int(n * 0.005) + 2, max(1, int(n * 0.005) // 40)):
            verdict = test.decide(k, n).verdict
            lo, hi = test.interval(k, n)
            assert lo <= k / n <= hi
            assert (verdict == "PASS") == (hi < 0.002)
            assert (verdict == "FAIL") == (lo > 0.002)


def test_fixed_n_rule_is_the_one_sided_clopper_pearson():
    """Catches: a fixed-n baseline whose errors exceed alpha or that is not the most powerful."""
    a, b = fixed_n_boundaries(100_000, 0.002, ALPHA)
    assert (
        stats.binom.cdf(a[0], 100_000, 0.002) <= ALPHA < stats.binom.cdf(a[0] + 1, 100_000, 0.002)
    )
    assert (
        stats.binom.sf(b[0] - 1, 100_000, 0.002) <= ALPHA < stats.binom.sf(b[0] - 2, 100_000, 0.002)
    )


def test_sequential_decision_is_the_check_rule():
    """The public function decides as `SequentialTest` (catches a stale second copy)."""
    for k, n in ((0, 4096), (30, 1024), (8, 4096)):
        assert sj.sequential_decision(k, n, 0.002) == SequentialTest(0.002).decide(k, n)
    with pytest.raises(ValueError, match="delta"):
        sj.sequential_decision(1, 10, 1.5)
    with pytest.raises(ValueError, match="violations"):
        sj.sequential_decision(11, 10, 0.1)
