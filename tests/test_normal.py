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


def _ndtri_three_selects(p):
    """AS 241 with every branch computed on every lane and then selected (the former form)."""
    from sdlcs_jax._normal import _A, _B, _C, _D, _E, _F, _poly

    q = p - 0.5
    r = 0.180625 - q * q
    central = q * _poly(_A, r) / _poly(_B, r)
    s = jnp.sqrt(-jnp.log(jnp.minimum(p, 1.0 - p)))
    tail = jnp.where(
        s <= 5.0, _poly(_C, s - 1.6) / _poly(_D, s - 1.6), _poly(_E, s - 5.0) / _poly(_F, s - 5.0)
    )
    return jnp.where(jnp.abs(q) <= 0.425, central, jnp.where(q < 0, -tail, tail))


def test_ndtri_equals_the_select_form_bit_for_bit():
    # every branch, its boundaries, and a far-tail lane among ordinary ones (the lax.cond path)
    p = np.concatenate(
        [
            np.random.default_rng(0).uniform(size=5000),
            [0.075, 0.925, 0.0749999, 0.9250001, 1.3e-11, 1.4e-11, 1.5e-11, 2.0**-53],
            [1 - 2.0**-53, 1 - 1e-12, 0.5],
        ]
    )
    ref = np.asarray(jax.jit(_ndtri_three_selects)(jnp.asarray(p)))
    got = np.asarray(jax.jit(ndtri)(jnp.asarray(p)))
    assert np.array_equal(got, ref)
    # a batch with no far-tail lane takes the other side of the cond
    mid = p[:5000]
    assert np.array_equal(np.asarray(jax.jit(ndtri)(jnp.asarray(mid))), ref[:5000])
    # under vmap the cond becomes a select: same numbers
    got_v = np.asarray(jax.jit(jax.vmap(ndtri))(jnp.asarray(p.reshape(-1, 1)))).ravel()
    assert np.array_equal(got_v, got)
    # and the far tail is right (scipy as the independent reference)
    far = p < 1.4e-11
    assert far.sum() == 2
    np.testing.assert_allclose(got[far], stats.norm.ppf(p[far]), rtol=5e-15)
