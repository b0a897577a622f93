"""The nonlinear cart-pole with spring walls (`sdlcs_jax.cartpole_nonlinear`): its
linearisation is the benchmark's, its walls are the LCP's, and its trajectories match an
independent scipy `solve_ivp` integration of the same physics on the verifier's samples."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import sdlcs_jax as sj
from sdlcs_jax import cartpole_nonlinear as cn
from sdlcs_jax import systems

STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"
PARAMS = dict(systems.get("cartpole_softwalls")[0].params)


def test_linearisation_is_the_benchmark_model():
    """d(acceleration)/d(x, u, lambda) at the upright rest state equals the benchmark's
    continuous-time A_c, B_c, C_c (recovered from its Euler matrices), and the spring walls
    give the LCP's lambda = max(0, -(D x + h)) / F_ii at any state.

    Catches: the pole angle's sign convention flipped, the tip force on the cart, a wall
    force with the wrong sign or stiffness, a centripetal term left in physics="linear"."""
    system, task = systems.get("cartpole_softwalls")
    m = system.nominal.as_dict()
    dt = task.dt
    Ac = (m["A"] - np.eye(4)) / dt
    Bc, Cc = m["B"] / dt, m["C"] / dt
    p = {k: jnp.float64(v) for k, v in PARAMS.items()}

    def acc(x, u, lam):
        return jnp.stack(cn.acceleration(x, u, lam[1] - lam[0], p))

    x0, u0, l0 = jnp.zeros(4), jnp.float64(0.0), jnp.zeros(2)
    np.testing.assert_allclose(jax.jacfwd(acc, 0)(x0, u0, l0), Ac[2:], atol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(acc, 1)(x0, u0, l0), Bc[2:, 0], atol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(acc, 2)(x0, u0, l0), Cc[2:], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(5):  # physics="linear" is the linear model at any state, not only near 0
        x, u, lam = rng.normal(size=4), rng.normal(), np.abs(rng.normal(size=2))
        got = np.asarray(cn.acceleration(jnp.asarray(x), u, lam[1] - lam[0], p, "linear"))
        np.testing.assert_allclose(got, Ac[2:] @ x + Bc[2:, 0] * u + Cc[2:] @ lam, atol=1e-12)
    for _ in range(20):
        x = rng.normal(scale=[0.2, 0.3, 1, 1])
        lam = np.asarray(cn.wall_forces(jnp.asarray(x), jnp.zeros(2), p))
        q = m["D"] @ np.array([x[0], np.sin(x[1]), 0, 0]) + m["h"]  # the gap at the true tip
        np.testing.assert_allclose(lam, np.maximum(0.0, -q) / np.diag(m["F"]), atol=1e-12)


def reference_rhs(t, x, u, params, v):
    """The cart-pole with a tip force, from the Lagrangian in the usual angle phi = -theta
    (mass matrix solved by numpy), walls as one-sided springs: written out independently."""
    g, mp, mc, l, d = (params[k] for k in ("g", "mp", "mc", "l", "d"))
    pos, th, vel, om = x
    tip = pos - l * np.sin(th)
    f = -max(0.0, tip - d - v[0]) / params["inv_k1"] + max(0.0, -d - tip - v[1]) / params["inv_k2"]
    phi, dphi = -th, -om
    M = np.array([[mc + mp, mp * l * np.cos(phi)], [mp * l * np.cos(phi), mp * l**2]])
    rhs = np.array(
        [u + f + mp * l * dphi**2 * np.sin(phi), mp * g * l * np.sin(phi) + f * l * np.cos(phi)]
    )
    ddx, ddphi = np.linalg.solve(M, rhs)
    return [vel, om, ddx, -ddphi]


def test_matches_scipy_solve_ivp_on_the_verifiers_samples():
    """Four samples of a stored paper-form plan (which drives the pole into wall 2), with the
    verifier's sampled stiffnesses, x0 and noise: every state at every step within 1e-7 of
    `solve_ivp` (RK45, rtol 1e-11, interval by interval with the input held).

    Catches: the input not held over dt (e.g. interpolated), w added before the step instead
    of after, too few RK4 substeps for the walls (at 10 the states of 256 samples are up to
    1.5e-5 off, benchmarks/results/cartpole_nonlinear.json)."""
    from helpers import rollout_draws

    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_d0.1.json")
    n = 4
    X = cn.states(plan, n, seed=2)
    params, x0, w, v = rollout_draws(plan, n, 2)
    u = np.asarray(plan.u)[:, 0]
    dt = plan.task.dt
    touched = False
    for s in range(n):
        p = dict(PARAMS, inv_k1=params["inv_k1"][s], inv_k2=params["inv_k2"][s])
        x = x0[s].copy()
        ref = [x]
        for k in range(len(u)):
            sol = solve_ivp(
                reference_rhs,
                (0, dt),
                x,
                args=(u[k], p, v[s, k]),
                rtol=1e-11,
                atol=1e-13,
                max_step=dt / 20,
            )
            x = sol.y[:, -1] + w[s, k]
            ref.append(x)
            tip = x[0] - PARAMS["l"] * np.sin(x[1])
            touched |= bool(abs(tip) > PARAMS["d"])
        np.testing.assert_allclose(X[s], np.array(ref), atol=1e-7, rtol=0)
    assert touched  # the walls act on these samples


def test_verify_counts_the_constraints():
    """`verify`'s count equals the constraints evaluated here on `states` (same samples)."""
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_lcp_d0.1.json")
    res = cn.verify(plan, 1024, seed=1)
    X = cn.states(plan, 1024, seed=1)
    G, b, _, active = plan.task.constraint_arrays()
    bad = np.any((np.einsum("li,ski->skl", G, X) > b) & active.T[None], axis=(1, 2))
    assert res.violations == int(bad.sum()) and res.samples == 1024
    assert 0 < res.probability < 1
