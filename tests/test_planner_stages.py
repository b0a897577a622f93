"""What one MIQP solve carries over its solver stages (planners/miqp/_carry.py): the plan's
gap and status use the best dual bound of all stages, and every progress call carries the
best incumbent and bound known so far, in the planner's clock."""

import dataclasses
import math

import pytest

from sdlcs_jax import systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import Progress, _strategy
from sdlcs_jax.planners.miqp._solvers import relative_gap


@pytest.fixture(scope="module")
def box3():
    return systems.get("sliding_box", delta=0.5, horizon=3)


@pytest.mark.parametrize("weak", [1, 0])
def test_the_plan_gap_uses_the_best_bound_of_all_stages(box3, monkeypatch, weak):
    """A stand-in for the solver: the real SCIP solve of each stage (both prove the optimum:
    the first has 30 s), reported as stopped at the time limit, with stage `weak`'s dual
    bound cut to half. The other stage's bound is valid for the same MIQP, so the plan's gap
    is the returned point's against it (<= mip_gap) and its status "optimal".

    Catches (weak=1): the last stage's bound only (gap ~0.5, "time_limit"); (weak=0): the
    first stage's only, or the smaller of the two; either: a carried bound that proves the
    gap left as "time_limit".
    """
    system, task = box3
    real = _strategy.solve
    infos = []

    def stand_in(problem, **kwargs):
        info = real(problem, **kwargs)
        assert info.status == "optimal" and info.dual_bound is not None and info.dual_bound > 0
        out = dataclasses.replace(info, status="time_limit")
        if len(infos) == weak:
            out = dataclasses.replace(out, dual_bound=0.5 * info.dual_bound)
        infos.append(info)
        return out

    monkeypatch.setattr(_strategy, "solve", stand_in)
    plan = plan_miqpcc(system, task, warm_start_time=30)
    assert len(infos) == 2 and [s["status"] for s in plan.settings["stages"]] == ["time_limit"] * 2
    best = infos[1 - weak].dual_bound
    assert plan.settings["dual_bound"] == best
    assert plan.gap == relative_gap(plan.objective, min(best, plan.objective)) <= 1e-4
    assert plan.status == "optimal"
    assert plan.settings.get("dual_bound_stage") == (0 if weak == 1 else None)


def test_a_weaker_bound_that_does_not_prove_the_gap_keeps_the_stop(box3, monkeypatch):
    """Both stages' bounds cut (to 0.5 and 0.9 of the real): the best, 0.9, does not prove
    `mip_gap`, so the status stays the stage's "time_limit", the gap is against 0.9.

    Catches: "optimal" from a carried bound that does not prove the gap.
    """
    system, task = box3
    real = _strategy.solve
    infos = []

    def stand_in(problem, **kwargs):
        info = real(problem, **kwargs)
        cut = (0.5, 0.9)[len(infos)] * info.dual_bound
        infos.append(info)
        return dataclasses.replace(info, status="time_limit", dual_bound=cut)

    monkeypatch.setattr(_strategy, "solve", stand_in)
    plan = plan_miqpcc(system, task, warm_start_time=30)
    best = 0.9 * infos[1].dual_bound
    assert plan.status == "time_limit" and plan.settings["dual_bound"] == best
    assert plan.gap == pytest.approx(relative_gap(plan.objective, best), rel=1e-12)
    assert plan.gap > 0.09


def test_progress_carries_the_incumbent_known_before_scip_has_one(box3, monkeypatch):
    """A stand-in for the solver that first reports SCIP's state before it takes the start
    (no incumbent, no bound, then a bound of 0) and then solves for real. With the erm point
    known, every progress call carries an incumbent (the first point's cost or better), the
    bound never falls and the seconds never go back.

    Catches: SCIP's own state passed on (calls without an incumbent although the erm point
    is known; the bound back to -inf), the per-stage clock.
    """
    system, task = box3
    real = _strategy.solve

    def stand_in(problem, **kwargs):
        report = kwargs["progress"]
        assert report is not None
        report(Progress(0.0, math.inf, -math.inf, math.inf))
        report(Progress(0.0, math.inf, 0.0, math.inf))
        return real(problem, **kwargs)

    monkeypatch.setattr(_strategy, "solve", stand_in)
    calls: list[Progress] = []
    plan = plan_miqpcc(system, task, first_point="erm", progress=calls.append)
    seed_cost = plan.settings["first_point_record"]["seed_cost"]
    assert len(calls) >= 3 and calls[0].incumbent == seed_cost
    assert all(c.has_incumbent and math.isfinite(c.incumbent) for c in calls), calls
    _assert_monotone(calls)
    assert calls[0].incumbent >= plan.objective * (1 - 1e-6)
    assert calls[-1].incumbent <= plan.objective * (1 + 1e-6)


def test_progress_carries_a_given_plans_cost(box3, monkeypatch):
    """A plan given as the warm start is a known incumbent: with the same stand-in (SCIP's
    state before it takes the start first), every call carries its cost or better.

    Catches: the given plan's cost not carried (the first calls without an incumbent).
    """
    system, task = box3
    given = plan_miqpcc(system, task)
    real = _strategy.solve

    def stand_in(problem, **kwargs):
        kwargs["progress"](Progress(0.0, math.inf, -math.inf, math.inf))
        return real(problem, **kwargs)

    monkeypatch.setattr(_strategy, "solve", stand_in)
    calls: list[Progress] = []
    plan = plan_miqpcc(system, task, warm_start=given, progress=calls.append)
    assert plan.settings["warm_start_used"] and calls
    assert all(c.has_incumbent for c in calls)
    assert calls[0].incumbent <= given.objective * (1 + 1e-9)
    _assert_monotone(calls)


def test_progress_of_a_real_solve_says_when_there_is_no_incumbent_yet():
    """The sliding box (N = 6) with SCIP's own first point, two real stages: the calls
    before SCIP's first point say so (`has_incumbent` False, inf), every call after has one;
    the incumbent never rises, the bound never falls over both stages (the second stage's
    own bound starts again from -inf: its first call comes at the start, before its root
    relaxation), the gap is the reported pair's, the seconds never go back.

    Catches: the second stage's own bound passed on (it falls), its clock (it goes back),
    an incumbent invented before SCIP's first point.
    """
    system, task = systems.get("sliding_box", delta=0.5, horizon=6)
    calls: list[Progress] = []
    plan = plan_miqpcc(system, task, progress=calls.append, time_limit=60)
    assert len(plan.settings["stages"]) == 2 and plan.status == "optimal"
    known = [c.has_incumbent for c in calls]
    assert known[0] is False and any(known)
    first = known.index(True)
    assert all(known[first:]) and not any(known[:first])
    assert all(c.incumbent == math.inf for c in calls[:first])
    _assert_monotone(calls)
    for c in calls[first:]:
        assert c.gap == relative_gap(c.incumbent, c.bound)


def _assert_monotone(calls: list[Progress]) -> None:
    for a, b in zip(calls, calls[1:], strict=False):
        assert b.elapsed >= a.elapsed and b.bound >= a.bound and b.incumbent <= a.incumbent
