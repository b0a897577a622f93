"""The per-step hull of the contact modes and the mode counts (planners/miqp/_hull.py):
valid against a brute-force enumeration of every mode sequence of a short box, a lower bound
below every stored plan and far above the big-M relaxation's on the paper's box, the same
optimum with and without the options."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from sdlcs_jax import load_plan, systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import coefficients, tighten, with_cost_cutoff
from sdlcs_jax.planners.miqp._first_point import ModeQP
from sdlcs_jax.planners.miqp._hull import (
    auto_formulation,
    count_bounds,
    relaxation,
    relaxation_bound,
    step_modes,
)
from sdlcs_jax.planners.miqp._precheck import precheck

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"


def _constants(system, task, cutoff=None):
    coef = coefficients(system, task)
    coef = coef.replace(forced=precheck(system, task, coef=coef).forced)
    coef, _ = tighten(system, task, coef)
    if cutoff is not None:
        coef, _ = tighten(system, task, with_cost_cutoff(coef, task, cutoff))
    return coef


@pytest.fixture(scope="module")
def short_box():
    """The sliding box at N = 3 (Delta = 0.5) and the QP cost of every one of its
    2^(3 * 3) = 512 mode sequences (inf where infeasible): the independent reference."""
    system, task = systems.get("sliding_box", delta=0.5, horizon=3)
    coef = _constants(system, task)
    qp = ModeQP(system, task, coef)
    N, nc = task.horizon, system.nc
    costs = {}
    for bits in itertools.product((False, True), repeat=N * nc):
        z = np.array(bits).reshape(N, nc)
        costs[bits] = qp.cost(z)
    best = min(costs.values())
    assert np.isfinite(best)
    return system, task, coef, costs, best


def test_step_modes_keep_every_feasible_mode(short_box):
    """Every mode a feasible sequence takes at a step is kept at that step, and the LP drops
    some (4 of the box's 8 per step are impossible: e.g. no friction and no slack).

    Catches: a mode dropped from an LP that was feasible, a step index off by one.
    """
    system, task, coef, costs, _ = short_box
    found = step_modes(system, task, coef)
    N, nc = task.horizon, system.nc
    for bits, cost in costs.items():
        if np.isfinite(cost):
            z = np.array(bits).reshape(N, nc)
            for k in range(N):
                assert any(np.array_equal(z[k], m) for m in found.modes[k]), (k, z[k])
    assert all(m.shape[0] < 2**nc for m in found.modes)


def test_hull_at_fixed_modes_is_the_qp(short_box):
    """With z fixed to a feasible sequence, the hull relaxation's optimum is that sequence's
    QP cost (to 1e-6): the extension of a point to the copies costs what the point costs.

    Catches: a perspective with the wrong factor of R, a band of the wrong mode in a copy, a
    copy's input or force not summed into the step's.
    """
    import cvxpy as cp

    system, task, coef, costs, best = short_box
    modes = step_modes(system, task, coef)
    N, nc = task.horizon, system.nc
    feasible = sorted((c, b) for b, c in costs.items() if np.isfinite(c))
    for cost, bits in feasible[:3] + feasible[-2:]:
        hull_cost, rows, z = relaxation(system, task, coef, modes)
        fixed = np.array(bits, dtype=np.float64).reshape(N, nc)
        problem = cp.Problem(cp.Minimize(hull_cost), [*rows, z == fixed])
        problem.solve(solver="CLARABEL")
        assert problem.value == pytest.approx(cost, rel=1e-6, abs=1e-9), bits


def test_relaxation_bound_is_a_lower_bound(short_box):
    """The hull relaxation's optimum is at most the enumerated optimum and within 1 % of it.

    Catches: a row that cuts off the optimum (bound above it), a perspective left out
    (the bound of the big-M relaxation, 0 on the box).
    """
    system, task, coef, _, best = short_box
    bound = relaxation_bound(system, task, coef, step_modes(system, task, coef))
    assert bound is not None
    assert 0.99 * best <= bound <= best * (1 + 1e-7)


def test_count_bounds_keep_every_cheap_sequence(short_box):
    """Every mode sequence that costs at most the cutoff (5 % above the optimum) has each
    channel's contact count within the bounds, and the bounds are not all trivial.

    Catches: the walk stopping one count early (an off-by-one), a bound from an LP that
    is not above the cutoff, a count of the wrong channel.
    """
    system, task, coef, costs, best = short_box
    cutoff = 1.05 * best
    lo, hi, solves = count_bounds(system, task, coef, step_modes(system, task, coef), cutoff)
    N, nc = task.horizon, system.nc
    cheap = [np.array(b).reshape(N, nc) for b, c in costs.items() if c <= cutoff]
    assert cheap and solves > 1
    for z in cheap:
        n = z.sum(axis=0)
        assert np.all(lo <= n) and np.all(n <= hi), (n, lo, hi)
    assert np.any(lo > 0) or np.any(hi < N)


def test_count_bounds_below_the_relaxation_are_trivial(short_box):
    """A cutoff a little below the optimum (an incumbent costed to a looser tolerance, e.g.
    unpolished) gives the trivial bounds (0, N), never an empty interval: SCIP would call
    the feasible MIQP infeasible. At the optimum itself the bounds hold the optimal
    sequence's counts.

    Catches: returning the walked bounds with lo > hi (found in review: cutoff (1-1e-5)
    times the optimum gave lo [3,3,1] > hi [2,2,0] at N = 3).
    """
    system, task, coef, costs, best = short_box
    modes = step_modes(system, task, coef)
    N, nc = task.horizon, system.nc
    for cutoff in ((1 - 1e-5) * best, 0.5 * best):
        lo, hi, _ = count_bounds(system, task, coef, modes, cutoff)
        assert np.all(lo <= hi), (cutoff, lo, hi)
    lo, hi, _ = count_bounds(system, task, coef, modes, 0.5 * best)
    assert np.all(lo == 0) and np.all(hi == N)
    lo, hi, _ = count_bounds(system, task, coef, modes, best)
    optimal = [np.array(b).reshape(N, nc) for b, c in costs.items() if c <= best * (1 + 1e-9)]
    for z in optimal:
        assert np.all(lo <= z.sum(axis=0)) and np.all(z.sum(axis=0) <= hi)


@pytest.mark.parametrize(
    "options",
    [
        dict(formulation="hull"),
        dict(formulation="hull", mode_counts=True),
        dict(formulation="auto", mode_counts="auto", first_point="erm"),
        {},
    ],
)
def test_same_optimum_as_enumeration(short_box, options, monkeypatch):
    """SCIP with the hull (and the counts, and "auto", which takes both on the box) proves
    the enumerated optimum (to 1e-6), and the plan records the options (the default plan
    records neither) and, for "auto", what it took. The "auto" case starts from the "erm"
    point, so that its second solve has a cost cutoff and the count bounds are computed
    and given to SCIP (with SCIP's own first point N = 3 is proven in the first solve,
    before any count bound).

    Catches: anything that cuts off the optimum or leaves its cost changed (count bounds
    included); "auto" taking the big-M rows on the box (D = 0), or not recording it.
    """
    from sdlcs_jax.planners.miqp import _strategy

    system, task, _, _, best = short_box
    real, calls = _strategy.count_bounds, []

    def spy(*args, **kwargs):
        calls.append(real(*args, **kwargs))
        return calls[-1]

    monkeypatch.setattr(_strategy, "count_bounds", spy)
    plan = plan_miqpcc(system, task, time_limit=60, **options)
    assert bool(calls) == ("first_point" in options)
    for lo, hi, _ in calls:  # bounds that bite: SCIP solved with a count restricted
        assert np.any(lo > 0) or np.any(hi < task.horizon)
    assert plan.status == "optimal"
    assert plan.objective == pytest.approx(best, rel=1e-6)
    assert plan.settings.get("formulation") == options.get("formulation")
    assert plan.settings.get("mode_counts") == options.get("mode_counts")
    auto = options.get("formulation") == "auto"
    assert plan.settings.get("formulation_taken") == ("hull" if auto else None)
    assert plan.settings.get("mode_counts_taken") == (True if auto else None)


class _Structure:
    """What `auto_formulation` reads of a system: its nominal D."""

    def __init__(self, D):
        self.nominal = self
        self.D = np.asarray(D, dtype=np.float64)

    def as_dict(self):
        return {"D": self.D}


def test_auto_formulation_rule():
    """ "auto" takes the hull and the counts exactly where D = 0: the sliding box, not the
    cartpole or the dual manipulators (their contact rows hold the states); one nonzero
    entry of D is enough for the big-M rows. Explicit choices pass through as given.

    Catches: a rule by system name, on the states of the cost or of E (the box has E != 0),
    "auto" counts taken without the hull, an explicit True/False overridden.
    """
    taken = {
        name: auto_formulation(systems.get(name)[0], "auto", "auto")
        for name in ("sliding_box", "cartpole_softwalls", "dual_manipulators")
    }
    assert taken == {
        "sliding_box": ("hull", True),
        "cartpole_softwalls": ("big_m", False),
        "dual_manipulators": ("big_m", False),
    }
    D = np.zeros((3, 4))
    assert auto_formulation(_Structure(D), "auto", "auto") == ("hull", True)
    D[2, 1] = 1e-3
    assert auto_formulation(_Structure(D), "auto", "auto") == ("big_m", False)
    assert auto_formulation(_Structure(D), "auto", True) == ("big_m", True)
    assert auto_formulation(_Structure(np.zeros((3, 4))), "auto", False) == ("hull", False)
    box = systems.get("sliding_box")[0]
    assert auto_formulation(box, "big_m", "auto") == ("big_m", False)
    assert auto_formulation(box, "hull", False) == ("hull", False)


def test_paper_box_root_bound():
    """The paper's box (N = 20, Delta = 0.5): the hull relaxation is within 0.2 % of the best
    stored plan's cost and below it, and at that cost the count of the sliding channel is
    pinned to one or two values (the big-M relaxation's bound is 0: friction as an actuator).

    Catches: the perspective left out, a bound above a known feasible point's cost.
    """
    system, task = systems.get("sliding_box", delta=0.5)
    stored = load_plan(PLANS / "sliding_box_miqpcc_d0.5.json").objective
    coef = _constants(system, task, cutoff=stored)
    modes = step_modes(system, task, coef)
    bound = relaxation_bound(system, task, coef, modes)
    assert bound is not None and 0.998 * stored <= bound <= stored
    lo, hi, _ = count_bounds(system, task, coef, modes, stored)
    assert np.min(hi - lo) <= 1


def test_cartpole_same_optimum_with_state_copies():
    """The paper's cartpole (D and Q nonzero: the states are copied per mode too): the same
    proven optimum with the hull and the counts as without (to 1e-6).

    Catches: a state copy not summed into the step's state, the state cost left out.
    """
    system, task = systems.get("cartpole_softwalls", delta=0.1)
    plain = plan_miqpcc(system, task, time_limit=60)
    hull = plan_miqpcc(system, task, time_limit=60, formulation="hull", mode_counts=True)
    assert plain.status == hull.status == "optimal"
    assert hull.objective == pytest.approx(plain.objective, rel=1e-6)
    # "auto" takes the paper's big-M rows here (D != 0) and no counts: the very same solve
    # (same modes, same SCIP node count; counts would turn SCIP's presolve off)
    auto = plan_miqpcc(system, task, time_limit=60, formulation="auto", mode_counts="auto")
    assert auto.settings["formulation_taken"] == "big_m"
    assert auto.settings["mode_counts_taken"] is False
    assert auto.status == "optimal" and auto.objective == pytest.approx(plain.objective, 1e-9)
    assert np.array_equal(auto.z, plain.z)
    assert auto.settings["nodes"] == plain.settings["nodes"]


def test_formulation_is_checked():
    system, task = systems.get("sliding_box", delta=0.5, horizon=3)
    with pytest.raises(ValueError, match="formulation: expected one of"):
        plan_miqpcc(system, task, formulation="convex")
    with pytest.raises(ValueError, match="mode_counts: expected one of"):
        plan_miqpcc(system, task, mode_counts="yes")
    with pytest.raises(TypeError, match="mode_counts: expected one of"):
        plan_miqpcc(system, task, mode_counts=1)
