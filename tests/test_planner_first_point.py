"""`first_point="erm"` (planners/miqp/_first_point.py): a feasible first point from the ERM
NLP's modes, the mode QP and a local search; the planner's optimum does not change."""

import numpy as np
import pytest

from sdlcs_jax import load_plan, systems
from sdlcs_jax.planners import MIQPSettings, plan_miqpcc
from sdlcs_jax.planners.miqp import coefficients, constraint_violation, tighten
from sdlcs_jax.planners.miqp._first_point import ModeQP, first_point, local_search
from sdlcs_jax.planners.miqp._precheck import precheck

STORED = "verify/plans/cartpole_softwalls_miqpcc_d0.5.json"  # proven optimal (gap <= 1e-5)


@pytest.fixture(scope="module")
def cartpole():
    system, task = systems.get("cartpole_softwalls", delta=0.5)
    coef = coefficients(system, task)
    coef = coef.replace(forced=precheck(system, task, coef=coef).forced)
    coef, _ = tighten(system, task, coef)
    return system, task, coef


def test_first_point_is_feasible_and_near_the_optimum(cartpole):
    """The point meets every MIQPCC constraint (measured independently of the QP that made
    it), keeps the forced modes, costs what the task's cost formula says, and lies between
    the proven optimum (stored plan) and 1 % above it.

    Catches: forced modes ignored, a point from the wrong modes (its z and its QP disagree),
    a local search that accepts worse flips.
    """
    system, task, coef = cartpole
    point, record = first_point(system, task, coef, budget=2.0)
    assert point is not None and record["beta"] in (1e4, 1e3)
    viol = constraint_violation(system, task, coef, point.u, point.x, point.lam, point.z)
    assert max(viol.values()) <= 1e-6, viol
    assert point.objective == pytest.approx(task.cost(point.x, point.u), rel=1e-7)
    optimum = load_plan(STORED).objective
    assert optimum * (1 - 1e-5) <= point.objective <= optimum * 1.01
    assert point.objective <= record["seed_cost"] * (1 + 1e-12)


def test_local_search_repairs_flipped_modes(cartpole):
    """From the optimal modes with flips (one or two) that stay feasible but cost more, the search
    returns to the optimum's cost (the mode QP of the stored plan's modes is the reference).

    Catches: a search that stops after the first pass without improving, or flips forced
    modes (the QP of a forced mode's flip is infeasible here, hence inf).
    """
    system, task, coef = cartpole
    qp = ModeQP(system, task, coef)
    best = np.asarray(load_plan(STORED).z)
    optimum = qp.cost(best)
    start, cost = best.copy(), optimum
    for k, i in np.argwhere(coef.forced < 0):
        trial = start.copy()
        trial[k, i] = not trial[k, i]
        c = qp.cost(trial)
        if np.isfinite(c) and c > cost * 1.001:
            start, cost = trial, c
            if np.count_nonzero(start != best) == 2:
                break
    assert np.count_nonzero(start != best) >= 1 and cost > optimum * 1.001
    modes, found = local_search(qp, coef, start, cost, deadline=np.inf)
    assert found == pytest.approx(optimum, rel=1e-6)
    assert np.all((coef.forced < 0) | (modes == (coef.forced == 1)))


def test_plan_with_first_point_erm_finds_the_same_optimum():
    """Catches: the option changing the optimum, or its record missing from the plan."""
    system, task = systems.get("cartpole_softwalls", delta=0.5)
    plan = plan_miqpcc(system, task, time_limit=60, first_point="erm")
    assert plan.status == "optimal"
    assert abs(plan.objective - load_plan(STORED).objective) <= 1e-6 * plan.objective
    assert plan.settings["first_point"] == "erm"
    assert plan.settings["first_point_record"]["seed_cost"] >= plan.objective * (1 - 1e-9)


def test_first_point_option_is_checked():
    with pytest.raises(ValueError, match=r"first_point: expected one of \('solver', 'erm'\)"):
        MIQPSettings(first_point="relaxation")
    with pytest.raises(ValueError, match="first_point_time: expected a non-negative"):
        MIQPSettings(first_point_time=-1.0)
