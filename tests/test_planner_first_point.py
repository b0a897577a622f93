"""`first_point="erm"` (planners/miqp/_first_point.py): a feasible first point from the ERM
NLP's modes, the mode QP and a local search; the planner's optimum does not change."""

import collections

import numpy as np
import pytest

from sdlcs_jax import load_plan, systems
from sdlcs_jax.planners import MIQPSettings, plan_miqpcc
from sdlcs_jax.planners.miqp import coefficients, constraint_violation, tighten
from sdlcs_jax.planners.miqp._first_point import PRUNE_TOL, ModeQP, first_point, local_search
from sdlcs_jax.planners.miqp._precheck import precheck
from sdlcs_jax.planners.miqp._solvers import UNVERIFIED

STORED = "verify/plans/cartpole_softwalls_miqpcc_d0.5.json"  # proven optimal (gap <= 1e-5)


def tightened(name: str, delta: float):
    """A benchmark's system, task and its pre-checked, tightened MIQP coefficients."""
    system, task = systems.get(name, delta=delta)
    coef = coefficients(system, task)
    coef = coef.replace(forced=precheck(system, task, coef=coef).forced)
    coef, _ = tighten(system, task, coef)
    return system, task, coef


@pytest.fixture(scope="module")
def cartpole():
    return tightened("cartpole_softwalls", 0.5)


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


def test_first_point_solves_the_qp_of_its_modes_once(cartpole, monkeypatch):
    """The QP of the modes returned is solved once (the seed's cost and gradient come from
    one solve, the point of the final modes is the one already solved), and the point is
    the QP's optimum of those modes (an independent, fresh QP re-solves it).

    Catches: the seed's QP solved again for its gradient, the final point re-solved (each
    doubles the count of the returned modes), a cached point of other modes returned.
    """
    system, task, coef = cartpole
    counts: collections.Counter = collections.Counter()
    solve = ModeQP.solve

    def counting(self, modes):
        counts[np.asarray(modes, dtype=bool).tobytes()] += 1
        return solve(self, modes)

    monkeypatch.setattr(ModeQP, "solve", counting)
    point, record = first_point(system, task, coef, budget=2.0)
    monkeypatch.undo()
    assert point is not None and counts[np.asarray(point.z).tobytes()] == 1
    assert record["qps"] == sum(counts.values())
    fresh = ModeQP(system, task, coef).point(point.z)
    assert fresh is not None and fresh.objective == pytest.approx(point.objective, rel=1e-9)
    np.testing.assert_allclose(point.u, fresh.u, rtol=1e-6, atol=1e-8)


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
    modes, found, proven = local_search(qp, coef, start, cost, deadline=np.inf)
    assert proven  # no deadline: it can only end at a single-flip local optimum
    assert not local_search(qp, coef, start, cost, deadline=0.0)[2]  # cut before any flip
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
    with pytest.raises(
        ValueError, match=r"first_point: expected one of \('solver', 'erm', 'nominal'\)"
    ):
        MIQPSettings(first_point="relaxation")
    with pytest.raises(ValueError, match="first_point_time: expected a non-negative"):
        MIQPSettings(first_point_time=-1.0)


BOX = "verify/plans/sliding_box_miqpcc_d0.5.json"  # best known (gap 2 %)


@pytest.fixture(scope="module")
def box():
    return tightened("sliding_box", 0.5)


def test_mode_qp_gradient_bounds_every_flip_and_is_the_derivative(box):
    r"""At the stored box plan's modes, the multipliers' gradient g satisfies the convexity
    bound $J(z + t d) \ge J(z) + t g^\top d$ for every free single flip, at t = 1 (the flip)
    and at t = 1e-3 (fractional z, re-solved by a second, independent QP), and where the
    QP is not degenerate it is the one-sided derivative (finite differences, 1 %).

    Catches: a multiplier term dropped or of the wrong sign (the bound fails: a flip costs
    less than it says), a gradient scaled up (not the derivative any more).
    """
    system, task, coef = box
    z = np.asarray(load_plan(BOX).z)
    cost, grad = ModeQP(system, task, coef).solve(z)
    assert np.isfinite(cost) and grad is not None
    ref, t = ModeQP(system, task, coef), 1e-3
    bounds, steps, flips = [], [], []
    for k, i in np.argwhere(coef.forced < 0):
        d = 1.0 - 2.0 * z[k, i]
        moved = z.astype(np.float64)
        moved[k, i] += t * d
        flipped = z.copy()
        flipped[k, i] = not flipped[k, i]
        bounds.append(grad[k, i] * d)
        steps.append((ref.cost(moved) - cost) / t)
        flips.append(ref.cost(flipped) - cost)
    bounds, steps, flips = map(np.asarray, (bounds, steps, flips))
    assert np.all(flips >= bounds - 1e-7)
    assert np.all(steps >= bounds - 1e-4 * (1 + np.abs(bounds)))
    informative = np.abs(bounds) > 1e-6
    assert np.count_nonzero(bounds < -1e-6) >= 10  # the bound has something to say
    close = np.abs(steps - bounds) <= 1e-2 * np.abs(bounds)
    assert np.count_nonzero(close & informative) >= informative.sum() // 2


@pytest.mark.parametrize("strategy", ["erm", "nominal"])
def test_search_ends_at_a_single_flip_local_optimum(box, strategy):
    """Run to its end, the guided search stops at modes that no single flip of a free mode
    improves (checked by brute force over all 60 flips with a fresh QP), feasible, at or
    below the best known box plan (0.2874; both strategies measured to reach it).

    Catches: a pruning rule that skips improving flips (wrong sign of the bound), a search
    that stops early, flips of forced modes.
    """
    system, task, coef = box
    point, record = first_point(system, task, coef, budget=60.0, strategy=strategy)
    assert point is not None and record["local_optimum"] is True
    assert record["seed"] == ("nominal" if strategy == "nominal" else "erm")
    viol = constraint_violation(system, task, coef, point.u, point.x, point.lam, point.z)
    assert max(viol.values()) <= 1e-6, viol
    assert np.all((coef.forced < 0) | (point.z == (coef.forced == 1)))
    ref = ModeQP(system, task, coef)
    for k, i in np.argwhere(coef.forced < 0):
        flipped = point.z.copy()
        flipped[k, i] = not flipped[k, i]
        assert ref.cost(flipped) >= point.objective * (1 - 2 * PRUNE_TOL)
    assert point.objective <= load_plan(BOX).objective * (1 + 1e-6)
    assert point.objective < record["seed_cost"]


def test_threads_two_gives_the_same_optimum_and_is_recorded():
    """SCIP's concurrent solve (2 threads) proves the cartpole's stored optimum to 1e-6; the
    default record carries no `threads` key (stored plans unchanged).

    Catches: the option not reaching SCIP (no record), a concurrent solve that returns a
    different point, bad values accepted.
    """
    system, task = systems.get("cartpole_softwalls", delta=0.5)
    plan = plan_miqpcc(system, task, time_limit=60, threads=2)
    # the bound read back after a concurrent solve can be stale: then not "optimal"
    assert plan.status in ("optimal", UNVERIFIED) and plan.settings["threads"] == 2
    assert plan.status != "optimal" or plan.gap <= 1e-4
    assert abs(plan.objective - load_plan(STORED).objective) <= 1e-6 * plan.objective
    assert "threads" not in load_plan(STORED).settings
    with pytest.raises(ValueError, match="threads: expected a positive integer"):
        MIQPSettings(threads=0)
    with pytest.raises(TypeError, match="threads: expected a positive integer"):
        MIQPSettings(threads=1.5)
    with pytest.raises(ValueError, match="threads: SCIP's concurrent solve only"):
        MIQPSettings(threads=2, solver="CPLEX")  # would be recorded but never applied
