"""The state covariance along the plan's contact modes (`sigma_x="modes"`): against sampled
exact-LCP rollouts, as a fixed point of the planner, and the promise it restores."""

import jax.numpy as jnp
import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import PlanningError, plan_from_inputs, systems
from sdlcs_jax._plan_io import plan_from_dict, plan_to_dict
from sdlcs_jax.planners import (
    plan_miqpcc,
    propagate_covariance,
    propagate_covariance_along_modes,
)
from sdlcs_jax.planners.miqp import _replan

DT, K, N = 0.1, 20.0, 12


def wall_model(p):
    """A unit mass pressed into a soft wall (stiffness K) occupying x1 < 0: y = lam/K + x1."""
    return sj.lcs(
        A=[[1.0, DT], [0.0, 1.0]],
        B=[[0.0], [DT]],
        C=[[0.0], [DT]],
        D=[[1.0, 0.0]],
        E=[[0.0]],
        F=[[1.0 / K]],
        h=[0.0],
        g=jnp.zeros(2) + 0.0 * p["unused"],
    )


WALL = sj.SDLCS(wall_model, {"unused": 0.0}, {}, W=np.diag([1e-6, 4e-4]), V=[[1e-6]], name="wall")


def wall_task():
    return sj.Task(
        horizon=N,
        dt=DT,
        x0=[-0.1, 0.0],  # pressed 0.1 into the wall: lam = 2, balanced by u = -2
        Sigma0=np.diag([1e-4, 1e-4]),
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        constraints=[sj.upper(0, 1.0, 2, 0.1, "terminal", "x1_N")],
        epsilon=0.01,
        big_m=100.0,
        lambda_u=[10.0],
        delta=0.2,
    )


def test_without_contact_it_is_the_papers_covariance():
    system, task = systems.get("cartpole_softwalls", 0.1)
    none = np.zeros((task.horizon, system.nc), dtype=bool)
    np.testing.assert_array_equal(
        propagate_covariance_along_modes(system, task, none), propagate_covariance(system, task)
    )
    with pytest.raises(ValueError, match=r"z: expected shape \(20, 2\)"):
        propagate_covariance_along_modes(system, task, none[:3])


def test_matches_sampled_rollouts_that_stay_in_contact():
    """In contact the wall is a spring: the exact LCP's samples follow the mode-aware
    covariance, and the paper's (lambda deterministic) misses it."""
    task = wall_task()
    plan = plan_from_inputs(WALL, task, np.full((N, 1), -2.0))
    samples = sj.trajectories(plan, 20_000, seed=3)
    assert np.all(samples["lam"] > 0)  # every sample stays in contact: the modes hold
    z = np.ones((N, 1), dtype=bool)
    modes = propagate_covariance_along_modes(WALL, task, z)
    paper = propagate_covariance(WALL, task)
    for k in (4, 8, N):
        emp = np.cov(samples["x"][:, k].T)
        # variance of a variance estimate: 2 sigma^4 / n; 5 % is > 5 standard errors here
        np.testing.assert_allclose(np.diag(emp), np.diag(modes[k]), rtol=0.05)
        corr = emp[0, 1] / np.sqrt(emp[0, 0] * emp[1, 1])
        corr_m = modes[k][0, 1] / np.sqrt(modes[k][0, 0] * modes[k][1, 1])
        assert abs(corr - corr_m) < 0.05
    # the paper's covariance is far off by the end (the spring exchanges x1 and x2)
    assert abs(paper[N][0, 0] / modes[N][0, 0] - 1) > 0.3


def test_modes_plan_keeps_its_promise_where_the_papers_does_not():
    """The cartpole, contact="lcp", Delta = 0.02: the paper's covariance ignores the walls'
    response to the state and the plan fails its promise; along the modes it keeps it."""
    system, task = systems.get("cartpole_softwalls", 0.02, u_bound=6.0)
    paper = plan_miqpcc(system, task, contact="lcp")
    modes = plan_miqpcc(system, task, contact="lcp", sigma_x="modes")
    assert paper.settings["sigma_x"] == "paper"
    s = modes.settings
    assert s["sigma_x"] == "modes" and s["sigma_x_iterations"] >= 1
    assert len(s["sigma_x_solve_times"]) == s["sigma_x_iterations"] + 1
    assert modes.solve_time == pytest.approx(sum(s["sigma_x_solve_times"]))
    # a fixed point: the plan's covariance is the one along its own modes
    np.testing.assert_allclose(
        modes.Sigma_x, propagate_covariance_along_modes(system, task, modes.z), rtol=1e-12
    )
    assert modes.objective > paper.objective  # the wider covariance costs margin
    r_paper = sj.verify(paper, 100_000, seed=0)
    r_modes = sj.verify(modes, 100_000, seed=0)
    assert r_paper.verdict == "FAIL" and r_paper.ci[0] > 0.02
    assert r_modes.verdict == "PASS" and r_modes.ci[1] < 0.02
    # it survives the plan file
    assert plan_from_dict(plan_to_dict(modes)).settings["sigma_x"] == "modes"


def test_modes_that_never_settle_raise(monkeypatch):
    system, task = systems.get("cartpole_softwalls", 0.1)
    real = _replan.solve_miqp
    flip = {"n": 0}

    def alternating(*args, **kw):
        plan = real(*args, **kw)
        flip["n"] += 1
        if flip["n"] % 2:  # every other solve pretends to choose other modes
            z = np.asarray(plan.z).copy()
            z[-1, 0] = not z[-1, 0]
            plan = plan.replace(z=z)
        return plan

    monkeypatch.setattr(_replan, "solve_miqp", alternating)
    with pytest.raises(PlanningError, match=r"did not settle in 2 re-plans"):
        plan_miqpcc(system, task, sigma_x="modes", sigma_x_iterations=2)


def test_bad_sigma_x_settings():
    system, task = systems.get("cartpole_softwalls", 0.1)
    with pytest.raises(ValueError, match="sigma_x: expected one of"):
        plan_miqpcc(system, task, sigma_x="full")
    with pytest.raises(ValueError, match="sigma_x_iterations: expected a positive integer"):
        plan_miqpcc(system, task, sigma_x="modes", sigma_x_iterations=0)


def test_singular_contact_sets_fall_back_to_the_papers_step():
    """Sticking friction: F restricted to the channels in contact is singular (the friction
    force is not a function of the state through them), so those steps use the paper's
    propagation, and say so."""
    system, task = systems.get("sliding_box", 0.1)
    paper = propagate_covariance(system, task)
    z = np.zeros((task.horizon, system.nc), dtype=bool)
    z[:, 1:] = True  # both friction channels: F = [[1, -1], [-1, 1]]
    S, fallback = propagate_covariance_along_modes(system, task, z, return_fallback=True)
    assert fallback == list(range(task.horizon))
    np.testing.assert_array_equal(S, paper)
    z[3] = True  # all three channels: F is invertible (det 4), so step 3 uses the modes
    S, fallback = propagate_covariance_along_modes(system, task, z, return_fallback=True)
    assert 3 not in fallback and len(fallback) == task.horizon - 1
    # the box's LCP does not depend on the state (D = 0, V = 0, mu enters h): its forces
    # cannot respond to the state, and the covariance is the paper's at every step
    assert not np.any(np.asarray(system.nominal.D))
    np.testing.assert_array_equal(S, paper)
