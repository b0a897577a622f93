r"""A first point of the MIQPCC without the MIP solver's heuristics (`first_point="erm"`).

1. The contact modes of a cheap smooth relaxation: the ERM NLP (IPOPT, `planners.ERM` at
   $\beta = 10^4$; $10^3$ where that gives no feasible mode sequence), read per (k, i) as
   contact where $\lambda > \bar y$ (the smaller of the complementary pair is the one at
   zero), with the pre-check's forced modes applied.
2. The convex QP of that mode sequence (z fixed, everything else exact: `ModeQP`) gives a
   feasible point of the MIQPCC where the sequence is feasible.
3. A first-improvement local search over single mode flips, each judged by the mode QP
   (compiled once; a flip re-solves it with the new modes as a cvxpy parameter), within a
   time budget.

The point is handed to the MIP solver as its incumbent (its cost also gives the cost cutoff
that tightens the big-M); the MIP solver then proves or improves it. Nothing here is
optimal or complete: where ERM fails or no sequence is feasible, `first_point` returns None
and the strategy falls back to the solver's own first solve.
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np

from ..._errors import PlanningError
from ..._lcs import SDLCS
from ..._task import Task
from ._build import build
from ._coefficients import Coefficients
from ._point import SolvedPoint

__all__ = ["ERM_BETAS", "ModeQP", "first_point", "local_search", "modes_of"]

#: the ERM weights tried, in order (the first with a feasible mode sequence is kept)
ERM_BETAS = (1e4, 1e3)


class ModeQP:
    """The MIQPCC's convex QP with the modes fixed, compiled once (z is a cvxpy parameter)."""

    def __init__(self, system: SDLCS, task: Task, coef: Coefficients, solver: str = "CLARABEL"):
        N, nc = task.horizon, system.nc
        self.problem, self.handles = build(system, task, coef, modes=np.zeros((N, nc), bool))
        self.solver = solver
        self.count = 0

    def cost(self, modes: np.ndarray) -> float:
        """The QP's optimal cost for `modes` (inf where infeasible or not solved)."""
        self.count += 1
        z = self.handles.z
        z.value = np.asarray(modes, dtype=np.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "inaccurate": treated as failed
            try:
                self.problem.solve(solver=self.solver)
            except cp.error.SolverError:
                return float("inf")
        if self.problem.status != cp.OPTIMAL or self.handles.u.value is None:
            return float("inf")
        return float(self.problem.value)

    def point(self, modes: np.ndarray) -> SolvedPoint | None:
        """The QP's point for `modes` (None where infeasible)."""
        cost = self.cost(modes)
        if not np.isfinite(cost):
            return None
        h = self.handles
        return SolvedPoint(
            u=np.array(h.u.value),
            x=np.array(h.x.value),
            lam=np.array(h.lam.value),
            z=np.asarray(modes, dtype=bool),
            objective=cost,
        )


def modes_of(
    system: SDLCS, x: np.ndarray, u: np.ndarray, lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    r"""Contact where $\lambda_{k+1,i} > \bar y_{k+1,i}$ ($\bar y$ from the nominal matrices),
    and $|\lambda - \bar y|$: how clearly the point is in that mode."""
    m = {k: np.asarray(v, dtype=np.float64) for k, v in system.nominal.as_dict().items()}
    x, u, lam = (np.asarray(a, dtype=np.float64) for a in (x, u, lam))
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    return lam > y, np.abs(lam - y)


def _erm_modes(system: SDLCS, task: Task, beta: float) -> tuple[np.ndarray, np.ndarray] | None:
    from .. import ERM

    try:
        plan = ERM(beta=beta).plan(system, task)
    except (PlanningError, ImportError, RuntimeError, ValueError):
        return None  # a failed heuristic only means no first point
    if not (np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.lam))):
        return None
    return modes_of(system, np.asarray(plan.x), np.asarray(plan.u), np.asarray(plan.lam))


def local_search(
    qp: ModeQP,
    coef: Coefficients,
    modes: np.ndarray,
    cost: float,
    deadline: float,
    order: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """First-improvement single-flip search over the free modes until no flip improves or
    `deadline` (a `time.perf_counter()` value) passes; flips tried in ascending `order`
    (default: step by step)."""
    free = [tuple(ki) for ki in np.argwhere(coef.forced < 0)]
    if order is not None:
        free.sort(key=lambda ki: order[ki])
    improved = True
    while improved and time.perf_counter() < deadline:
        improved = False
        for k, i in free:
            if time.perf_counter() >= deadline:
                break
            trial = modes.copy()
            trial[k, i] = not trial[k, i]
            c = qp.cost(trial)
            if c < cost * (1 - 1e-9):
                modes, cost, improved = trial, c, True
    return modes, cost


def first_point(
    system: SDLCS, task: Task, coef: Coefficients, *, budget: float, solver: str = "CLARABEL"
) -> tuple[SolvedPoint | None, dict]:
    """A feasible point of the MIQPCC from ERM's modes and a local search (module docstring).

    Arguments:
        system, task, coef: the problem (coef with the forced modes and tightened big-M).
        budget: seconds of the local search (after the ERM solve and the seed's QP).
        solver: the QP solver of the mode QP.

    Returns:
        `(point or None, record)`: the record has the ERM beta used, the seed's cost and
        seconds, the QPs solved and the seconds spent.
    """
    t0 = time.perf_counter()
    forced = coef.forced
    qp = ModeQP(system, task, coef, solver)
    record: dict = {"beta": None, "seed_cost": None, "qps": 0, "time": 0.0}
    for beta in ERM_BETAS:
        seed = _erm_modes(system, task, beta)
        if seed is None:
            continue
        modes, clarity = seed
        modes = np.where(forced >= 0, forced == 1, modes)
        cost = qp.cost(modes)
        if np.isfinite(cost):
            record.update(beta=beta, seed_cost=cost, seed_time=time.perf_counter() - t0)
            break
    else:
        record.update(qps=qp.count, time=time.perf_counter() - t0)
        return None, record
    deadline = time.perf_counter() + budget
    modes, cost = local_search(qp, coef, modes, cost, deadline, order=clarity)
    point = qp.point(modes)
    record.update(qps=qp.count, time=time.perf_counter() - t0)
    return point, record
