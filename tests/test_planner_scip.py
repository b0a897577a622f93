"""The SCIP adapter on cvxpy's public problem data (planners/miqp/_scip.py): the model it
makes solves to cvxpy's own SCIP optimum, and a start solution is SCIP's first incumbent."""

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
