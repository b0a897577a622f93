r"""The MIQP planners' strategy: what to build and solve, in which order, with which start.

One MIQP (`solve_miqp`):

1. the deterministic-equivalent constants and the Lemma-1 pre-check (no solver yet);
2. bound tightening: LPs over the relaxation replace the constant big-M (still no MIP solver);
3. a short first solve gives an incumbent; its cost bounds the inputs of every optimum, which
   tightens the big-M further; the second solve starts from the incumbent (or a given plan's
   point is the incumbent);
4. the point of the final modes is polished and retrieved as the `Plan`, whose settings
   record every choice and the `SolveStats` (`_record`).

The fixed points that re-plan by `solve_miqp` (`sigma_x="modes"`, `feedback="lqr"`) are in
`_replan`.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ..._errors import InfeasibleError, NoIncumbentError, PlanningError
from ..._lcs import SDLCS
from ..._options import Method
from ..._plan import Plan
from ..._task import Task
from .._miqpcc import MIQPSettings
from ._build import build
from ._carry import Carried
from ._coefficients import Coefficients, coefficients, with_cost_cutoff
from ._conflicts import conflicts
from ._first_point import first_point
from ._hull import StepModes, auto_formulation, count_bounds, step_modes
from ._point import SolvedPoint, check_point, polish, read_point, retrieve
from ._precheck import Diagnosis, precheck
from ._record import SolveStats, Stage, settings_record
from ._scip import Progress
from ._solvers import SolveInfo, check_solver, solve
from ._tighten import tighten

__all__ = ["backed_off", "branch_priorities", "solve_miqp"]


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What every step of one solve reads: the problem, its settings, the checked solver name
    and the pre-check's findings (for the messages of an infeasible problem)."""

    system: SDLCS
    task: Task
    settings: MIQPSettings
    solver: str
    diagnosis: Diagnosis
    #: `formulation="hull"`: each step's possible modes, found once per solve (a mode ruled
    #: out stays ruled out under the later, tighter constants of the same solve)
    hull: StepModes | None = None
    #: the mode counts taken (`mode_counts`, "auto" resolved: `_hull.auto_formulation`)
    mode_counts: bool = False
    #: the best incumbent and bound over the stages (`_carry`; progress passes through it)
    carried: Carried | None = None


def _infeasible(diagnosis: Diagnosis, why: str) -> InfeasibleError:
    summary = diagnosis.summary() if diagnosis else ""
    message = why + (f"\n{summary}" if summary else "")
    return InfeasibleError(message, diagnosis=diagnosis.messages)


def _tightened(
    p: _Problem, coef: Coefficients, stats: SolveStats
) -> tuple[Coefficients, SolveStats]:
    if not p.settings.tighten:
        return coef, stats
    coef, found = tighten(p.system, p.task, coef, rounds=p.settings.tighten_rounds)
    stats = stats.with_lps(found.lp_count)
    if found.relaxation_infeasible:
        raise _infeasible(
            p.diagnosis,
            "the MIQPCC is infeasible: its LP relaxation (with the modes the pre-check "
            "forced) has no feasible point",
        )
    if found.infeasible:
        k, i, _ = found.impossible[-1]
        raise _infeasible(
            p.diagnosis,
            "the MIQPCC is infeasible: its LP relaxation admits neither mode at step "
            f"{k}, channel {p.system.contact_names[i]}",
        )
    return coef, stats


def _run(
    p: _Problem, coef: Coefficients, limit: float | None, start: SolvedPoint | None, stats
) -> tuple[SolveInfo, SolvedPoint | None, SolveStats]:
    """Build and solve once (from `start` where given); the point, if the solver has one."""
    s = p.settings
    bounds = None
    if p.mode_counts and p.hull is not None and coef.cost_cutoff is not None:
        lo, hi, _ = count_bounds(p.system, p.task, coef, p.hull, coef.cost_cutoff)
        bounds = (lo, hi)
    problem, handles = build(
        p.system, p.task, coef, hull=p.hull, mode_counts=p.mode_counts, count_bounds=bounds
    )
    cuts = None
    if p.settings.conflict_cuts and p.solver == "SCIP":
        found = conflicts(p.system, p.task, coef)
        stats = stats.with_lps(found.lp_count)
        cuts = (handles.z, found.pairs)
    if start is not None:
        handles.u.value, handles.x.value, handles.lam.value = start.u, start.x, start.lam
        handles.z.value = start.z.astype(np.float64)
    info = solve(
        problem,
        solver=p.solver,
        time_limit=limit,
        mip_gap=s.mip_gap,
        verbose=s.verbose,
        warm=start is not None,
        options=_options(s, p.solver, p.mode_counts),
        progress=None if p.carried is None else p.carried.callback(),
        cuts=cuts,
        threads=s.threads if p.solver == "SCIP" else 1,
        priorities=(
            (handles.z, branch_priorities(p.system, p.task))
            if s.branching == "state_first" and p.solver == "SCIP"
            else None
        ),
    )
    gap = info.gap if np.isfinite(info.gap) else None
    stats = stats.with_stage(Stage(info.solve_time, info.status, gap, start is not None))
    if p.carried is not None:
        p.carried.stage(info)
    if info.status in ("infeasible", "infeasible_or_unbounded"):
        raise _infeasible(p.diagnosis, f"{p.solver}: the MIQPCC is infeasible ({info.status})")
    has_point = info.has_point and handles.u.value is not None
    return info, (read_point(problem, handles, info) if has_point else None), stats


def branch_priorities(system: SDLCS, task: Task) -> np.ndarray:
    """`branching="state_first"`: `(N, nc)` SCIP branching priorities of the modes, 1 for
    the channels whose gap depends on the state (a row of D that is not zero), else 0."""
    D = np.asarray(system.nominal.as_dict()["D"], dtype=np.float64)
    state = np.any(D != 0, axis=1).astype(int)
    return np.broadcast_to(state, (task.horizon, system.nc)).copy()


def _options(s: MIQPSettings, solver: str, mode_counts: bool) -> dict[str, Any]:
    """The solver options; with the mode counts SCIP's presolve off unless the caller set it
    (SCIP's presolve multi-aggregates the counts away and never branches on them)."""
    if not (mode_counts and solver == "SCIP"):
        return s.options
    key = "presolving/maxrounds"
    params = dict(s.options.get("scip_params", {}))
    if key in params or key in s.options:
        return s.options
    return {**s.options, "scip_params": {**params, key: 0}}


def _polished(p: _Problem, coef: Coefficients, point: SolvedPoint) -> SolvedPoint:
    """The polished point of the modes (exactly feasible; its cost can exceed the solver's by
    what the big-M leak bought); the solver's own point where polishing fails."""
    if p.settings.polish is not None:
        polished = polish(p.system, p.task, coef, point.z, solver=p.settings.polish)
        if polished is not None:
            return polished
    return point


def _remaining(settings: MIQPSettings, stats: SolveStats) -> float | None:
    limit = settings.time_limit
    return None if limit is None else max(limit - stats.solver_time, 1e-3)


def _incumbent_from_plan(
    system: SDLCS, task: Task, coef: Coefficients, plan: Plan
) -> SolvedPoint | None:
    """A given plan as a start point, where it is feasible for this problem (else None)."""
    if tuple(plan.u.shape) != (task.horizon, system.nu) or plan.lam.shape != coef.psi.shape:
        return None
    point = SolvedPoint.of_plan(task, plan)
    try:
        check_point(system, task, coef, point)
    except PlanningError:
        return None
    return point


def solve_miqp(
    system: SDLCS,
    task: Task,
    settings: MIQPSettings,
    *,
    method: Method,
    Sigma_x: np.ndarray | None = None,
    plan_system: SDLCS | None = None,
    plan_task: Task | None = None,
    input_backoff: np.ndarray | None = None,
) -> Plan:
    """Plan by one MIQP (steps 1-4 of the module docstring).

    Arguments:
        system, task: the problem solved.
        settings: how to solve it.
        method: the plan's method ("miqpcc", "nominal").
        Sigma_x: the state covariances to use (default: the paper's propagation).
        plan_system, plan_task: what the plan is for (default: `system`, `task`).
        input_backoff: `(N, nu)` non-negative margins taken off both input bounds (the
            deterministic equivalents of the input chance constraints of a feedback policy).
    """
    if settings.race is not None:  # each run in its own process (`_race.py`)
        from ._race import race_miqp

        return race_miqp(
            system,
            task,
            settings,
            method=method,
            Sigma_x=Sigma_x,
            plan_system=plan_system,
            plan_task=plan_task,
            input_backoff=input_backoff,
        )
    name = check_solver(settings.solver)
    t_start = time.perf_counter()

    # 1. constants and the Lemma-1 pre-check: no solver has run yet
    coef = coefficients(
        system, task, contact=settings.contact, Sigma_x=Sigma_x, allocation=settings.allocation
    )
    if input_backoff is not None:
        coef = backed_off(coef, np.asarray(input_backoff, dtype=np.float64))
    diagnosis = precheck(system, task, coef=coef)
    if diagnosis.infeasible:
        raise _infeasible(diagnosis, "the MIQPCC is infeasible (pre-check, Lemma 1)")
    coef = coef.replace(forced=diagnosis.forced)
    formulation, counts = auto_formulation(system, settings.formulation, settings.mode_counts)
    carried = Carried(settings.progress, t_start)
    p = _Problem(system, task, settings, name, diagnosis, mode_counts=counts, carried=carried)

    # 2. bound tightening (LPs over the relaxation; still no MIP solver)
    coef, stats = _tightened(p, coef, SolveStats())
    if formulation == "hull":
        hull = step_modes(system, task, coef)
        stats = stats.with_lps(hull.lp_count)
        p = dataclasses.replace(p, hull=hull)

    # 3. solve: a short first solve gives an incumbent whose cost tightens the big-M further
    info: SolveInfo | None = None
    point: SolvedPoint | None = None
    incumbent: SolvedPoint | None = None
    used_plan = False
    first_record: dict[str, Any] | None = None
    if isinstance(settings.warm_start, Plan):
        incumbent = _incumbent_from_plan(system, task, coef, settings.warm_start)
        used_plan = incumbent is not None
        if incumbent is not None:
            carried.point(incumbent.objective)
    elif settings.warm_start and settings.first_point != "solver":

        def report_point(seconds: float, cost: float) -> None:
            carried.point(cost)
            carried.report(Progress(seconds, cost, -np.inf, np.inf))

        incumbent, first_record = first_point(
            system,
            task,
            coef,
            budget=settings.first_point_time,
            solver=settings.polish or "CLARABEL",
            strategy=settings.first_point,
            on_point=report_point,
        )
        first_record["time_from_start"] = time.perf_counter() - t_start
    if settings.warm_start is True and incumbent is None and not used_plan:
        first = settings.warm_start_time
        if settings.time_limit is not None:
            first = min(first, settings.time_limit)
        info, point, stats = _run(p, coef, first, None, stats)
        if point is not None:
            point = _polished(p, coef, point)
            carried.point(point.objective)
            incumbent = None if info.status == "optimal" else point
    limit = settings.time_limit
    out_of_time = limit is not None and stats.solver_time >= limit
    # SCIP takes SIGINT (Ctrl-C, the race's stop) itself and ends with "interrupted"; Python
    # never sees it, so an interrupted first solve must end the solve here, not start another
    done = out_of_time or (info is not None and info.status == "interrupted")
    if incumbent is not None and not done:
        coef, stats = _tightened(p, with_cost_cutoff(coef, task, incumbent.objective), stats)
        info, found, stats = _run(p, coef, _remaining(settings, stats), incumbent, stats)
        point = _polished(p, coef, found) if found is not None else incumbent
    elif point is None and not done:
        info, point, stats = _run(p, coef, _remaining(settings, stats), None, stats)
        point = _polished(p, coef, point) if point is not None else None
    if point is None:
        if info is not None and info.status == "interrupted":
            raise KeyboardInterrupt(f"{name} was interrupted (SIGINT) before a feasible point")
        if info is not None and info.status == "time_limit":
            raise NoIncumbentError(
                f"{name} reached the time limit ({limit} s) without a feasible point; "
                "raise time_limit"
            )
        raise PlanningError(f"{name} ended with status {info.status if info else None!r}")
    if info is None:  # a point means a solve ran (a given plan only warm-starts one)
        raise AssertionError("solve_miqp: a point without a solve")

    # 4. the gap of the point returned (its polished cost against the best dual bound of
    # all stages: `_carry`); "optimal" only where that gap proves `mip_gap` (the polish can
    # cost a little more than the solver's leaking incumbent): else "gap_unverified"
    gap, status = carried.verdict(point.objective, info, settings.mip_gap)
    bound = carried.bound if np.isfinite(carried.bound) else info.dual_bound
    info = dataclasses.replace(
        info, solve_time=stats.solver_time, gap=gap, status=status, dual_bound=bound
    )
    record = settings_record(
        task,
        settings,
        coef,
        info,
        stats,
        method=method,
        given_sigma_x=Sigma_x is not None,
        used_plan=used_plan,
        seconds=time.perf_counter() - t_start,
    )
    if carried.bound_stage is not None and carried.bound_stage < len(stats.stages) - 1:
        record["dual_bound_stage"] = carried.bound_stage  # an earlier stage's bound is best
    if settings.conflict_cuts:  # only where the option is taken: default records unchanged
        record["conflict_cuts"] = True
    if settings.threads != 1:
        record["threads"] = int(settings.threads)
    if settings.branching != "scip":  # only where the option is taken
        record["branching"] = settings.branching
    if settings.formulation != "big_m":  # only where the option is taken
        record["formulation"] = settings.formulation
    if settings.formulation == "auto":
        record["formulation_taken"] = formulation
    if settings.mode_counts:
        record["mode_counts"] = "auto" if settings.mode_counts == "auto" else True
    if settings.mode_counts == "auto":
        record["mode_counts_taken"] = counts
    if first_record is not None:  # only where the option is taken: default records unchanged
        record["first_point"] = settings.first_point
        record["first_point_time"] = float(settings.first_point_time)
        record["first_point_record"] = first_record
    return retrieve(
        system,
        task,
        coef,
        point,
        info,
        method=method,
        settings=record,
        plan_system=plan_system,
        plan_task=plan_task,
    )


def backed_off(coef: Coefficients, backoff: np.ndarray) -> Coefficients:
    """The input bounds moved inwards by `backoff` (N, nu).

    Raises:
        InfeasibleError: an interval is left empty (the message names the step and input).
    """
    lo, hi = coef.u_lo + backoff, coef.u_hi - backoff
    bad = np.argwhere(lo > hi)
    if bad.size:
        k, j = bad[0]
        raise InfeasibleError(
            f"feedback: the input chance constraints leave no input at step {k}, input {j} "
            f"(back-off {backoff[k, j]:.4g} on each side of [{coef.u_lo[k, j]:g}, "
            f"{coef.u_hi[k, j]:g}]); weaken the gains (a larger feedback R)"
        )
    return coef.replace(u_lo=lo, u_hi=hi)
