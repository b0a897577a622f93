r"""The solved point: read from the handles, checked against every constraint, polished, and
retrieved as a `Plan`.

A MIP solver accepts $z$ within its integrality tolerance, so its point can leak through a
big-M row; `check_point` measures every constraint group at the point, `polish` re-solves the
rounded modes' QP for an exactly feasible point, and `retrieve` returns the checked point as
the `Plan`.
"""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import equinox as eqx
import numpy as np

from ..._errors import PlanningError
from ..._lcs import SDLCS
from ..._options import Method
from ..._plan import Plan
from ..._task import Task
from ..._types import Bool, Float
from ._build import Handles, build
from ._coefficients import Coefficients
from ._solvers import SolveInfo

__all__ = [
    "CHECK_TOL",
    "SolvedPoint",
    "check_point",
    "constraint_violation",
    "polish",
    "read_point",
    "retrieve",
]

#: feasibility tolerance of the check on the returned point (SCIP's feastol is 1e-6).
CHECK_TOL = 1e-5


class SolvedPoint(eqx.Module):
    r"""One point of the MIQPCC: the decisions, the modes and the cost.

    Arguments:
        u: inputs $u_0..u_{N-1}$.
        x: mean states $\bar x_0..\bar x_N$.
        lam: $\bar\lambda_1..\bar\lambda_N$ (row k is $\lambda_{k+1}$).
        z: the modes, `True` = contact.
        objective: the cost of the point.
    """

    u: Float[np.ndarray, "N nu"]
    x: Float[np.ndarray, "N+1 nx"]
    lam: Float[np.ndarray, "N nc"]
    z: Bool[np.ndarray, "N nc"]
    objective: float

    @classmethod
    def of_plan(cls, task: Task, plan: Plan) -> SolvedPoint:
        """A plan's point, its objective recomputed as the task's cost."""
        u, x = np.asarray(plan.u, dtype=np.float64), np.asarray(plan.x, dtype=np.float64)
        return cls(
            u=u,
            x=x,
            lam=np.asarray(plan.lam, dtype=np.float64),
            z=np.asarray(plan.z, dtype=bool),
            objective=task.cost(x, u),
        )


def read_point(problem: cp.Problem, handles: Handles, info: SolveInfo) -> SolvedPoint:
    """The solver's point (z rounded, checked integral).

    Raises:
        PlanningError: no point, non-finite values or non-integral modes.
    """
    values = [handles.u.value, handles.x.value, handles.lam.value, handles.z.value]
    if not all(v is not None and np.all(np.isfinite(v)) for v in values):
        raise PlanningError(f"{info.solver} returned status {info.status!r} without a point")
    u, x, lam, zv = (np.asarray(v, dtype=np.float64) for v in values)
    z = zv > 0.5
    if np.abs(zv - z).max(initial=0.0) > 1e-4:
        worst = float(np.abs(zv - z).max())
        raise PlanningError(f"{info.solver} returned non-integral modes (max {worst:.3g})")
    return SolvedPoint(u=u, x=x, lam=lam, z=z, objective=float(problem.objective.value))


def constraint_violation(
    system: SDLCS, task: Task, coef: Coefficients, u, x, lam, z
) -> dict[str, float]:
    """The largest violation of each constraint group at a point (0 where satisfied).

    Arguments:
        system, task, coef: the problem.
        u, x, lam: the point; z: the modes (bool, True = contact).

    Returns:
        group name -> max violation (absolute, in the constraint's units).
    """
    m = system.nominal.as_dict()
    u, x, lam = (np.asarray(a, dtype=np.float64) for a in (u, x, lam))
    zf = np.asarray(z, dtype=np.float64)
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    out = {
        "initial": np.abs(x[0] - np.asarray(task.x0)).max(),
        "dynamics": np.abs(
            x[1:] - (x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"])
        ).max(initial=0.0),
        "lambda_nonneg": np.clip(-lam, 0, None).max(initial=0.0),
        "lambda_u": np.clip(lam - np.asarray(task.lambda_u), 0, None).max(initial=0.0),
        "lambda_mode": np.clip(lam - coef.lam_big * zf, 0, None).max(initial=0.0),
        "y_lower": np.clip(coef.contact_lo * zf + coef.free_lo * (1 - zf) - y, 0, None).max(
            initial=0.0
        ),
        "y_upper": np.clip(y - coef.contact_hi * zf - coef.y_big * (1 - zf), 0, None).max(
            initial=0.0
        ),
        "input": max(
            np.clip(u - coef.u_hi, 0, None).max(initial=0.0),
            np.clip(coef.u_lo - u, 0, None).max(initial=0.0),
        ),
        "forced": float(np.any((coef.forced >= 0) & (coef.forced != np.asarray(z, dtype=int)))),
    }
    viol = 0.0
    for l in range(coef.G.shape[0]):
        steps = np.flatnonzero(coef.active[l])
        viol = max(
            viol,
            float(
                np.clip(x[steps] @ coef.G[l] - coef.state_rhs[l, steps], 0, None).max(initial=0.0)
            ),
        )
    out["state"] = viol
    return {k: float(v) for k, v in out.items()}


def check_point(
    system: SDLCS, task: Task, coef: Coefficients, point: SolvedPoint, solver: str = ""
) -> None:
    """Raise `PlanningError` where `point` violates a constraint by more than `CHECK_TOL`."""
    viol = constraint_violation(system, task, coef, point.u, point.x, point.lam, point.z)
    scale = max(
        1.0,
        float(np.abs(point.lam).max(initial=0.0)),
        float(np.abs(point.u).max(initial=0.0)),
    )
    bad = {k: v for k, v in viol.items() if v > CHECK_TOL * scale}
    if bad:
        raise PlanningError(
            f"{solver} returned a point that violates "
            + ", ".join(f"{k} by {v:.3g}" for k, v in bad.items())
        )
    if not np.isfinite(point.objective):
        raise PlanningError(f"{solver} returned a non-finite objective {point.objective}")


def polish(
    system: SDLCS, task: Task, coef: Coefficients, modes: np.ndarray, *, solver: str = "CLARABEL"
) -> SolvedPoint | None:
    r"""Re-solve the convex QP of a fixed mode sequence: an exactly feasible point.

    A MIP solver accepts $z$ within its integrality tolerance (SCIP: $10^{-6}$), so a big-M row
    can leak $10^{-6} M$ ($10^{-4}$ at $M = 100$). Fixing the rounded modes and solving the QP
    returns the best point of that mode sequence to the QP solver's accuracy.

    Returns:
        The point, or None where the QP is not solved to optimality.
    """
    problem, h = build(system, task, coef, modes=modes)
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if problem.status != cp.OPTIMAL or h.u.value is None:
        return None
    return SolvedPoint(
        u=np.asarray(h.u.value),
        x=np.asarray(h.x.value),
        lam=np.asarray(h.lam.value),
        z=np.asarray(modes, dtype=bool),
        objective=float(problem.value),
    )


def retrieve(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    point: SolvedPoint,
    info: SolveInfo,
    *,
    method: Method,
    settings: dict[str, Any],
    plan_system: SDLCS | None = None,
    plan_task: Task | None = None,
) -> Plan:
    """A checked point as a `Plan`.

    Arguments:
        system, task, coef: what was solved.
        point: from `read_point` (or `polish`).
        info: the solver's outcome (status, gap, time).
        method: the plan's method ("miqpcc", "nominal").
        settings: the planner settings recorded in the plan.
        plan_system, plan_task: what the plan is for (default: `system`, `task`); the nominal
            plan is solved without uncertainty but stored with the real system, so that the
            verifier judges it under the real uncertainty.
    """
    check_point(system, task, coef, point, info.solver)
    return Plan(
        system=plan_system or system,
        task=plan_task or task,
        method=method,
        u=point.u,
        x=point.x,
        lam=np.clip(point.lam, 0.0, None),
        z=point.z,
        Sigma_x=coef.Sigma_x,
        psi=coef.psi,
        objective=point.objective,
        status=info.status,
        gap=info.gap,
        solve_time=info.solve_time,
        solver=info.solver,
        settings=settings,
    )
