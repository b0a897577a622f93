"""The MIQP solver adapter: one `solve(problem, ...)` over every cvxpy MIQP solver.

It owns what differs between the solvers (the names of their time and gap options, how each
reports its status, gap and dual bound) and maps the outcome to one vocabulary, `SolveInfo`:
status "optimal", "time_limit", "infeasible", ... SCIP runs through PySCIPOpt directly on
cvxpy's public problem data (`_scip.solve_scip`): a start solution, progress, the history of
incumbents and bounds.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np

from ..._errors import PlanningError, SolverMissingError
from ._scip import Progress, scip_finite, solve_scip

__all__ = [
    "MIQP_SOLVERS",
    "UNVERIFIED",
    "SolveInfo",
    "check_solver",
    "raise_if_interrupted",
    "relative_gap",
    "scip_status",
    "solve",
]

#: cvxpy solvers that take a mixed-integer QP (through SOC or a QP interface) -> pip package.
MIQP_SOLVERS = {
    "SCIP": "pyscipopt",
    "GUROBI": "gurobipy",
    "CPLEX": "cplex",
    "XPRESS": "xpress",
    "MOSEK": "Mosek",
    "COPT": "coptpy",
}

#: solver -> (the `problem.solve` keyword that holds its parameters, or None for top-level
#: keywords; its relative-gap option; its time-limit option).
_OPTION_NAMES: dict[str, tuple[str | None, str, str]] = {
    "SCIP": ("scip_params", "limits/gap", "limits/time"),
    "GUROBI": (None, "MIPGap", "TimeLimit"),
    "COPT": (None, "RelGap", "TimeLimit"),
    "CPLEX": ("cplex_params", "mip.tolerances.mipgap", "timelimit"),
    "MOSEK": ("mosek_params", "MSK_DPAR_MIO_TOL_REL_GAP", "MSK_DPAR_MIO_MAX_TIME"),
    "XPRESS": (None, "miprelstop", "timelimit"),
}

#: SCIP's status words in the plan's vocabulary ("gaplimit": the gap reached `mip_gap`).
_SCIP_STATUS = {
    "optimal": "optimal",
    "gaplimit": "optimal",
    "timelimit": "time_limit",
    "infeasible": "infeasible",
    "unbounded": "unbounded",
    "inforunbd": "infeasible_or_unbounded",
    "nodelimit": "node_limit",
    "totalnodelimit": "node_limit",
    "userinterrupt": "interrupted",
}


@dataclasses.dataclass(frozen=True)
class SolveInfo:
    """What the solver reported: status ("optimal", "time_limit", ...), gap, seconds."""

    status: str
    gap: float
    solve_time: float
    solver: str
    nodes: int | None = None
    dual_bound: float | None = None
    #: whether the variables hold the solver's point
    has_point: bool = False
    #: (seconds, cost) of each new incumbent, and (seconds, bound) of each better dual bound,
    #: in this solve's clock (SCIP only; empty for the other solvers)
    incumbents: tuple[tuple[float, float], ...] = ()
    bounds: tuple[tuple[float, float], ...] = ()
    #: whether SCIP took the start as its first incumbent (None: no start, or not SCIP)
    start_accepted: bool | None = None


def _solver_options(name: str, time_limit: float | None, mip_gap: float) -> dict[str, Any]:
    if name not in _OPTION_NAMES:
        return {}
    container, gap_key, time_key = _OPTION_NAMES[name]
    opts: dict[str, Any] = {gap_key: float(mip_gap)}
    if time_limit is not None:
        opts[time_key] = float(time_limit)
    return opts if container is None else {container: opts}


def check_solver(solver: str) -> str:
    """The cvxpy name of `solver`, or `SolverMissingError` saying what to install."""
    name = str(solver).upper()
    installed = cp.installed_solvers()
    usable = [s for s in MIQP_SOLVERS if s in installed]
    if name not in MIQP_SOLVERS:
        raise SolverMissingError(
            f"solver {solver!r} cannot solve a mixed-integer QP through cvxpy; use one of "
            f"{', '.join(usable) or 'none installed'} (MIQP solvers: "
            + ", ".join(f"{s} via pip install {p}" for s, p in MIQP_SOLVERS.items())
            + ")"
        )
    if name not in installed:
        raise SolverMissingError(
            f"solver {name} is not installed: pip install {MIQP_SOLVERS[name]}"
            + (f" (installed MIQP solvers: {', '.join(usable)})" if usable else "")
        )
    return name


def relative_gap(primal: float, dual: float) -> float:
    r"""$|p - d| / |p|$: the gap relative to the incumbent's cost (Gurobi's definition).

    Finite (at most 1 for $0 \le d \le p$) where SCIP's own $|p - d| / \min(|p|, |d|)$ is
    infinite while the dual bound is still 0; never larger than SCIP's, so SCIP stopping at
    `limits/gap` = g implies a gap here of at most g.
    """
    if not (np.isfinite(primal) and np.isfinite(dual)):
        return float("inf")
    diff = abs(primal - dual)
    if diff <= 1e-12 * max(1.0, abs(primal)):
        return 0.0
    return float(diff / abs(primal)) if primal != 0 else float("inf")


#: the status where the solver reported the gap limit (or optimality) but the gap of the
#: point returned against the bound read back does not prove `mip_gap`: after
#: `solveConcurrent` SCIP's `getDualbound` is the main copy's stale bound, not the winning
#: solver's; after the polish the returned point can cost a little more than the solver's
#: own incumbent (whose big-M rows leak within the integrality tolerance)
UNVERIFIED = "gap_unverified"


def raise_if_interrupted(plan, what: str):
    """`plan`, unless its status is "interrupted" (SCIP took a SIGINT, Ctrl-C, itself and
    returned its point): then `KeyboardInterrupt`, so that a caller solving several MIQPs in a
    row (`sigma_x="modes"`, `feedback="lqr"`, compare, paper-plans) stops instead of starting
    the next solve. `what` names the caller in the message."""
    if plan.status == "interrupted":
        raise KeyboardInterrupt(f"{what}: interrupted (SIGINT) during a solve")
    return plan


def scip_status(
    model, mip_gap: float, *, concurrent: bool = False
) -> tuple[str, float, int | None, float, float]:
    """(plan status, relative gap, nodes, primal bound, dual bound) of a solved SCIP model.

    After a concurrent solve (`concurrent`) "optimal" is kept only where the bound read back
    proves the gap (`relative_gap` <= `mip_gap`); otherwise the status is `UNVERIFIED`.
    SCIP's +-1e20 (no bound yet, e.g. a solve interrupted or stopped before its root
    relaxation) is returned as +-inf, and the gap is then inf, not |p + 1e20| / |p|.
    """
    scip_status = model.getStatus()
    status = _SCIP_STATUS.get(scip_status, scip_status)
    nodes = int(model.getNNodes())
    dual = scip_finite(model.getDualbound())
    if model.getNSols() == 0:
        return status, float("inf"), nodes, float("inf"), dual
    primal = scip_finite(model.getPrimalbound())
    gap = relative_gap(primal, dual)
    if concurrent and status == "optimal" and not gap <= mip_gap:
        status = UNVERIFIED
    return status, gap, nodes, primal, dual


def _generic_status(problem: cp.Problem, time_limit: float | None) -> str:
    return {
        cp.OPTIMAL: "optimal",
        cp.OPTIMAL_INACCURATE: "time_limit" if time_limit is not None else "inaccurate",
        cp.INFEASIBLE: "infeasible",
        cp.UNBOUNDED: "unbounded",
    }.get(problem.status, str(problem.status))


def _generic_gap(problem: cp.Problem, status: str, mip_gap: float) -> float:
    """The final gap where the solver exposes it; else the requested gap for "optimal"."""
    extra = problem.solver_stats.extra_stats if problem.solver_stats else None
    for attr in ("MIPGap", "mip_gap", "RelGap"):
        value = getattr(extra, attr, None)
        if isinstance(value, (int, float)):
            return float(value)
    return float(mip_gap) if status == "optimal" else float("inf")


def solve(
    problem: cp.Problem,
    *,
    solver: str = "SCIP",
    time_limit: float | None = None,
    mip_gap: float = 1e-4,
    verbose: bool = False,
    warm: bool = False,
    options: dict[str, Any] | None = None,
    progress: Callable[[Progress], None] | None = None,
    cuts: tuple[cp.Variable | cp.Parameter, tuple] | None = None,
    threads: int = 1,
    priorities: tuple[cp.Variable | cp.Parameter, np.ndarray] | None = None,
) -> SolveInfo:
    """Solve a built problem with `solver`; map the outcome to a plan status.

    Arguments:
        problem: from `build`.
        solver: a cvxpy MIQP solver name ("SCIP", "GUROBI", "CPLEX", ...).
        time_limit: seconds (None: no limit).
        mip_gap: relative MIP gap at which the solver may stop.
        verbose: the solver's log.
        warm: start from the variables' current values (SCIP: as a partial solution that
            SCIP completes; other solvers: cvxpy's `warm_start`).
        options: for SCIP, `scip_params` (a dict), `scip_emphasis`, `scip_heuristics`;
            for the other solvers, passed to `problem.solve` (merged with the time/gap
            settings).
        progress: SCIP only: called with a `Progress` (elapsed, incumbent, bound, gap) at each
            new incumbent and about every half second (the other solvers ignore it).
        cuts: SCIP only: conflict inequalities on the modes (`solve_scip`).
        threads: SCIP only: more than 1 runs SCIP's concurrent solve (`solve_scip`).
        priorities: SCIP only: branching priorities of a boolean variable (`solve_scip`).

    Returns:
        A `SolveInfo`; `has_point` says whether the variables hold the solver's point.
    """
    name = check_solver(solver)
    if name == "SCIP":
        run = solve_scip(
            problem,
            time_limit=time_limit,
            mip_gap=mip_gap,
            verbose=verbose,
            warm=warm,
            options=options,
            progress=progress,
            cuts=cuts,
            threads=threads,
            priorities=priorities,
        )
        status, gap, nodes, _, dual = scip_status(run.model, mip_gap, concurrent=threads > 1)
        return SolveInfo(
            status=status,
            gap=gap,
            solve_time=float(run.model.getSolvingTime()),
            solver=name,
            nodes=nodes,
            dual_bound=dual if np.isfinite(dual) else None,  # None: SCIP had no bound
            has_point=run.has_point,
            incumbents=run.incumbents,
            bounds=run.bounds,
            start_accepted=run.start_accepted,
        )
    kwargs = _solver_options(name, time_limit, mip_gap)
    for key, value in (options or {}).items():
        if isinstance(value, dict) and isinstance(kwargs.get(key), dict):
            kwargs[key] = {**kwargs[key], **value}
        else:
            kwargs[key] = value
    start = time.perf_counter()
    with warnings.catch_warnings():
        # cvxpy warns when a solver stops at a limit with an incumbent; the plan records it.
        warnings.filterwarnings(
            "ignore", message="Solution may be inaccurate", category=UserWarning
        )
        try:
            if name == "CPLEX":
                achieved = _solve_cplex(problem, warm=warm, verbose=verbose, options=kwargs)
            else:
                problem.solve(solver=name, warm_start=warm, verbose=verbose, **kwargs)
                achieved = None
        except cp.error.SolverError as err:
            if time_limit is None:
                raise PlanningError(f"{name} failed: {err}") from err
            # cvxpy raises when the solver returns no point; with a limit, the limit is the
            # likely reason (the warm start's short first solve): no point, not a failure
            return SolveInfo(
                status="time_limit",
                gap=float("inf"),
                solve_time=time.perf_counter() - start,
                solver=name,
            )
    wall = time.perf_counter() - start
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else wall
    status = _generic_status(problem, time_limit)
    has_point = problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    if achieved is not None:  # CPLEX: the gap of its final incumbent and best bound
        bound = achieved
        gap = relative_gap(float(problem.value), bound) if has_point else float("inf")
        return SolveInfo(
            status=status,
            gap=gap,
            solve_time=solve_time,
            solver=name,
            dual_bound=bound,
            has_point=has_point,
        )
    return SolveInfo(
        status=status,
        gap=_generic_gap(problem, status, mip_gap),
        solve_time=solve_time,
        solver=name,
        has_point=has_point,
    )


def _solve_cplex(
    problem: cp.Problem, *, warm: bool, verbose: bool, options: dict[str, Any]
) -> float | None:
    """Solve with CPLEX through cvxpy's public chain (`get_problem_data`, `solve_via_data`,
    `unpack_results`), which keeps CPLEX's model: its best bound (plus cvxpy's objective
    offset), the problem's dual bound; None where CPLEX has none (e.g. no MIP solve ran).
    cvxpy's `problem.solve` drops the model, so the achieved gap was not readable."""
    data, chain, inverse = problem.get_problem_data(cp.CPLEX)
    raw = chain.solve_via_data(problem, data, warm, verbose, options)
    problem.unpack_results(raw, chain, inverse)
    model = raw.get("model")
    try:
        bound = float(model.solution.MIP.get_best_objective())
    except Exception:  # noqa: BLE001 - CPLEX raises its own error where no bound exists
        return None
    # cvxpy's value is CPLEX's objective plus the constant it took out of the objective;
    # that constant is read off the point (no point: no bound in the problem's terms)
    try:
        offset = float(problem.value) - float(model.solution.get_objective_value())
    except Exception:  # noqa: BLE001 - no point (CPLEX's error), or a value of None
        return None
    if isinstance(problem.objective, cp.Maximize):
        return None  # the bound's sign and offset are not mapped for a maximisation
    bound = scip_finite(bound + offset)
    return bound if np.isfinite(bound) else None
