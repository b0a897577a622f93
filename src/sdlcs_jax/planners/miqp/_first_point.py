r"""A first point of the MIQPCC without the MIP solver's heuristics (`first_point="erm"` or
`"nominal"`).

1. The contact modes of a cheap smooth relaxation, read per (k, i) as contact where
   $\lambda > \bar y$ (the smaller of the complementary pair is the one at zero), with the
   forced modes applied: "erm" takes the ERM NLP's (IPOPT, `planners.ERM` at
   $\beta = 10^4$; $10^3$ where that gives no feasible mode sequence); "nominal" first takes
   the noise-free contact-implicit NLP's (ERM's own start, about a tenth of its cost; its
   modes ignore the noise margins, so where they are infeasible ERM's are tried next).
2. The convex QP of that mode sequence (z fixed, everything else exact: `ModeQP`) gives a
   feasible point of the MIQPCC where the sequence is feasible.
3. A local search over single mode flips guided by the QP's multipliers (`local_search`):
   the QP's optimal cost is convex in z, so its gradient bounds every flip's cost from
   below; only flips whose bound is below the current cost are tried, most promising
   first. It ends at a proven single-flip local optimum, or at the time budget.

The point is handed to the MIP solver as its incumbent (its cost also gives the cost cutoff
that tightens the big-M); the MIP solver then proves or improves it. Nothing here is
globally optimal or complete: where no seed is feasible, `first_point` returns None and the
strategy falls back to the solver's own first solve.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable

import cvxpy as cp
import numpy as np

from ..._errors import PlanningError
from ..._lcs import SDLCS
from ..._task import Task
from ._build import build
from ._coefficients import Coefficients
from ._point import SolvedPoint

__all__ = ["ERM_BETAS", "PRUNE_TOL", "SEEDS", "ModeQP", "first_point", "local_search", "modes_of"]

#: the ERM weights tried, in order (the first with a feasible mode sequence is kept)
ERM_BETAS = (1e4, 1e3)


class ModeQP:
    r"""The MIQPCC's convex QP with the modes fixed, compiled once (z is a cvxpy parameter).

    `solve(modes)` also gives the gradient of the optimal cost in z from the multipliers of
    the three rows that hold z. The QP is jointly linear in (decisions, z), so its optimal
    cost $J(z)$ is convex in z over $[0, 1]^{N \times n_c}$ and the gradient $g$ at z gives a
    lower bound at every other mode sequence: $J(z') \ge J(z) + g^\top(z' - z)$. A flip
    whose bound is not below the current cost cannot improve it (`local_search` skips it).
    """

    def __init__(self, system: SDLCS, task: Task, coef: Coefficients, solver: str = "CLARABEL"):
        N, nc = task.horizon, system.nc
        self.problem, self.handles = build(system, task, coef, modes=np.zeros((N, nc), bool))
        self.coef = coef
        self.solver = solver
        self.count = 0
        #: the cheapest feasible point solved so far, `(modes bytes, point)`: `point` of
        #: those modes returns it without solving the same QP again
        self._best: tuple[bytes, SolvedPoint] | None = None

    def solve(self, modes: np.ndarray) -> tuple[float, np.ndarray | None]:
        r"""`(cost, gradient)` of the QP for `modes` (`(inf, None)` where infeasible or not
        solved); the gradient $\partial J / \partial z$ is `(N, nc)`."""
        self.count += 1
        z = self.handles.z
        z.value = np.asarray(modes, dtype=np.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "inaccurate": treated as failed
            # cvxpy evaluates its atoms at a failed solve's huge values (overflow): failed
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                self.problem.solve(solver=self.solver)
            except cp.error.SolverError:
                return float("inf"), None
        if self.problem.status != cp.OPTIMAL or self.handles.u.value is None:
            return float("inf"), None
        cost = float(self.problem.value)
        if self._best is None or cost < self._best[1].objective:
            h = self.handles
            point = SolvedPoint(
                u=np.array(h.u.value),
                x=np.array(h.x.value),
                lam=np.array(h.lam.value),
                z=np.asarray(modes, dtype=bool).copy(),
                objective=cost,
            )
            self._best = (point.z.tobytes(), point)
        return cost, self._gradient()

    def _gradient(self) -> np.ndarray | None:
        r"""$\partial J/\partial z = -\mu_\lambda M_\lambda
        + \mu_{lo}(\zeta\psi - \epsilon - \eta\psi) - \mu_{hi}(\epsilon - \zeta\psi - M_y)$
        (each multiplier $\ge 0$ times the rows' right-hand side's derivative in z)."""
        rows = self.handles.mode_rows
        duals = [r.dual_value for r in rows]
        if len(rows) != 3 or any(d is None for d in duals):
            return None
        mu_lam, mu_lo, mu_hi = (np.clip(np.asarray(d, dtype=np.float64), 0.0, None) for d in duals)
        c = self.coef
        return (
            -mu_lam * c.lam_big
            + mu_lo * (c.contact_lo - c.free_lo)
            - mu_hi * (c.contact_hi - c.y_big)
        )

    def cost(self, modes: np.ndarray) -> float:
        """The QP's optimal cost for `modes` (inf where infeasible or not solved)."""
        return self.solve(modes)[0]

    def point(self, modes: np.ndarray) -> SolvedPoint | None:
        """The QP's point for `modes` (None where infeasible); the cheapest point solved so
        far is returned as it was solved, without a second solve."""
        modes = np.asarray(modes, dtype=bool)
        if self._best is not None and self._best[0] == modes.tobytes():
            return self._best[1]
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


def _nominal_modes(system: SDLCS, task: Task) -> tuple[np.ndarray, np.ndarray] | None:
    """The modes of the noise-free contact-implicit NLP (ERM's own start: no uncertainty,
    relaxed complementarity on every channel, from the zero-input rollout)."""
    from .. import ERM

    try:
        plan = ERM(beta=0.0, warm_start="rollout").plan(system.deterministic(), task)
    except (PlanningError, ImportError, RuntimeError, ValueError):
        return None
    if not (np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.lam))):
        return None
    return modes_of(system, np.asarray(plan.x), np.asarray(plan.u), np.asarray(plan.lam))


#: the seeds of each `first_point` strategy, in order (the first feasible one is kept):
#: ("erm", beta) is ERM's modes at that beta, ("nominal", None) the noise-free NLP's
SEEDS: dict[str, tuple[tuple[str, float | None], ...]] = {
    "erm": tuple(("erm", b) for b in ERM_BETAS),
    "nominal": (("nominal", None),) + tuple(("erm", b) for b in ERM_BETAS),
}


#: a flip is tried only where its lower bound is below the cost by this much (relative):
#: the multipliers are as accurate as the QP solver (about 1e-8)
PRUNE_TOL = 1e-6


def local_search(
    qp: ModeQP,
    coef: Coefficients,
    modes: np.ndarray,
    cost: float,
    deadline: float,
    order: np.ndarray | None = None,
    on_improve: Callable[[float], None] | None = None,
    grad: np.ndarray | None = None,
) -> tuple[np.ndarray, float, bool]:
    r"""A single-flip local search guided by the mode QP's multipliers.

    At the current modes z with gradient g (`ModeQP.solve`), the flip of a free (k, i) has
    the lower bound $J + g_{ki}(1 - 2z_{ki})$ on its cost; flips whose bound is below
    $J(1 - $ `PRUNE_TOL`$)$ are tried in ascending order of that bound (ties by `order`,
    default step by step), and the first that lowers the cost is taken, after which the
    bounds are recomputed. The search ends where no flip's bound is below the cost, which
    proves the modes a single-flip local optimum (to `PRUNE_TOL`), or when `deadline` (a
    `time.perf_counter()` value) passes. `on_improve(cost)` is called at each improvement.
    Without a gradient (a solver that gives no multipliers) every flip is a candidate.
    `grad`: the gradient at `modes` where the caller has it (`ModeQP.solve`); else the QP
    of `modes` is solved once more to get it.
    Returns `(modes, cost, proven)`: `proven` is True where the search ended because no
    candidate flip was left (a single-flip local optimum), False where the deadline cut it.
    """
    free = np.argwhere(coef.forced < 0)
    if order is None:
        order = np.zeros(modes.shape)
    if grad is None and np.isfinite(cost):
        _, grad = qp.solve(modes)
    while time.perf_counter() < deadline:
        flip = 1.0 - 2.0 * modes[free[:, 0], free[:, 1]]
        if grad is None:
            bound = np.full(len(free), -np.inf)
        else:
            bound = grad[free[:, 0], free[:, 1]] * flip
        keys = order[free[:, 0], free[:, 1]]
        candidates = [
            int(n)
            for n in np.lexsort((keys, bound))
            if bound[n] < -PRUNE_TOL * max(abs(cost), 1e-12)
        ]
        improved = timed_out = False
        for n in candidates:
            if time.perf_counter() >= deadline:
                timed_out = True
                break
            k, i = free[n]
            trial = modes.copy()
            trial[k, i] = not trial[k, i]
            c, g = qp.solve(trial)
            if c < cost * (1 - 1e-9):
                modes, cost, grad, improved = trial, c, g, True
                if on_improve is not None:
                    on_improve(cost)
                break
        if not improved:
            return modes, cost, not timed_out
    return modes, cost, False


def first_point(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    *,
    budget: float,
    solver: str = "CLARABEL",
    strategy: str = "erm",
    on_point: Callable[[float, float], None] | None = None,
) -> tuple[SolvedPoint | None, dict]:
    """A feasible point of the MIQPCC from ERM's modes and a local search (module docstring).

    Arguments:
        system, task, coef: the problem (coef with the forced modes; the big-M need not be
            tightened: any valid bound gives the mode QP the same feasible set).
        budget: the most seconds of the local search (after the ERM solve and the seed's QP);
            it ends sooner at a single-flip local optimum (`local_search`).
        solver: the QP solver of the mode QP.
        strategy: the seeds tried, in order (`SEEDS`): "erm" (ERM's modes at beta 1e4,
            then 1e3) or "nominal" (the noise-free NLP's modes first, then ERM's).
        on_point: called with `(seconds since the call, cost)` at the seed's point and at
            each improvement of the search.

    Returns:
        `(point or None, record)`: the record has the seed used (its kind and ERM beta),
        the seed's cost and seconds, the QPs solved, the seconds spent and whether the
        search ended at a local optimum (`"local_optimum"`) rather than at the budget.
    """
    t0 = time.perf_counter()
    forced = coef.forced
    qp = ModeQP(system, task, coef, solver)
    record: dict = {"seed": None, "beta": None, "seed_cost": None, "qps": 0, "time": 0.0}
    for kind, beta in SEEDS[strategy]:
        if kind == "nominal" or beta is None:
            seed = _nominal_modes(system, task)
        else:
            seed = _erm_modes(system, task, beta)
        if seed is None:
            continue
        modes, clarity = seed
        modes = np.where(forced >= 0, forced == 1, modes)
        cost, grad = qp.solve(modes)
        if np.isfinite(cost):
            record.update(seed=kind, beta=beta, seed_cost=cost, seed_time=time.perf_counter() - t0)
            break
    else:
        record.update(qps=qp.count, time=time.perf_counter() - t0)
        return None, record
    if on_point is not None:
        on_point(time.perf_counter() - t0, cost)
    deadline = time.perf_counter() + budget

    def improved(c: float) -> None:
        if on_point is not None:
            on_point(time.perf_counter() - t0, c)

    modes, cost, proven = local_search(
        qp, coef, modes, cost, deadline, order=clarity, on_improve=improved, grad=grad
    )
    point = qp.point(modes)
    record.update(qps=qp.count, time=time.perf_counter() - t0, local_optimum=proven)
    return point, record
