"""SDLCS / Task construction: validation messages, Euler discretisation, helpers."""

import re

import jax.numpy as jnp
import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import systems


def tiny_model(p):
    return sj.lcs(A=[[1.0]], B=[[1.0]], C=[[p["c"]]], D=[[1.0]], E=[[0.0]], F=[[p["f"]]], h=[0.0])


def test_lcs_shape_error_names_matrix_and_shapes():
    with pytest.raises(ValueError, match=r"LCS\.B: expected shape \(2, 1\), got \(3, 1\)"):
        sj.lcs(
            A=np.eye(2),
            B=np.ones((3, 1)),
            C=np.ones((2, 1)),
            D=np.ones((1, 2)),
            E=np.ones((1, 1)),
            F=np.ones((1, 1)),
            h=np.ones(1),
        )
    with pytest.raises(ValueError, match=r"LCS\.F: expected shape \(2, 2\), got \(2, 3\)"):
        sj.lcs(
            A=np.eye(2),
            B=np.ones((2, 1)),
            C=np.ones((2, 2)),
            D=np.ones((2, 2)),
            E=np.ones((2, 1)),
            F=np.ones((2, 3)),
            h=np.ones(2),
        )


def test_negative_std_rejected():
    with pytest.raises(
        ValueError, match=r"param_std\['f'\]: expected a positive finite std, got -0.1"
    ):
        sj.SDLCS(tiny_model, {"c": 1.0, "f": 1.0}, {"f": -0.1})


def test_unknown_uncertain_parameter_rejected():
    with pytest.raises(ValueError, match=r"param_std\['k'\]: unknown parameter"):
        sj.SDLCS(tiny_model, {"c": 1.0, "f": 1.0}, {"k": 0.1})


def test_non_psd_covariance_rejected():
    with pytest.raises(ValueError, match=r"SDLCS\.W: covariance must be positive semidefinite"):
        sj.SDLCS(tiny_model, {"c": 1.0, "f": 1.0}, W=[[-1e-3]])
    with pytest.raises(ValueError, match=r"SDLCS\.V: expected shape \(1, 1\), got \(2, 2\)"):
        sj.SDLCS(tiny_model, {"c": 1.0, "f": 1.0}, V=np.eye(2))


def test_asymmetric_covariance_rejected():
    _, task = systems.get("sliding_box")
    with pytest.raises(ValueError, match=r"Task\.Sigma0: covariance must be symmetric"):
        task.replace(Sigma0=[[1.0, 0.5], [0.0, 1.0]])


@pytest.mark.parametrize("risk", [0.0, -0.1, 0.51, 1.0])
def test_constraint_risk_outside_range_rejected(risk):
    _, task = systems.get("sliding_box")
    bad = sj.upper(0, 1.0, 2, risk, "running", "too_risky")
    with pytest.raises(
        ValueError,
        match=r"constraints\[5\] \(too_risky\)\.risk: expected a probability in \(0, 0.5\]",
    ):
        task.replace(constraints=task.constraints + (bad,))


@pytest.mark.parametrize("delta", [0.0, 0.6, -1.0])
def test_delta_outside_range_rejected(delta):
    with pytest.raises(ValueError, match=r"Task\.delta: expected a probability in \(0, 0\.5\]"):
        systems.get("cartpole_softwalls", delta=delta)


def test_horizon_must_be_positive_integer():
    _, task = systems.get("sliding_box")
    with pytest.raises(ValueError, match=r"Task\.horizon: expected a positive integer, got -3"):
        task.replace(horizon=-3)


def test_horizon_bounded():
    _, task = systems.get("sliding_box")
    with pytest.raises(
        ValueError, match=r"Task\.horizon: expected at most 100000 steps, got 100001"
    ):
        task.replace(horizon=100_001)


@pytest.mark.parametrize("x0", [[0.0], [0.0, 1.0, 2.0], [[0.0, 1.0]]])
def test_x0_shape_error_names_x0_and_both_shapes(x0):
    # nx comes from Q (2 x 2 for the sliding box): a wrong x0 is x0's error, not Sigma0's
    _, task = systems.get("sliding_box")
    shape = np.shape(x0)
    with pytest.raises(
        ValueError, match=rf"^Task\.x0: expected shape \(2,\), got {re.escape(str(shape))}$"
    ):
        task.replace(x0=x0)


def test_q_must_be_square():
    _, task = systems.get("sliding_box")
    with pytest.raises(ValueError, match=r"Task\.Q: expected a square matrix, got shape \(2, 3\)"):
        task.replace(Q=np.ones((2, 3)))


def test_lambda_u_above_big_m_rejected():
    with pytest.raises(ValueError, match=r"Task\.lambda_u: must not exceed big_m"):
        systems.get("cartpole_softwalls", lambda_u=200.0)


def test_euler_with_algebraic_row():
    Ac = np.array([[0.0, 1.0], [-2.0, -3.0]])
    Bc = np.array([[0.0], [5.0]])
    Cc = np.array([[0.0], [7.0]])
    A, B, C, g = sj.euler(Ac, Bc, Cc, 0.1, algebraic=(1,))
    np.testing.assert_allclose(A, [[1.0, 0.1], [-2.0, -3.0]])
    np.testing.assert_allclose(B, [[0.0], [5.0]])
    np.testing.assert_allclose(C, [[0.0], [7.0]])
    A, B, C, g = sj.euler(Ac, Bc, Cc, 0.1)
    np.testing.assert_allclose(A, np.eye(2) + 0.1 * Ac)
    np.testing.assert_allclose(B, 0.1 * Bc)
    np.testing.assert_array_equal(g, [0.0, 0.0])


def test_sensitivities_are_exact_derivatives():
    system, _ = systems.get("dual_manipulators")
    sens = system.sensitivities()
    np.testing.assert_allclose(np.asarray(sens["inv_k"].F), np.diag([1.0, 1.0, 0, 0, 0]))
    np.testing.assert_allclose(np.asarray(sens["mu"].h), [0, 0, 9.81, 0, 0])
    assert not np.any(np.asarray(sens["mu"].F))


@pytest.mark.parametrize("name", systems.names())
def test_affine_copy_reproduces_model(name):
    from sdlcs_jax._lcs import affine_copy

    system, _ = systems.get(name)
    copy = affine_copy(system)
    shifted = {p: system.params[p] + 3 * s for p, s in system.param_std.items()}
    a, b = system.matrices(shifted).as_dict(), copy.matrices(shifted).as_dict()
    for key in a:
        np.testing.assert_allclose(b[key], a[key], rtol=1e-13, atol=1e-15)


def test_deterministic_removes_uncertainty():
    system, _ = systems.get("cartpole_softwalls")
    det = system.deterministic()
    assert det.param_std == {} and not np.any(np.asarray(det.W))
    np.testing.assert_array_equal(det.nominal.F, system.nominal.F)


def test_with_delta_scales_risks():
    _, task = systems.get("sliding_box", delta=0.1)
    other = task.with_delta(0.01)
    _, expected = systems.get("sliding_box", delta=0.01)
    assert [c.risk for c in other.constraints] == pytest.approx(
        [c.risk for c in expected.constraints]
    )


def test_system_is_a_pytree_with_static_model():
    """Arrays are the leaves, the model and the parameter values static: a jitted function
    of the system traces once for systems that differ only in their arrays (W here), and
    once more for other parameter values; flatten and unflatten give the system back.

    Catches: W made a static field, or the parameter values made dynamic leaves.
    """
    import jax

    system, _ = systems.get("sliding_box")
    leaves, treedef = jax.tree_util.tree_flatten(system)
    assert all(isinstance(leaf, jnp.ndarray) for leaf in leaves)
    noisier = system.replace(W=4 * np.asarray(system.W))
    other_mu = system.replace(params={"mu": 0.2})
    assert jax.tree_util.tree_structure(noisier) == treedef
    assert hash(jax.tree_util.tree_structure(noisier)) == hash(treedef)
    assert jax.tree_util.tree_structure(other_mu) != treedef
    traces = []

    @jax.jit
    def noise_trace(s):
        traces.append(s.params["mu"])
        return jnp.trace(s.W)

    assert float(noise_trace(system)) == pytest.approx(float(jnp.trace(system.W)))
    assert float(noise_trace(noisier)) == pytest.approx(4 * float(jnp.trace(system.W)))
    assert traces == [0.1]
    noise_trace(other_mu)
    assert traces == [0.1, 0.2]
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert back.model is system.model and back.params == system.params
    for key, value in system.nominal.as_dict().items():
        np.testing.assert_array_equal(back.nominal.as_dict()[key], value)
