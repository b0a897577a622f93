"""`branching="state_first"`: SCIP branches first on the modes of the channels whose gap
depends on the state (planners/miqp/_strategy.py `branch_priorities`, `_scip.solve_scip`
`priorities`)."""

import cvxpy as cp
import numpy as np
import pytest

from sdlcs_jax import systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import _strategy
from sdlcs_jax.planners.miqp._scip import solve_scip
from sdlcs_jax.planners.miqp._strategy import branch_priorities


def test_priorities_follow_the_state_dependence_of_each_gap():
    """The references are the models' equations (shared/MODELS.md): the dual manipulators'
    arm gaps y1 = x1 - x3 + ..., y2 = x5 - x1 + ... hold the state, the friction rows y3-y5
    do not; the box's rows never do (D = 0); the cartpole's wall gaps all do.

    Catches: the columns of D read instead of its rows, the priorities inverted.
    """
    dual, task = systems.get("dual_manipulators", delta=0.3)
    assert dual.contact_names[:2] == ("left_contact", "right_contact")
    assert np.array_equal(branch_priorities(dual, task), np.tile([1, 1, 0, 0, 0], (20, 1)))
    box, task = systems.get("sliding_box", delta=0.5)
    assert not branch_priorities(box, task).any()
    cart, task = systems.get("cartpole_softwalls", delta=0.5)
    assert branch_priorities(cart, task).shape == (task.horizon, cart.nc)
    assert branch_priorities(cart, task).all()


def _root_branch(priority) -> int:
    """The index of the binary SCIP branches on at the root of a toy MIP whose relaxation
    has both binaries at 1/2 (min -z0 - z1 + 10 t, 2 z_i <= 1 + t; presolve, heuristics and
    cuts off), with `priority` as the branching priorities."""
    z, t = cp.Variable(2, boolean=True), cp.Variable(nonneg=True)
    problem = cp.Problem(cp.Minimize(-cp.sum(z) + 10 * t), [2 * z <= 1 + t])
    options = {
        "scip_heuristics": "off",
        "scip_params": {
            "presolving/maxrounds": 0,
            "separating/maxroundsroot": 0,
            "limits/nodes": 2,
        },
    }
    run = solve_scip(
        problem, time_limit=10, mip_gap=0.0, options=options, priorities=(z, np.array(priority))
    )
    leaves, children, siblings = run.model.getOpenNodes()
    names = {v.name for node in leaves + children + siblings for v in node.getParentBranchings()[0]}
    data, _, _ = problem.get_problem_data(cp.SCIP)
    col = {int(k): int(v) for k, v in data["param_prob"].var_id_to_col.items()}[z.id]
    (index,) = [i for i in range(2) if f"t_x_{col + i}" in names]
    return index


def test_scip_branches_first_on_the_higher_priority():
    """Catches: the priorities not given to SCIP, or given to the wrong columns (the two
    orders would branch on the same binary)."""
    assert _root_branch([1, 0]) == 0
    assert _root_branch([0, 1]) == 1


def test_the_option_reaches_the_solver_and_keeps_the_optimum(monkeypatch):
    """The dual manipulators at N = 6: the same optimum with and without the order (to
    1e-6), the priorities passed are `branch_priorities`, and the plan records the option
    (only where taken).

    Catches: the option not passed on (no priorities), a priority that fixes or bounds a
    mode (another optimum), the record missing or written for the default.
    """
    system, task = systems.get("dual_manipulators", delta=0.3, horizon=6)
    default = plan_miqpcc(system, task, first_point="erm")
    real, seen = _strategy.solve, []

    def spy(problem, **kwargs):
        seen.append(kwargs["priorities"])
        return real(problem, **kwargs)

    monkeypatch.setattr(_strategy, "solve", spy)
    plan = plan_miqpcc(system, task, first_point="erm", branching="state_first")
    assert default.status == plan.status == "optimal"
    assert plan.objective == pytest.approx(default.objective, rel=1e-6)
    assert seen and all(p is not None for p in seen)
    assert all(np.array_equal(p[1], branch_priorities(system, task)) for p in seen)
    assert plan.settings["branching"] == "state_first" and "branching" not in default.settings


def test_branching_is_checked():
    with pytest.raises(ValueError, match="branching"):
        plan_miqpcc(*systems.get("sliding_box", delta=0.5, horizon=3), branching="early")


def test_state_first_is_refused_with_another_solver():
    """`branching="state_first"` sets SCIP's branching priorities: with another solver it is
    refused when the settings are made (naming the field and "SCIP only"), in any case of
    the solver's name, and SCIP (any case) takes it.

    Catches: the option accepted with CPLEX and silently not applied (review).
    """
    from sdlcs_jax.planners import MIQPSettings

    for solver in ("CPLEX", "gurobi"):
        with pytest.raises(ValueError, match=r"branching: 'state_first' is SCIP only"):
            MIQPSettings(branching="state_first", solver=solver)
        assert MIQPSettings(solver=solver).branching == "scip"
    for solver in ("SCIP", "scip"):
        assert MIQPSettings(branching="state_first", solver=solver).branching == "state_first"


def test_scip_only_settings_take_the_solver_in_any_case():
    """`threads` and `race` are SCIP only, as `state_first` is: SCIP named in any case takes
    them (the planner itself upper-cases the name), another solver is refused.

    Catches: the exact comparison `solver != "SCIP"`, which refused `solver="scip"`.
    """
    from sdlcs_jax.planners import MIQPSettings

    assert MIQPSettings(threads=2, solver="scip").threads == 2
    assert MIQPSettings(race=("erm", "nominal"), solver="scip").race == ("erm", "nominal")
    with pytest.raises(ValueError, match="threads: SCIP's concurrent solve only"):
        MIQPSettings(threads=2, solver="cplex")
    with pytest.raises(ValueError, match="race: SCIP runs"):
        MIQPSettings(race=("erm", "nominal"), solver="CPLEX")
