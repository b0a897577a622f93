"""The closed-form ERM expectation against sampling, finite differences and its limits."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from sdlcs_jax.planners import erm_expectation

GRID = list(
    itertools.product((-0.5, 0.0, 0.3, 1.0), (-0.2, 0.0, 0.4), (0.01, 0.3, 1.0))
)  # (x, mu, sigma)


def test_closed_form_matches_sampling_within_three_standard_errors():
    rng = np.random.default_rng(20210522)
    n = 10**6
    for x, mu, sigma in GRID:
        y = mu + sigma * rng.standard_normal(n)
        sample = np.minimum(x, y) ** 2
        estimate, se = sample.mean(), sample.std(ddof=1) / np.sqrt(n)
        closed = float(erm_expectation(x, mu, sigma))
        # se = 0 where every sample took the same branch (min = x surely, to 1e-16)
        assert abs(closed - estimate) <= 3 * se + 1e-14, (x, mu, sigma, closed, estimate, se)


def test_vectorised_over_broadcast_inputs_equals_pointwise():
    x, mu, sigma = (np.array(v) for v in zip(*GRID, strict=True))
    batched = np.asarray(erm_expectation(x, mu, sigma))
    scalar_fn = jax.jit(erm_expectation)
    pointwise = np.array([float(scalar_fn(*p)) for p in GRID])
    np.testing.assert_allclose(batched, pointwise, rtol=1e-14)
    # explicit broadcasting of a scalar against a vector (rank promotion is "raise" here)
    scalar = float(erm_expectation(0.3, 0.0, 0.1))
    np.testing.assert_allclose(erm_expectation(0.3, jnp.zeros(3), 0.1), [scalar] * 3)
    assert jax.jit(jax.vmap(erm_expectation))(x, mu, sigma).shape == (len(GRID),)


def test_zero_sigma_is_min_squared_and_the_limit_is_continuous():
    for x, mu, _ in GRID:
        exact = min(x, mu) ** 2
        assert float(erm_expectation(x, mu, 0.0)) == pytest.approx(exact, abs=1e-15)
        assert float(erm_expectation(x, mu, 1e-9)) == pytest.approx(exact, abs=1e-8)


@pytest.mark.parametrize("lam, y", [(0.0, 0.2), (0.5, 0.0), (0.0, 0.0)])
def test_term_vanishes_as_sigma_shrinks_when_complementarity_holds(lam, y):
    sigmas = (1e-1, 1e-2, 1e-3, 1e-4, 0.0)
    values = [float(erm_expectation(lam, y, s)) for s in sigmas]
    assert values[-1] == 0.0
    assert all(a >= b for a, b in zip(values[:-1], values[1:], strict=True))
    # min(lam, y')^2 <= (y' - y)^2 on complementary pairs, so the term is at most sigma^2
    assert all(v <= s**2 * (1 + 1e-12) for v, s in zip(values, sigmas, strict=True))
    assert values[0] > 0.0


def test_derivatives_match_finite_differences_and_are_finite_at_zero_sigma():
    for point in [(0.3, 0.1, 0.2), (-0.2, 0.5, 1.0)]:
        check_grads(erm_expectation, point, order=2, modes=("rev",), eps=1e-5)
    for point in [(1.0, 1.0, 0.05), (0.0, 0.0, 1.0)]:
        check_grads(erm_expectation, point, order=1, modes=("fwd", "rev"), eps=1e-5)
    # near the kink the curvature is O(1/sigma): first order only, with a step << sigma
    check_grads(erm_expectation, (1.0, 1.0, 1e-3), order=1, modes=("fwd", "rev"), eps=1e-7)
    grad = jax.grad(erm_expectation, argnums=(0, 1, 2))
    for x, mu in [(0.3, 0.1), (0.1, 0.3), (0.2, 0.2)]:
        g = np.array([float(v) for v in grad(x, mu, 0.0)])
        assert np.all(np.isfinite(g))
        # d/dx and d/dmu of min(x, mu)^2 away from the kink
        if x != mu:
            expected = [2 * x, 0.0] if x < mu else [0.0, 2 * mu]
            np.testing.assert_allclose(g[:2], expected, atol=1e-15)


def test_casadi_version_agrees_with_jax():
    pytest.importorskip("casadi")
    from sdlcs_jax.planners.nlp._erm import erm_casadi

    for x, mu, sigma in GRID + [(2.0, 0.0, 1e-10), (0.0, 0.2, 1e-6)]:
        assert float(erm_casadi(x, mu, sigma)) == pytest.approx(
            float(erm_expectation(x, mu, sigma)), rel=1e-12, abs=1e-15
        )
