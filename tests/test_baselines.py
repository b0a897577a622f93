"""ERM and CCC plans: each satisfies its own constraints (checked here in numpy, from the plan's
arrays and the nominal matrices), reduces to the nominal problem without uncertainty (and the
nominal plan satisfies theirs), and reports its settings and failures honestly."""

import sys

import numpy as np
import pytest
from helpers import independent_replay
from scipy.stats import norm

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper import LCP_VARIANT_TASK, benchmark_plans, format_table, replay_check
from sdlcs_jax.planners import (
    COMP_TOL,
    erm_expectation,
    plan_ccc,
    plan_erm,
    plan_nominal,
    residuals,
)

pytest.importorskip("casadi")

TOL = 1e-7
# IPOPT's "Solved_To_Acceptable_Level" is common on strict complementarity (degenerate MPCC);
# the constraints are then checked here to TOL all the same.
CONVERGED = ("optimal", "acceptable")
NAMES = ("cartpole_softwalls", "sliding_box", "dual_manipulators")
# Short horizons keep the tests fast; the cartpole keeps its N = 20 because with strict
# complementarity (CCC, or the noise-free problem without the 1e-4 relaxation) it cannot reach
# the terminal set in fewer than about 15 steps, and it solves in milliseconds anyway.
HORIZON = {"cartpole_softwalls": 20, "sliding_box": 8, "dual_manipulators": 8}
# The homotopy driven to t = 0: exact complementarity at the end (IPOPT solves it at these
# horizons; docs/baselines.md notes restoration failures for the dual manipulators at N = 20).
EXACT = (1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 0.0)
# An MIQP plan (SCIP, polished by Clarabel) is feasible to about 1e-8; an exact-complementarity
# NLP plan's min(lambda, y) to about 1e-7 (dual manipulators).
NOMINAL_TOL = 1e-6


def problem(name):
    return systems.get(name, horizon=HORIZON[name])


def hand_std(system, x, u, lam):
    """sigma_{k,i} from finite differences of the model in each uncertain parameter."""
    var = np.zeros(lam.shape)
    for p, std in system.param_std.items():
        step = 1e-2 * abs(system.params[p])  # the benchmarks are affine in theta
        up = system.matrices({p: system.params[p] + step}).as_dict()
        dn = system.matrices({p: system.params[p] - step}).as_dict()

        def y_of(m):
            return x @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]

        var += (std * (y_of(up) - y_of(dn)) / (2 * step)) ** 2
    return np.sqrt(var + np.diag(np.asarray(system.V)))


def zero_uncertainty_problem(name):
    """`(system.deterministic(), task)`; the cartpole with the contact="lcp" variant's 6 N input
    bound, without which the exact-contact nominal MIQP is infeasible (it may not use the
    epsilon band as extra force; docs/results.md)."""
    system, task = systems.get(name, horizon=HORIZON[name], **LCP_VARIANT_TASK.get(name, {}))
    return system.deterministic(), task


def nominal_problem_violation(system, task, u, x, lam):
    """Largest violation of each constraint of the noise-free problem, from the nominal
    matrices: x0, the exact LCP dynamics (lambda >= 0, y >= 0, complementarity as
    |min(lambda, y)|), the input bounds, lambda <= lambda_u and the terminal set."""
    m = system.nominal.as_dict()
    u, x, lam = (np.asarray(a) for a in (u, x, lam))
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    G, b, _, _ = task.constraint_arrays()
    term = task.terminal_mask()

    def pos(a):
        return float(np.max(np.clip(a, 0.0, None), initial=0.0))

    return {
        "x0": float(np.max(np.abs(x[0] - np.asarray(task.x0)))),
        "dynamics": float(
            np.max(np.abs(x[1:] - (x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"])))
        ),
        "lam_nonneg": pos(-lam),
        "y_nonneg": pos(-y),
        "complementarity": float(np.max(np.abs(np.minimum(lam, y)))),
        "lam_u": pos(lam - np.asarray(task.lambda_u)),
        "inputs": pos(np.concatenate([np.asarray(task.u_min) - u, u - np.asarray(task.u_max)])),
        "terminal": pos(G[term] @ x[-1] - b[term]),
    }


def check_own_constraints(plan, *, ccc_delta_z=None):
    """Dynamics, bounds, terminal set on the mean and the complementarity of the method."""
    system, task = plan.system, plan.task
    m = system.nominal.as_dict()
    u, x, lam = (np.asarray(a) for a in (plan.u, plan.x, plan.lam))
    np.testing.assert_array_equal(x[0], np.asarray(task.x0))
    dyn = x[1:] - (x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"])
    assert np.max(np.abs(dyn)) < TOL
    assert np.all(u >= np.asarray(task.u_min) - TOL) and np.all(u <= np.asarray(task.u_max) + TOL)
    assert np.all(lam >= -TOL) and np.all(lam <= np.asarray(task.lambda_u) + TOL)
    G, b, _, _ = task.constraint_arrays()
    term = task.terminal_mask()
    assert np.all(G[term] @ x[-1] <= b[term] + TOL)
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    # uncertain channels: those whose y moves with an uncertain parameter (or carries V)
    sigma = hand_std(system, x[:-1], u, lam)
    structural = np.zeros(system.nc, dtype=bool)
    for p in system.param_std:
        bumped = system.matrices({p: system.params[p] * 1.5 + 0.1}).as_dict()
        for f in ("D", "E", "F", "h"):
            structural |= np.abs(bumped[f] - m[f]).reshape(system.nc, -1).max(axis=1) > 0
    structural |= np.diag(np.asarray(system.V)) > 0
    assert plan.settings["uncertain_channels"] == tuple(np.flatnonzero(structural))
    cert = ~structural
    assert np.all(y[:, cert] >= -TOL)
    assert np.all(lam[:, cert] * y[:, cert] <= COMP_TOL + TOL)
    np.testing.assert_allclose(np.asarray(plan.psi), sigma, rtol=1e-6, atol=1e-12)
    if ccc_delta_z is not None:
        q = norm.ppf(ccc_delta_z)
        s, yu, lu = sigma[:, structural], y[:, structural], lam[:, structural]
        assert np.all(yu >= -s * q - TOL)
        assert np.all(lu * (yu - s * q) <= TOL)
    # the reported objective is J + beta * sum of the closed-form ERM on the uncertain channels
    Q, R = np.asarray(task.Q), np.asarray(task.R)
    J = np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u)
    erm = float(np.sum(erm_expectation(lam[:, structural], y[:, structural], sigma[:, structural])))
    assert plan.objective == pytest.approx(J + plan.settings["beta"] * erm, rel=1e-6, abs=1e-9)
    np.testing.assert_array_equal(np.asarray(plan.z), y <= task.epsilon)
    assert plan.gap == 0.0 and plan.solver == "ipopt" and plan.solve_time > 0
    return y


@pytest.mark.parametrize("name", NAMES)
def test_erm_plan_satisfies_its_own_constraints(name):
    system, task = problem(name)
    plan = plan_erm(system, task, beta=1e4)
    assert plan.method == "erm" and plan.status == "optimal", plan.settings["stages"]
    check_own_constraints(plan)
    assert plan.settings["beta"] == 1e4 and plan.settings["delta_z"] is None
    assert plan.settings["comp_tol"] == COMP_TOL
    assert all(v <= TOL for v in residuals(plan).values())


@pytest.mark.parametrize("name", NAMES)
def test_ccc_plan_satisfies_its_own_constraints(name):
    system, task = problem(name)
    plan = plan_ccc(system, task, delta_z=0.5)
    assert plan.method == "ccc" and plan.status in CONVERGED, plan.settings["stages"]
    check_own_constraints(plan, ccc_delta_z=0.5)
    assert plan.settings["delta_z"] == 0.5
    assert all(v <= TOL for v in residuals(plan).values())


def test_ccc_above_one_half_widens_the_mean_complementarity():
    system, task = problem("sliding_box")
    plan = plan_ccc(system, task, delta_z=0.9)
    assert plan.status in CONVERGED, plan.settings["stages"]
    check_own_constraints(plan, ccc_delta_z=0.9)


@pytest.mark.parametrize("delta_z", [0.4, 0.0, 1.0])
def test_ccc_rejects_delta_z_outside_its_nonempty_range(delta_z):
    system, task = problem("cartpole_softwalls")
    with pytest.raises(ValueError, match=r"delta_z must lie in \[0\.5, 1\).*lb > ub"):
        plan_ccc(system, task, delta_z=delta_z)


@pytest.mark.parametrize("planner", [plan_erm, plan_ccc])
@pytest.mark.parametrize("name", NAMES)
def test_without_uncertainty_both_reduce_to_the_nominal_problem(planner, name):
    det, task = zero_uncertainty_problem(name)
    plan = planner(det, task)
    assert plan.status in CONVERGED
    assert plan.settings["uncertain_channels"] == ()
    assert plan.settings["erm_cost"] == 0.0
    y = check_own_constraints(plan)
    # complementarity on every channel (the usual relaxation), psi = 0
    assert np.all(y >= -TOL) and np.all(np.asarray(plan.lam) * y <= COMP_TOL + TOL)
    np.testing.assert_array_equal(np.asarray(plan.psi), 0.0)
    # the nominal problem does not depend on beta (no ERM term), nor on the method
    again = plan_ccc(det, task, beta=1e5) if planner is plan_erm else plan_erm(det, task, beta=1e5)
    assert again.objective == pytest.approx(plan.objective, rel=1e-6)
    # Driven to t = 0 the solution is a plan of the nominal problem: exact LCP dynamics with
    # complementarity to tolerance, x0, input bounds, terminal set ...
    ccc_kw = {"ccc_relaxation": EXACT} if planner is plan_ccc else {}
    exact = planner(det, task, relaxation=EXACT, **ccc_kw)
    assert exact.status in CONVERGED, exact.settings["stages"]
    violation = nominal_problem_violation(det, task, exact.u, exact.x, exact.lam)
    assert all(v <= NOMINAL_TOL for v in violation.values()), violation
    # ... and what the exact LCP simulator does with its inputs (states only: the sliding
    # box's friction LCP has many lambda while it sticks, one velocity)
    traj = sj.simulate(det, task.x0, exact.u)
    assert traj.ok
    np.testing.assert_allclose(np.asarray(traj.x), np.asarray(exact.x), atol=NOMINAL_TOL)


@pytest.mark.parametrize("name", NAMES)
def test_nominal_plan_is_feasible_for_the_zero_uncertainty_nlp(name):
    # The exact-contact nominal MIQP (y-bar = 0 in contact, y-bar >= epsilon out of it) is a
    # subset of the NLP's set. The paper's contact form is not: it allows lambda > 0 with
    # y-bar up to epsilon, i.e. lambda y up to 1e-2 here, above the NLP's 1e-4.
    det, task = zero_uncertainty_problem(name)
    nominal = plan_nominal(det, task, contact="lcp", time_limit=60)
    assert nominal.method == "nominal" and nominal.status == "optimal"
    violation = nominal_problem_violation(det, task, nominal.u, nominal.x, nominal.lam)
    assert all(v <= NOMINAL_TOL for v in violation.values()), violation
    # the NLP's own residuals, on the nominal plan's arrays read as an ERM plan of det
    as_nlp = sj.Plan(
        system=det,
        task=task,
        method="erm",
        u=nominal.u,
        x=nominal.x,
        lam=nominal.lam,
        z=nominal.z,
        Sigma_x=nominal.Sigma_x,
        psi=np.zeros_like(np.asarray(nominal.psi)),
        objective=nominal.objective,
        status=nominal.status,
        gap=0.0,
        solve_time=0.0,
        solver="none",
        settings={"state_constraints": "terminal", "comp_tol": COMP_TOL},
    )
    res = residuals(as_nlp)
    assert all(v <= NOMINAL_TOL for v in res.values()), res
    # the ERM term is zero without uncertainty: the NLP's cost at this point is the nominal's
    Q, R = np.asarray(task.Q), np.asarray(task.R)
    x, u = np.asarray(nominal.x), np.asarray(nominal.u)
    J = np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u)
    assert nominal.objective == pytest.approx(J, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("planner", [plan_erm, plan_ccc])
@pytest.mark.parametrize("name", NAMES)
def test_warm_start_from_the_nominal_plan(planner, name):
    system, task = problem(name)
    plan = planner(system, task, warm_start="nominal", nominal_options={"time_limit": 60})
    assert plan.status in CONVERGED, plan.settings["stages"]
    assert plan.settings["warm_start"] in ("nominal_miqp:optimal", "nominal_miqp:time_limit")
    assert plan.settings["warm_start_solve_time"] > 0
    check_own_constraints(plan, ccc_delta_z=0.5 if planner is plan_ccc else None)
    assert all(v <= TOL for v in residuals(plan).values())


def test_nominal_plan_with_exact_complementarity_is_an_lcs_trajectory():
    # Driven to t = 0, the noise-free plan must be what the exact LCP simulator does with its
    # inputs (the cartpole's F is a positive diagonal: the LCP solution is unique).
    system, task = problem("cartpole_softwalls")
    plan = plan_erm(system.deterministic(), task, relaxation=(1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 0.0))
    assert plan.status in CONVERGED
    replay = replay_check(plan)
    assert replay.trajectory.ok and replay.deviation < 1e-6
    assert replay.reached


def test_erm_term_is_small_on_a_complementary_uncertain_plan():
    # CCC at 1/2 keeps strict complementarity on the mean of the uncertain channels: the ERM
    # term it carries is then of order sigma^2 (the term vanishes as sigma -> 0).
    system, task = problem("cartpole_softwalls")
    plan = plan_ccc(system, task)
    psi = np.asarray(plan.psi)[:, list(plan.settings["uncertain_channels"])]
    assert plan.settings["erm_cost"] <= np.sum(psi**2) * (1 + 1e-6) + 1e-12


def test_warm_start_from_a_plan_and_covariance_for_reference():
    system, task = problem("cartpole_softwalls")
    first = plan_erm(system, task, beta=1e3, warm_start="rollout")
    second = plan_erm(system, task, beta=1e3, warm_start=first)
    assert second.settings["warm_start"] == "plan:erm"
    assert second.objective == pytest.approx(first.objective, rel=1e-6)
    # Sigma_{k+1} = A Sigma_k A^T + W (no C-lambda uncertainty in the cartpole)
    A, W = np.asarray(system.nominal.A), np.asarray(system.W)
    S = np.zeros((system.nx, system.nx))
    for k in range(task.horizon):
        S = A @ S @ A.T + W
        np.testing.assert_allclose(np.asarray(second.Sigma_x[k + 1]), S, rtol=1e-12, atol=1e-18)


def test_state_constraints_all_imposes_running_rows_on_the_mean():
    system, task = problem("cartpole_softwalls")
    plan = plan_erm(system, task, state_constraints="all")
    G, b, _, active = task.constraint_arrays()
    x = np.asarray(plan.x)
    for l, k in zip(*np.nonzero(active), strict=True):
        if k > 0:
            assert G[l] @ x[k] <= b[l] + TOL


def test_bad_arguments_name_what_was_expected():
    system, task = problem("cartpole_softwalls")
    with pytest.raises(ValueError, match="beta: expected a non-negative number"):
        plan_erm(system, task, beta=-1.0)
    with pytest.raises(ValueError, match="state_constraints: expected one of"):
        plan_erm(system, task, state_constraints="running")
    with pytest.raises(ValueError, match="warm_start: expected a Plan, None"):
        plan_erm(system, task, warm_start="zeros")
    with pytest.raises(ValueError, match="ccc_relaxation: expected 4 non-negative bounds"):
        plan_ccc(system, task, ccc_relaxation=(0.0,))


def test_missing_casadi_raises_solver_missing_with_the_install_hint(monkeypatch):
    system, task = problem("cartpole_softwalls")
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(sj.SolverMissingError, match=r"pip install 'sdlcs_jax\[baselines\]'"):
        plan_erm(system, task)


def test_non_convergence_is_reported_and_the_plan_returned():
    """Catches: replay_check's deviation measured on the first state alone."""
    system, task = problem("dual_manipulators")
    plan = plan_erm(system, task, max_iter=2)
    assert plan.status == "maximum_iterations_exceeded"
    assert not plan.optimal
    assert plan.settings["ipopt_status"] == "Maximum_Iterations_Exceeded"
    assert np.all(np.isfinite(np.asarray(plan.u)))
    # still verifiable: its replay runs, and measures what an independent replay measures
    check = replay_check(plan)
    X = independent_replay(plan)
    assert check.trajectory.ok
    np.testing.assert_allclose(check.trajectory.x, X, rtol=0, atol=1e-9)
    assert check.deviation == pytest.approx(np.abs(X - np.asarray(plan.x)).max(), rel=1e-9)


def test_benchmark_plans_and_table():
    """The replays and the table against a replay computed here (brute-force LCP).

    Catches: replay_check replaying from x0 = 0, reporting the plan's terminal error as the
    replay's, or the table printing the plan's error in the replay's column.
    """
    runs = benchmark_plans(["sliding_box"], horizon=HORIZON["sliding_box"])
    assert [(r.method, r.beta) for r in runs] == [
        ("erm", 1e3),
        ("erm", 1e4),
        ("erm", 1e5),
        ("ccc", 1e3),
    ]
    table = format_table(runs)
    assert table.count("\n") == len(runs) + 1
    for r, row in zip(runs, table.splitlines()[2:], strict=True):
        X = independent_replay(r.plan)
        np.testing.assert_allclose(r.replay.trajectory.x, X, rtol=0, atol=1e-9)
        G, b, _, _ = r.plan.task.constraint_arrays()
        term = r.plan.task.terminal_mask()
        err = max(float(np.max(G[term] @ X[-1] - b[term])), 0.0)
        plan_err = max(float(np.max(G[term] @ np.asarray(r.plan.x)[-1] - b[term])), 0.0)
        assert r.replay.terminal_error == pytest.approx(err, abs=1e-9)
        assert r.replay.plan_terminal_error == pytest.approx(plan_err, abs=1e-12)
        assert r.replay.reached == (err <= 1e-6)
        dev = np.abs(X - np.asarray(r.plan.x)).max()
        assert r.replay.deviation == pytest.approx(dev, rel=1e-9)
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[0] == "sliding_box" and cells[2] == f"{r.beta:.0e}"
        assert cells[-3:] == [f"{err:.2e}", "yes" if err <= 1e-6 else "no", f"{dev:.2e}"]
