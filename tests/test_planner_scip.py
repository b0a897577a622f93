"""The SCIP adapter on cvxpy's public problem data (planners/miqp/_scip.py): the model it
makes solves to cvxpy's own SCIP optimum, and a start solution is SCIP's first incumbent."""

import contextlib
import warnings

import cvxpy as cp
import numpy as np
import pytest

from sdlcs_jax import systems
from sdlcs_jax.planners.miqp import build, coefficients, solve, tighten


@pytest.fixture(scope="module")
def cartpole():
    system, task = systems.get("cartpole_softwalls", delta=0.5)
    coef, _ = tighten(system, task, coefficients(system, task))
    return system, task, coef


def test_same_optimum_as_cvxpys_own_scip(cartpole):
    """The independent reference is cvxpy's built-in SCIP interface on the same problem.

    Catches: a sign or row-range error in the translation of the conic data (equalities,
    inequalities, cones), or the point written back in the wrong (row-major) order.
    """
    system, task, coef = cartpole
    ours, handles = build(system, task, coef)
    info = solve(ours, solver="SCIP", mip_gap=1e-6)
    reference, _ = build(system, task, coef)
    with warnings.catch_warnings():  # cvxpy calls SCIP's "gaplimit" inaccurate
        warnings.simplefilter("ignore", UserWarning)
        reference.solve(solver=cp.SCIP, scip_params={"limits/gap": 1e-6})
    assert info.status == "optimal" and info.has_point
    assert abs(ours.objective.value - reference.value) <= 1e-6 * reference.value
    # the point read back is the one whose cost SCIP reports
    assert task.cost(handles.x.value, handles.u.value) == pytest.approx(
        ours.objective.value, rel=1e-9
    )
    assert abs(info.incumbents[-1][1] - reference.value) <= 1e-5 * reference.value


def test_start_solution_is_the_first_incumbent(cartpole):
    """A feasible, non-optimal start (SCIP's first point of another run) is accepted: with
    SCIP's own heuristics off, its first incumbent has exactly the start's modes, at a cost no
    higher than the start's cost computed by the task (an independent formula); SCIP's
    completion re-optimises the continuous values within the modes. Without the start, the
    same settings give another first point (so the test can fail).

    Catches: a start placed in the wrong columns (row-major order), values dropped, or a
    start SCIP rejects.
    """
    system, task, coef = cartpole
    first, h1 = build(system, task, coef)
    # a quick, non-optimal point: SCIP stopped at its first solution
    solve(first, solver="SCIP", options={"scip_params": {"limits/solutions": 1}})
    start = [np.array(v.value) for v in (h1.u, h1.x, h1.lam, h1.z)]
    start_cost = task.cost(start[1], start[0])
    options = {
        "scip_heuristics": "off",  # all but the one that completes a start
        "scip_params": {"limits/nodes": 1, "heuristics/completesol/freq": 0},
    }

    second, h2 = build(system, task, coef)
    for var, value in zip((h2.u, h2.x, h2.lam, h2.z), start, strict=True):
        var.value = value
    info = solve(second, solver="SCIP", warm=True, options=options)
    assert info.start_accepted is True
    assert np.array_equal(h2.z.value, start[3])  # still the best point at one node
    assert info.incumbents[0][1] <= start_cost * (1 + 1e-9)
    assert info.incumbents[-1][1] == pytest.approx(task.cost(h2.x.value, h2.u.value), rel=1e-5)

    third, h3 = build(system, task, coef)
    cold = solve(third, solver="SCIP", options=options)
    assert cold.start_accepted is None
    assert not (cold.has_point and np.array_equal(h3.z.value, start[3]))


class _FakeModel:
    """What `scip_status` reads of a SCIP model, with the values of a concurrent solve
    measured on the cartpole (status "gaplimit", a stale dual bound 1.4e-3 below)."""

    def __init__(self, status: str, primal: float, dual: float):
        self.status, self.primal, self.dual = status, primal, dual

    def getStatus(self):
        return self.status

    def getNNodes(self):
        return 1

    def getNSols(self):
        return 1

    def getPrimalbound(self):
        return self.primal

    def getDualbound(self):
        return self.dual


def test_concurrent_status_is_optimal_only_where_the_bound_proves_the_gap():
    """After `solveConcurrent` SCIP says "gaplimit" while the bound it gives back is stale
    (gap 1.4e-3 > mip_gap 1e-4): the status is then "gap_unverified"; with a bound that
    proves the gap it stays "optimal", and a one-thread solve keeps SCIP's status.

    Catches: the stale bound reported as a proof (status "optimal" with gap > mip_gap).
    """
    from sdlcs_jax.planners.miqp._solvers import UNVERIFIED, relative_gap, scip_status

    stale = _FakeModel("gaplimit", 0.9038600580350398, 0.9026024472836625)
    status, gap, _, _, dual = scip_status(stale, 1e-4, concurrent=True)
    assert status == UNVERIFIED and gap == relative_gap(0.9038600580350398, dual) > 1e-4
    fresh = _FakeModel("gaplimit", 0.9038600580350398, 0.9038580430918586)
    assert scip_status(fresh, 1e-4, concurrent=True)[0] == "optimal"
    assert scip_status(stale, 1e-4, concurrent=False)[0] == "optimal"  # one thread: SCIP's
    assert scip_status(_FakeModel("timelimit", 1.0, 0.5), 1e-4, concurrent=True)[0] == (
        "time_limit"
    )


def test_cplex_records_the_gap_it_achieved():
    """CPLEX (Community Edition, through cvxpy) at mip_gap 5 %: the plan's gap is the one
    of its point against CPLEX's best bound (recorded as `dual_bound`), at most 5 %, not the
    5 % asked for; at 1e-4 it proves the stored optimum.

    Catches: the requested mip_gap recorded as the gap (no bound behind it).
    """
    from sdlcs_jax import load_plan
    from sdlcs_jax.planners import plan_miqpcc
    from sdlcs_jax.planners.miqp import relative_gap

    system, task = systems.get("cartpole_softwalls", delta=0.5)
    optimum = load_plan("verify/plans/cartpole_softwalls_miqpcc_d0.5.json").objective
    plan = plan_miqpcc(system, task, solver="CPLEX", time_limit=60, mip_gap=0.05)
    bound = plan.settings["dual_bound"]
    assert bound is not None and bound <= plan.objective * (1 + 1e-9)
    assert bound <= optimum * (1 + 1e-7)  # a valid bound on the proven optimum
    assert plan.gap == relative_gap(plan.objective, max(min(bound, plan.objective), 0.0))
    assert plan.gap <= 0.05 and plan.gap != 0.05
    exact = plan_miqpcc(system, task, solver="CPLEX", time_limit=60, mip_gap=1e-4)
    assert exact.status == "optimal" and exact.gap <= 1e-4
    assert abs(exact.objective - optimum) <= 1e-6 * optimum


def test_cplex_bound_keeps_the_objectives_constant():
    """CPLEX's best bound is in the problem's terms, the objective's constant included
    (cvxpy takes it out before CPLEX sees the problem). Catches: the constant dropped (found
    in review: min (x-3.2)^2 + 5 + y^2 over integer x gave the bound 0.54 for the value
    5.54), which would make every gap of a problem with a constant wrong."""
    x = cp.Variable(integer=True)
    y = cp.Variable(2)
    problem = cp.Problem(cp.Minimize(cp.square(x - 3.2) + 5 + cp.sum_squares(y)), [x <= 10])
    info = solve(problem, solver="CPLEX", mip_gap=1e-6)
    assert problem.value == pytest.approx(5.04, abs=1e-6)
    assert info.gap <= 1e-5, info


def test_no_dual_bound_reads_as_none_not_1e20():
    """SCIP's -1e20 (no bound yet: a solve interrupted, or stopped at a solution limit,
    before its root relaxation) is no bound: the gap is inf, not |p + 1e20| / |p| ~ 1e20.

    Catches: SCIP's sentinel taken as a number (gap 3.3e20 here).
    """
    from sdlcs_jax.planners.miqp._solvers import scip_status

    status, gap, _, primal, dual = scip_status(_FakeModel("userinterrupt", 0.3, -1e20), 1e-4)
    assert status == "interrupted" and gap == float("inf") and dual == -float("inf")
    assert primal == 0.3


def test_a_stage_stopped_before_its_bound_gives_no_gap(tmp_path):
    """A real SCIP stage that ends at its first solution (`limits/solutions` 1: the start,
    accepted before the root relaxation, the same state as an interrupt there) has no bound:
    its gap is None in the stages. Where it is the only stage (the erm point is the start:
    no first solve), the plan's gap is inf and its dual bound None, and the plan file holds
    them (gap null). After a first solve that has a bound, that bound is carried over
    (`_carry`): the plan's gap is the returned point's against it, finite, and
    `dual_bound_stage` names the first stage.

    Catches: the plan gap near 1e20 of an unbounded stage (1.6e20 before the repair), a
    -1e20 recorded as the dual bound; the first stage's bound dropped (gap inf).
    """
    from sdlcs_jax import load_plan, save_plan
    from sdlcs_jax.planners import plan_miqpcc
    from sdlcs_jax.planners.miqp._solvers import relative_gap

    system, task = systems.get("sliding_box", delta=0.5, horizon=3)
    params = {"limits/solutions": 1}
    alone = plan_miqpcc(system, task, scip_params=params, first_point="erm")
    (stage,) = alone.settings["stages"]
    assert stage["warm"] and stage["status"] == "sollimit" and stage["gap"] is None
    assert alone.gap == float("inf") and alone.settings["dual_bound"] is None
    save_plan(alone, tmp_path / "p.json")
    assert load_plan(tmp_path / "p.json").gap == float("inf")

    plan = plan_miqpcc(system, task, scip_params=params)
    first, second = plan.settings["stages"]
    assert second["warm"] and second["status"] == "sollimit" and second["gap"] is None
    assert first["gap"] is not None and 0 <= first["gap"] <= 1 + 1e-6  # bound ~ 0
    bound = plan.settings["dual_bound"]
    assert bound is not None and plan.settings["dual_bound_stage"] == 0
    assert plan.gap == relative_gap(plan.objective, max(min(bound, plan.objective), 0.0))
    assert plan.gap <= 1 + 1e-6 and plan.status == "sollimit"


def test_optimal_only_where_the_returned_points_gap_proves_mip_gap(monkeypatch):
    """The polish can return a point that costs a little more than SCIP's own (leaking)
    incumbent, so the returned point's gap against SCIP's bound can exceed `mip_gap` while
    SCIP says "optimal" (1.02-1.05e-4 on two box proofs): the status is then
    "gap_unverified". Here the polished cost is raised by 1e-3 (relative): gap about 1e-3
    and "gap_unverified"; the same solve unpatched is "optimal" with gap <= mip_gap.

    Catches: SCIP's "optimal" passed on for a point its bound does not prove.
    """
    import dataclasses

    from sdlcs_jax.planners import plan_miqpcc
    from sdlcs_jax.planners.miqp import _strategy
    from sdlcs_jax.planners.miqp._solvers import UNVERIFIED, relative_gap

    system, task = systems.get("sliding_box", delta=0.5, horizon=3)
    honest = plan_miqpcc(system, task, warm_start=False)
    assert honest.status == "optimal" and honest.gap <= 1e-4
    real = _strategy.polish

    def costlier(*args, **kwargs):
        point = real(*args, **kwargs)
        if point is None:
            return None
        return dataclasses.replace(point, objective=point.objective * 1.001)

    monkeypatch.setattr(_strategy, "polish", costlier)
    plan = plan_miqpcc(system, task, warm_start=False)
    bound = plan.settings["dual_bound"]
    assert plan.status == UNVERIFIED and plan.settings["stages"][-1]["status"] == "optimal"
    assert plan.gap == pytest.approx(relative_gap(plan.objective, bound), rel=1e-12)
    assert 9e-4 < plan.gap < 1.1e-3


@contextlib.contextmanager
def sigint_at_first_incumbent():
    """A `progress` callback that sends this process SIGINT at SCIP's first incumbent, with a
    Python handler standing by so that a stray SIGINT cannot end the test session; yields
    `(progress, sent, stray)`: the times sent, and the SIGINTs Python saw."""
    import os
    import signal

    sent: list = []
    stray: list = []

    def progress(p) -> None:
        if not sent and np.isfinite(p.incumbent):
            sent.append(p.elapsed)
            os.kill(os.getpid(), signal.SIGINT)

    old = signal.signal(signal.SIGINT, lambda *_: stray.append(1))
    try:
        yield progress, sent, stray
    finally:
        signal.signal(signal.SIGINT, old)


def test_an_interrupted_first_solve_ends_the_solve():
    """SIGINT during the first (warm-start) solve: SCIP takes it itself ("interrupted") and
    Python never sees it, so the planner must stop there: one stage, the plan's status
    "interrupted", its point the first solve's (polished, checked). The SIGINT is sent from
    the progress callback at SCIP's first incumbent, inside a 20 s first solve; a Python
    handler stands by so that a stray SIGINT cannot end the test session.

    Catches: the second solve started after the interrupt (found: Ctrl-C in the first
    0.25 s was swallowed and the 60 s second solve ran on).
    """
    from sdlcs_jax.planners import plan_miqpcc

    system, task = systems.get("sliding_box", delta=0.5)
    with sigint_at_first_incumbent() as (progress, sent, stray):
        plan = plan_miqpcc(system, task, time_limit=40, warm_start_time=20, progress=progress)
    assert sent and not stray
    (stage,) = plan.settings["stages"]
    assert stage["status"] == "interrupted" and plan.status == "interrupted"
    assert stage["time"] < 20


@pytest.mark.parametrize("loop", [{"sigma_x": "modes"}, {"feedback": "lqr"}])
def test_an_interrupted_solve_ends_a_fixed_point(loop, monkeypatch):
    """The same SIGINT (SCIP's "interrupted", Python never sees it) inside the first solve of
    `sigma_x="modes"` / `feedback="lqr"`: `KeyboardInterrupt`, and no second SCIP solve
    starts (one `solve_miqp` call in all).

    Catches: the fixed point's loop not looking at the status and re-planning after a Ctrl-C
    (review #2: `sigma_x_solve_times` showed more solves after the SIGINT).
    """
    from sdlcs_jax.planners import plan_miqpcc
    from sdlcs_jax.planners.miqp import _replan

    system, task = systems.get("sliding_box", delta=0.5)
    calls = []
    real = _replan.solve_miqp

    def counted(*args, **kwargs):
        calls.append(kwargs.get("Sigma_x") is None)
        return real(*args, **kwargs)

    monkeypatch.setattr(_replan, "solve_miqp", counted)
    with sigint_at_first_incumbent() as (progress, sent, stray):
        with pytest.raises(KeyboardInterrupt, match="interrupted"):
            plan_miqpcc(system, task, time_limit=40, warm_start_time=20, progress=progress, **loop)
    assert sent and not stray
    assert calls == [True]  # the paper's first plan only: no re-plan after the interrupt
