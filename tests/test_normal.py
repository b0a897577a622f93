"""The verifier's normal generator: accuracy of the inversion and the distribution of draws."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from sdlcs_jax._normal import ndtri, normal, uniform_open


def test_ndtri_matches_scipy_to_float64_accuracy():
    p = np.concatenate(
        [np.linspace(1e-9, 1 - 1e-9, 20001), [2.0**-53, 1e-300, 1e-30, 1e-12, 0.5, 1 - 2.0**-53]]
    )
    got = np.asarray(jax.jit(ndtri)(jnp.asarray(p)))
    ref = stats.norm.ppf(p)
    rel = np.abs(got - ref) / np.maximum(np.abs(ref), 1e-300)
    assert rel.max() < 5e-15
    assert np.all(np.diff(got[:20001]) > 0)  # monotone


def test_uniform_is_open_interval():
    bits = jnp.array([0, 2**64 - 1, 2**63], dtype=jnp.uint64)
    u = np.asarray(uniform_open(bits))
    assert u[0] == 2.0**-53 and 0 < u[0]
    assert u[1] == 1 - 2.0**-53 and u[1] < 1
    assert u[2] == 0.5 + 2.0**-53


def test_draws_are_standard_normal():
    z = np.asarray(normal(jax.random.key(1), (400_000,)))
    assert z.dtype == np.float64
    assert abs(z.mean()) < 4 / np.sqrt(z.size)
    assert abs(z.var() - 1) < 4 * np.sqrt(2 / z.size)
    # Kolmogorov-Smirnov against N(0, 1) at a fixed seed
    assert stats.kstest(z, "norm").pvalue > 1e-3
    # tail frequencies
    for t in (2.0, 3.0):
        p = 2 * stats.norm.sf(t)
        assert abs(np.mean(np.abs(z) > t) - p) < 4 * np.sqrt(p / z.size)
