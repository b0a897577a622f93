"""The MIQPCC planner against independent references: analytic Gaussian probabilities, the
paper's constraints re-derived from the plan's fields, monotonicity in Delta, the nominal
problem, and the exact simulator (cartpole, about 1-2 s per solve)."""

import json
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from helpers import check_plan_by_hand
from scipy.stats import norm

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper import LCP_VARIANT_TASK, make_paper_plan, paper_plans, plan_filename
from sdlcs_jax.planners import plan_miqpcc, plan_nominal, propagate_covariance, sigma_y
from sdlcs_jax.planners import y_std as psi
from sdlcs_jax.planners.miqp import coefficients

CARTPOLE = "cartpole_softwalls"
DELTAS = (0.5, 0.2, 0.1, 0.02)


@pytest.fixture(scope="module")
def cartpole_plans():
    """One MIQPCC plan per paper Delta (default settings)."""
    out = {}
    for delta in DELTAS:
        system, task = systems.get(CARTPOLE, delta)
        out[delta] = plan_miqpcc(system, task, time_limit=60)
    return out


# --- deterministic equivalents ---------------------------------------------------------------


def test_state_chance_constraint_matches_analytic_probability():
    """a^T xbar <= b - alpha kappa  <=>  P(a^T x > b) <= risk, with equality on the boundary:
    analytically, and by the verifier's sampling of x0 ~ N(xbar, Sigma).

    Catches: the verifier's x0 spread 10 % too wide (p-hat off by more than 5 sigma).
    """
    rng = np.random.default_rng(0)
    S = rng.normal(size=(3, 3))
    Sigma = S @ S.T + 0.1 * np.eye(3)
    a = np.array([1.0, -2.0, 0.5])
    b = 1.0
    for risk in (0.2, 1e-2, 1e-4):
        system = sj.SDLCS(
            lambda p: sj.lcs(
                A=np.eye(3),
                B=np.zeros((3, 1)),
                C=np.zeros((3, 1)),
                D=np.zeros((1, 3)),
                E=np.zeros((1, 1)),
                F=[[1.0]],
                h=[1.0],
            ),
            {},
        )
        task = sj.Task(
            horizon=1,
            dt=0.1,
            x0=np.zeros(3),
            Sigma0=Sigma,
            Q=np.zeros((3, 3)),
            R=[[1.0]],
            constraints=[sj.StateConstraint(tuple(a), b, risk, (0,), "row")],
            epsilon=0.1,
            big_m=10.0,
            lambda_u=[1.0],
            delta=0.5,
        )
        coef = coefficients(system, task)
        kappa = np.sqrt(a @ Sigma @ a)
        assert coef.kappa[0, 0] == pytest.approx(kappa, rel=1e-12)
        mean = coef.state_rhs[0, 0] / 1.0  # a mean on the boundary: a^T xbar = b - alpha kappa
        p_exact = norm.sf((b - mean) / kappa)
        assert p_exact == pytest.approx(risk, rel=1e-9)
        # and by the verifier's Monte Carlo of x0 ~ N(xbar, Sigma) from a mean on the boundary
        # (fixed seed): |p_hat - p| < 5 sigma
        on_boundary = task.replace(x0=a * mean / (a @ a))
        plan = sj.plan_from_inputs(system, on_boundary, np.zeros((1, 1)))
        n = 400_000 if risk >= 1e-2 else 4_000_000
        p_hat = sj.verify(plan, n, seed=3).probability
        assert abs(p_hat - risk) < 5 * np.sqrt(risk * (1 - risk) / n)


def test_complementarity_quantiles_follow_theta():
    system, task = systems.get(CARTPOLE, 0.1)
    coef = coefficients(system, task)
    theta = 0.1 / (2 * task.horizon * system.nc)
    assert coef.mult.theta == pytest.approx(theta)
    # each one-sided half of the contact band has risk theta / 2, no contact has theta
    assert norm.sf(coef.mult.zeta) == pytest.approx(theta / 2, rel=1e-9)
    assert norm.sf(coef.mult.eta) == pytest.approx(theta, rel=1e-9)


def test_covariance_propagation_matches_sampled_linear_gaussian_rollouts():
    """Sigma_{k+1} = A Sigma A^T + W against sampled mean-dynamics rollouts (lambda fixed)."""
    system, task = systems.get(CARTPOLE, 0.1)
    Sigma0 = np.diag([1e-4, 4e-4, 1e-6, 1e-4])
    task = task.replace(Sigma0=Sigma0)
    S = propagate_covariance(system, task)
    A = np.asarray(system.nominal.A)
    L0 = np.linalg.cholesky(Sigma0)
    Lw = np.sqrt(np.diag(np.asarray(system.W)))
    rng = np.random.default_rng(1)
    n = 200_000
    x = rng.normal(size=(n, 4)) @ L0.T
    for _ in range(5):
        x = x @ A.T + rng.normal(size=(n, 4)) * Lw
    emp = np.cov(x.T)
    scale = np.sqrt(np.outer(np.diag(S[5]), np.diag(S[5]))) + 1e-30
    assert np.all(np.abs(emp - S[5]) <= 0.02 * scale + 1e-12)


def test_sigma_y_readings_by_hand():
    # cartpole, "paper": psi = std(1/k) * lambda_u on each wall
    system, task = systems.get(CARTPOLE, 0.5)
    np.testing.assert_allclose(psi(system, task), 1e-5 * 10.0, rtol=1e-12)
    # "full" adds diag(D Sigma_x,k D^T); at k = 1 Sigma_x = W
    full = task.replace(sigma_y="full")
    D = np.asarray(system.nominal.D)
    expected = 1e-8 + np.diag(D @ np.asarray(system.W) @ D.T)
    np.testing.assert_allclose(np.diagonal(sigma_y(system, full)[1]), expected, rtol=1e-12)
    np.testing.assert_allclose(np.diagonal(sigma_y(system, full)[0]), 1e-8, rtol=1e-12)
    # dual manipulators, "parametric": mu enters h (std 1e-4 * m g on the gamma channel)
    system, task = systems.get("dual_manipulators", 0.5)
    p_paper = psi(system, task)
    p_param = psi(system, task.replace(sigma_y="parametric"))
    np.testing.assert_allclose(p_paper[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(p_param[:, 2], 1e-4 * 9.81, rtol=1e-9)
    np.testing.assert_allclose(p_param[:, :2], 1e-4 * 5.0, rtol=1e-9)


# --- plans ---------------------------------------------------------------------------------


def test_plans_satisfy_their_own_constraints(cartpole_plans):
    """Catches: the planner's covariance propagated as A^T S A, or with 0.9 W."""
    for delta, plan in cartpole_plans.items():
        assert plan.method == "miqpcc" and plan.status == "optimal", delta
        assert plan.gap <= 1e-4
        check_plan_by_hand(plan)
        # the cartpole starts touching wall 2: contact at the first step
        assert bool(np.asarray(plan.z)[0, 1])


def test_cartpole_input_bound_is_active_at_the_start(cartpole_plans):
    for plan in cartpole_plans.values():
        assert float(np.asarray(plan.u)[0, 0]) == pytest.approx(float(plan.task.u_min[0]), abs=1e-6)


def test_optimal_cost_does_not_decrease_as_delta_decreases(cartpole_plans):
    plans = [cartpole_plans[d] for d in DELTAS]
    for looser, tighter in zip(plans[:-1], plans[1:], strict=True):
        slack = (looser.gap + tighter.gap + 1e-6) * abs(looser.objective)
        assert tighter.objective >= looser.objective - slack


def test_settings_are_json_and_complete(cartpole_plans):
    plan = cartpole_plans[0.5]
    settings = json.loads(json.dumps(plan.settings))
    for key in ("sigma_y", "big_m", "tighten", "time_limit", "mip_gap", "warm_start", "contact"):
        assert key in settings
    assert settings["sigma_y"] == "paper" and settings["big_m"] == "tightened"
    assert plan.solver == "SCIP" and plan.solve_time > 0


def test_tightening_keeps_the_optimum(cartpole_plans):
    system, task = systems.get(CARTPOLE, 0.5)
    paper = plan_miqpcc(system, task, tighten=False, warm_start=False, time_limit=60)
    tight = cartpole_plans[0.5]
    assert paper.settings["big_m"] == "constant"
    assert paper.objective == pytest.approx(tight.objective, rel=2e-4)
    check_plan_by_hand(paper)


def test_warm_start_from_a_plan(cartpole_plans):
    system, task = systems.get(CARTPOLE, 0.5)
    again = plan_miqpcc(system, task, warm_start=cartpole_plans[0.5], time_limit=60)
    assert again.settings["warm_start"] == "plan" and again.settings["warm_start_used"]
    assert again.objective == pytest.approx(cartpole_plans[0.5].objective, rel=2e-4)


def test_nominal_plan_is_the_miqpcc_without_uncertainty():
    system, task = systems.get(CARTPOLE, 0.1)
    nominal = plan_nominal(system, task, time_limit=60)
    zero = plan_miqpcc(system.deterministic(), task.replace(Sigma0=np.zeros((4, 4))), time_limit=60)
    assert nominal.method == "nominal" and zero.method == "miqpcc"
    assert nominal.objective == pytest.approx(zero.objective, rel=1e-5)
    np.testing.assert_allclose(np.asarray(nominal.u), np.asarray(zero.u), atol=1e-4)
    np.testing.assert_array_equal(np.asarray(nominal.z), np.asarray(zero.z))
    assert not np.any(np.asarray(nominal.psi)) and not np.any(np.asarray(nominal.Sigma_x))
    # stored with the real system, so a verifier judges it under the real uncertainty
    assert nominal.system.param_std == system.param_std
    assert zero.system.param_std == {}


def test_lcp_contact_removes_the_replay_mismatch():
    """contact="lcp" keeps ybar = 0 in contact: the exact simulator reproduces the plan."""
    system, task = systems.get(CARTPOLE, 0.5, u_bound=6.0)
    paper = plan_miqpcc(system, task, warm_start=False, time_limit=60)
    exact = plan_miqpcc(system, task, warm_start=False, time_limit=60, contact="lcp")
    dev = {}
    for name, plan in (("paper", paper), ("lcp", exact)):
        replay = sj.simulate(system, task.x0, plan.u)
        dev[name] = np.abs(replay.x - np.asarray(plan.x)).max()
    assert dev["lcp"] < 1e-6 < 1e-2 < dev["paper"]
    assert exact.settings["contact"] == "lcp"


STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"


def _same_plan(got, stored, what):
    """The same optimum: the objective within the MIP gap, the same modes, the same inputs."""
    assert got.status == stored.status == "optimal", what
    assert got.objective == pytest.approx(stored.objective, rel=2e-4), what
    np.testing.assert_array_equal(np.asarray(got.z), np.asarray(stored.z), err_msg=what)
    np.testing.assert_allclose(np.asarray(got.u), np.asarray(stored.u), atol=1e-4, err_msg=what)


@pytest.mark.slow
def test_stored_cartpole_plans_are_what_the_planner_makes_today(cartpole_plans):
    """The CI gate (checks.toml) re-checks what the stored plans do, not that the planner
    still makes them: the cartpole's ten stored MIQPCC and nominal plans, re-planned here
    (SCIP, about a second each; the paper-form MIQPCC plans are the module's fixture).

    Catches: a planner change that moves an optimum, e.g. zeta computed from theta instead
    of theta / 2, or the lcp variant's input bound changed (7 N for 6 N).
    """
    for delta, plan in cartpole_plans.items():
        _same_plan(plan, sj.load_plan(STORED / f"{CARTPOLE}_miqpcc_d{delta:g}.json"), delta)
    options = LCP_VARIANT_TASK[CARTPOLE]
    for _, delta, plan in paper_plans([CARTPOLE], time_limit=60, contact="lcp", **options):
        _same_plan(plan, sj.load_plan(STORED / f"{CARTPOLE}_miqpcc_lcp_d{delta:g}.json"), delta)
    for contact in ("paper", "lcp"):
        plan = make_paper_plan(CARTPOLE, "nominal", None, time_limit=60, contact=contact)
        _same_plan(
            plan, sj.load_plan(STORED / plan_filename(CARTPOLE, "nominal", None, contact)), contact
        )


# --- failure paths ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "solver, match",
    [
        ("NOPE", r"cannot solve a mixed-integer QP.*SCIP via pip install pyscipopt"),
        ("HIGHS", r"HIGHS.*cannot solve a mixed-integer QP"),
        ("GUROBI", r"GUROBI is not installed: pip install gurobipy"),
    ],
)
def test_solver_missing(solver, match):
    if solver in cp.installed_solvers() and solver == "GUROBI":
        pytest.skip("GUROBI is installed here")
    system, task = systems.get(CARTPOLE, 0.5)
    with pytest.raises(sj.SolverMissingError, match=match):
        plan_miqpcc(system, task, solver=solver)


def test_time_limit_without_incumbent_raises():
    system, task = systems.get("dual_manipulators", 0.5)
    with pytest.raises(sj.NoIncumbentError, match="time limit"):
        plan_miqpcc(system, task, time_limit=1e-3, warm_start=False, tighten=False)


def test_bad_settings_raise_value_errors():
    system, task = systems.get(CARTPOLE, 0.5)
    with pytest.raises(ValueError, match="contact: expected one of"):
        plan_miqpcc(system, task, contact="nope")
    with pytest.raises(ValueError, match="mip_gap"):
        plan_miqpcc(system, task, mip_gap=2.0)
    with pytest.raises(ValueError, match="time_limit"):
        plan_miqpcc(system, task, time_limit=0)


def test_paper_plans_chain_reaches_the_same_optima(cartpole_plans):
    """Chained from the smallest Delta up, each plan warm-starts from the previous one."""
    got = list(paper_plans([CARTPOLE], time_limit=60))
    assert [(name, delta) for name, delta, _ in got] == [(CARTPOLE, d) for d in DELTAS]
    for _, delta, plan in got:
        assert plan.status == "optimal"
        assert plan.objective == pytest.approx(cartpole_plans[delta].objective, rel=2e-4)
        assert plan.settings["warm_start"] == ("plan" if delta != min(DELTAS) else True)
        assert plan.settings["warm_start_used"] or delta == min(DELTAS)
