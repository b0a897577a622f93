r"""The paper's MIQPCC as a thin cvxpy layer: build -> solve -> retrieve.

$$\min \sum_{k=0}^{N-1} \bar x_k^\top Q \bar x_k + u_k^\top R u_k$$
subject to $\bar x_0 = x_0$, $\bar x_{k+1} = A\bar x_k + Bu_k + C\lambda_{k+1} + g$,
$u_k \in \mathcal U$, $\lambda \le \lambda_u$, $a_l^\top\bar x_k \le b_l - \alpha_l\kappa_{l,k}$
and, per (k, i), $0 \le \lambda \le M_\lambda z$,
$\zeta\psi z + (\epsilon + \eta\psi)(1 - z) \le \bar y \le (\epsilon - \zeta\psi) z + M_y(1-z)$
with $\bar y_{k+1} = D\bar x_k + Eu_k + F\lambda_{k+1} + h$ and one binary $z = z_0$
(True = contact; $z_1 = 1 - z$).

Layered like a cvxpy reduction: `build(system, task, coef)` returns `(problem, handles)`;
`solve(problem, ...)` runs an explicit solver and maps `problem.status`; `read_point` reads
the handles, `polish` re-solves the rounded modes' QP, and `retrieve` checks the point
against every constraint and returns the `Plan`.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from typing import Any

import cvxpy as cp
import numpy as np

from .._errors import InfeasibleError, NoIncumbentError, PlanningError, SolverMissingError
from .._lcs import SDLCS, psd_factor
from .._plan import Plan
from .._task import Task
from ._coefficients import CONTACT_FORMS, Coefficients, coefficients, with_cost_cutoff
from ._precheck import Diagnosis, precheck
from ._propagate import propagate_covariance_along_modes
from ._scip import WarmSCIP
from ._tighten import tighten as tighten_bounds

#: The planner's state covariance: the paper's (lambda deterministic), or propagated along the
#: plan's own contact modes (the contact forces' response to the state; re-planned to a fixed
#: point of the modes).
SIGMA_X_MODES = ("paper", "modes")

__all__ = [
    "Handles",
    "MIQP_SOLVERS",
    "SolveInfo",
    "build",
    "check_point",
    "constraint_violation",
    "plan_miqpcc",
    "plan_nominal",
    "polish",
    "read_point",
    "retrieve",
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

#: feasibility tolerance of the check on the returned point (SCIP's feastol is 1e-6).
CHECK_TOL = 1e-5


@dataclasses.dataclass(frozen=True)
class Handles:
    """The cvxpy variables and expressions of one built problem."""

    x: cp.Variable  # (N+1, nx)
    u: cp.Variable  # (N, nu)
    lam: cp.Variable  # (N, nc), row k is lambda_{k+1}
    z: cp.Variable | cp.Parameter  # (N, nc) boolean, True = contact (a Parameter if fixed)
    y: cp.Expression  # (N, nc), row k is ybar_{k+1}
    coef: Coefficients


def _quadratic(v: cp.Expression, M: np.ndarray) -> tuple[cp.Expression, list]:
    r"""$\sum_k v_k^\top M v_k$ as a sum of elementwise squares (separable for the MIP solver).

    A sum of small cones gives the branch-and-bound one outer approximation per term, and
    separate squares keep cvxpy's bound propagation away from $\infty \cdot 0$.
    """
    if not np.any(M):
        return cp.Constant(0.0), []
    if np.count_nonzero(M - np.diag(np.diag(M))) == 0:
        d = np.diag(M)
        keep = np.flatnonzero(d > 0)
        scaled = cp.multiply(v[:, keep], np.broadcast_to(np.sqrt(d[keep]), (v.shape[0], keep.size)))
        return cp.sum(cp.square(scaled)), []
    L = psd_factor(M)
    w = cp.Variable((v.shape[0], L.shape[1]))
    return cp.sum(cp.square(w)), [w == v @ L]


def build(
    system: SDLCS, task: Task, coef: Coefficients, *, modes: np.ndarray | None = None
) -> tuple[cp.Problem, Handles]:
    """The MIQPCC as a cvxpy problem, with its handles.

    Arguments:
        system, task: the problem (the nominal matrices of `system` are used).
        coef: the deterministic-equivalent constants (`coefficients`, possibly tightened).
        modes: `(N, nc)` bool; if given, z is fixed to it and the problem is the convex QP of
            that mode sequence (used to polish the MIP solver's point).

    Returns:
        `(problem, handles)`.
    """
    m = system.nominal.as_dict()
    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    x = cp.Variable((N + 1, nx), name="x")
    u = cp.Variable((N, nu), name="u")
    lam = cp.Variable((N, nc), name="lambda")
    if modes is None:
        z = cp.Variable((N, nc), boolean=True, name="z")
    else:
        z = cp.Parameter((N, nc), name="z", value=np.asarray(modes, dtype=np.float64))
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + np.broadcast_to(m["h"], (N, nc))
    lambda_u = np.broadcast_to(np.asarray(task.lambda_u, dtype=np.float64), (N, nc))
    cons = [
        x[0] == np.asarray(task.x0, dtype=np.float64),
        x[1:]
        == x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + np.broadcast_to(m["g"], (N, nx)),
        lam >= 0,
        lam <= lambda_u,
        lam <= cp.multiply(coef.lam_big, z),
        y >= cp.multiply(coef.contact_lo, z) + cp.multiply(coef.free_lo, 1 - z),
        y <= cp.multiply(coef.contact_hi, z) + cp.multiply(coef.y_big, 1 - z),
    ]
    for l in range(coef.G.shape[0]):
        steps = np.flatnonzero(coef.active[l])
        cons.append(x[steps] @ coef.G[l] <= coef.state_rhs[l, steps])
    for j in range(nu):
        hi = np.flatnonzero(np.isfinite(coef.u_hi[:, j]))
        lo = np.flatnonzero(np.isfinite(coef.u_lo[:, j]))
        if hi.size:
            cons.append(u[hi, j] <= coef.u_hi[hi, j])
        if lo.size:
            cons.append(u[lo, j] >= coef.u_lo[lo, j])
    for value in (0, 1):
        mask = (coef.forced == value).astype(np.float64)
        if mask.any() and modes is None:
            cons.append(cp.multiply(mask, z) == value * mask)
    cost_x, extra_x = _quadratic(x[:-1], np.asarray(task.Q, dtype=np.float64))
    cost_u, extra_u = _quadratic(u, np.asarray(task.R, dtype=np.float64))
    problem = cp.Problem(cp.Minimize(cost_x + cost_u), cons + extra_x + extra_u)
    return problem, Handles(x=x, u=u, lam=lam, z=z, y=y, coef=coef)


@dataclasses.dataclass(frozen=True)
class SolveInfo:
    """What the solver reported: status ("optimal", "time_limit", ...), gap, seconds."""

    status: str
    gap: float
    solve_time: float
    solver: str
    nodes: int | None = None
    dual_bound: float | None = None


def _solver_options(name: str, time_limit: float | None, mip_gap: float) -> dict[str, Any]:
    if name == "SCIP":
        params: dict[str, Any] = {"limits/gap": float(mip_gap)}
        if time_limit is not None:
            params["limits/time"] = float(time_limit)
        return {"scip_params": params}
    if name in ("GUROBI", "COPT"):
        key = "MIPGap" if name == "GUROBI" else "RelGap"
        opts = {key: float(mip_gap)}
        if time_limit is not None:
            opts["TimeLimit"] = float(time_limit)
        return opts
    if name == "CPLEX":
        params = {"mip.tolerances.mipgap": float(mip_gap)}
        if time_limit is not None:
            params["timelimit"] = float(time_limit)
        return {"cplex_params": params}
    if name == "MOSEK":
        params = {"MSK_DPAR_MIO_TOL_REL_GAP": float(mip_gap)}
        if time_limit is not None:
            params["MSK_DPAR_MIO_MAX_TIME"] = float(time_limit)
        return {"mosek_params": params}
    if name == "XPRESS":
        opts = {"miprelstop": float(mip_gap)}
        if time_limit is not None:
            opts["timelimit"] = float(time_limit)
        return opts
    return {}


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


def _scip_status(model) -> tuple[str, float, int | None, float, float]:
    """(plan status, relative gap, nodes, primal bound, dual bound) of a solved SCIP model.

    "gaplimit" means the gap reached `limits/gap` (= `mip_gap`): reported as "optimal".
    """
    scip_status = model.getStatus()
    status = {
        "optimal": "optimal",
        "gaplimit": "optimal",
        "timelimit": "time_limit",
        "infeasible": "infeasible",
        "unbounded": "unbounded",
        "inforunbd": "infeasible_or_unbounded",
        "nodelimit": "node_limit",
        "totalnodelimit": "node_limit",
        "userinterrupt": "interrupted",
    }.get(scip_status, scip_status)
    nodes = int(model.getNNodes())
    if model.getNSols() == 0:
        return status, float("inf"), nodes, float("inf"), float(model.getDualbound())
    primal, dual = float(model.getPrimalbound()), float(model.getDualbound())
    return status, relative_gap(primal, dual), nodes, primal, dual


def solve(
    problem: cp.Problem,
    *,
    solver: str = "SCIP",
    time_limit: float | None = None,
    mip_gap: float = 1e-4,
    verbose: bool = False,
    warm: bool = False,
    options: dict[str, Any] | None = None,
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
        options: passed to `problem.solve` (merged with the time/gap settings; for SCIP, a
            `scip_params` dict is merged with the limits).

    Returns:
        A `SolveInfo`. The caller reads `problem.status` for the point's availability.
    """
    name = check_solver(solver)
    kwargs = _solver_options(name, time_limit, mip_gap)
    for key, value in (options or {}).items():
        if isinstance(value, dict) and isinstance(kwargs.get(key), dict):
            kwargs[key] = {**kwargs[key], **value}
        else:
            kwargs[key] = value
    start = time.perf_counter()
    scip = WarmSCIP() if name == "SCIP" else None
    with warnings.catch_warnings():
        # cvxpy warns when a solver stops at a limit with an incumbent; the plan records it.
        warnings.filterwarnings(
            "ignore", message="Solution may be inaccurate", category=UserWarning
        )
        try:
            problem.solve(
                solver=scip if scip is not None else name,
                warm_start=warm,
                verbose=verbose,
                **kwargs,
            )
        except cp.error.SolverError as err:
            model = scip.last_model if scip is not None else None
            if model is None or model.getNSols() > 0:
                raise PlanningError(f"{name} failed: {err}") from err
            # SCIP stopped without a solution (a limit, or it proved infeasibility)
            status, gap, nodes, primal, dual = _scip_status(model)
            return SolveInfo(
                status=status,
                gap=gap,
                solve_time=float(model.getSolvingTime()),
                solver=name,
                nodes=nodes,
                dual_bound=dual,
            )
    wall = time.perf_counter() - start
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else wall
    dual = None
    if scip is not None:
        status, gap, nodes, _, dual = _scip_status(scip.last_model)
    else:
        status = {
            cp.OPTIMAL: "optimal",
            cp.OPTIMAL_INACCURATE: "time_limit" if time_limit is not None else "inaccurate",
            cp.INFEASIBLE: "infeasible",
            cp.UNBOUNDED: "unbounded",
        }.get(problem.status, str(problem.status))
        gap = _generic_gap(problem, status, mip_gap)
        nodes = None
    return SolveInfo(
        status=status, gap=gap, solve_time=solve_time, solver=name, nodes=nodes, dual_bound=dual
    )


def _generic_gap(problem: cp.Problem, status: str, mip_gap: float) -> float:
    """The final gap where the solver exposes it; else the requested gap for "optimal"."""
    extra = problem.solver_stats.extra_stats if problem.solver_stats else None
    for attr in ("MIPGap", "mip_gap", "RelGap"):
        value = getattr(extra, attr, None)
        if isinstance(value, (int, float)):
            return float(value)
    return float(mip_gap) if status == "optimal" else float("inf")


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


def polish(
    system: SDLCS, task: Task, coef: Coefficients, modes: np.ndarray, *, solver: str = "CLARABEL"
) -> dict[str, Any] | None:
    r"""Re-solve the convex QP of a fixed mode sequence: an exactly feasible point.

    A MIP solver accepts $z$ within its integrality tolerance (SCIP: $10^{-6}$), so a big-M row
    can leak $10^{-6} M$ ($10^{-4}$ at $M = 100$). Fixing the rounded modes and solving the QP
    returns the best point of that mode sequence to the QP solver's accuracy.

    Returns:
        `{"u", "x", "lam", "z", "objective"}`, or None where the QP is not solved to optimality.
    """
    problem, h = build(system, task, coef, modes=modes)
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if problem.status != cp.OPTIMAL or h.u.value is None:
        return None
    return {
        "u": np.asarray(h.u.value),
        "x": np.asarray(h.x.value),
        "lam": np.asarray(h.lam.value),
        "z": np.asarray(modes, dtype=bool),
        "objective": float(problem.value),
    }


def read_point(problem: cp.Problem, handles: Handles, info: SolveInfo) -> dict[str, Any]:
    """The solver's point `{"u", "x", "lam", "z", "objective"}` (z rounded, checked integral).

    Raises:
        PlanningError: no point, non-finite values or non-integral modes.
    """
    values = [handles.u.value, handles.x.value, handles.lam.value, handles.z.value]
    if any(v is None for v in values) or not all(np.all(np.isfinite(v)) for v in values):
        raise PlanningError(f"{info.solver} returned status {info.status!r} without a point")
    u, x, lam, zv = (np.asarray(v, dtype=np.float64) for v in values)
    z = zv > 0.5
    if np.abs(zv - z).max(initial=0.0) > 1e-4:
        worst = float(np.abs(zv - z).max())
        raise PlanningError(f"{info.solver} returned non-integral modes (max {worst:.3g})")
    return {"u": u, "x": x, "lam": lam, "z": z, "objective": float(problem.value)}


def check_point(
    system: SDLCS, task: Task, coef: Coefficients, point: dict[str, Any], solver: str = ""
) -> None:
    """Raise `PlanningError` where `point` violates a constraint by more than `CHECK_TOL`."""
    viol = constraint_violation(
        system, task, coef, point["u"], point["x"], point["lam"], point["z"]
    )
    scale = max(
        1.0,
        float(np.abs(point["lam"]).max(initial=0.0)),
        float(np.abs(point["u"]).max(initial=0.0)),
    )
    bad = {k: v for k, v in viol.items() if v > CHECK_TOL * scale}
    if bad:
        raise PlanningError(
            f"{solver} returned a point that violates "
            + ", ".join(f"{k} by {v:.3g}" for k, v in bad.items())
        )
    if not np.isfinite(point["objective"]):
        raise PlanningError(f"{solver} returned a non-finite objective {point['objective']}")


def retrieve(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    point: dict[str, Any],
    info: SolveInfo,
    *,
    method: str,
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
        u=point["u"],
        x=point["x"],
        lam=np.clip(point["lam"], 0.0, None),
        z=point["z"],
        Sigma_x=coef.Sigma_x,
        psi=coef.psi,
        objective=point["objective"],
        status=info.status,
        gap=info.gap,
        solve_time=info.solve_time,
        solver=info.solver,
        settings=settings,
    )


def _infeasible(diagnosis: Diagnosis, why: str) -> InfeasibleError:
    summary = diagnosis.summary() if diagnosis else ""
    message = why + (f"\n{summary}" if summary else "")
    return InfeasibleError(message, diagnosis=diagnosis.messages)


def _cost(task: Task, x: np.ndarray, u: np.ndarray) -> float:
    Q, R = np.asarray(task.Q), np.asarray(task.R)
    return float(np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u))


def _incumbent_from_plan(
    system: SDLCS, task: Task, coef: Coefficients, plan: Plan
) -> dict[str, Any] | None:
    """A given plan as a start point, where it is feasible for this problem (else None)."""
    point = {
        "u": np.asarray(plan.u, dtype=np.float64),
        "x": np.asarray(plan.x, dtype=np.float64),
        "lam": np.asarray(plan.lam, dtype=np.float64),
        "z": np.asarray(plan.z, dtype=bool),
    }
    if point["u"].shape != (task.horizon, system.nu) or point["lam"].shape != coef.psi.shape:
        return None
    point["objective"] = _cost(task, point["x"], point["u"])
    try:
        check_point(system, task, coef, point)
    except PlanningError:
        return None
    return point


def _plan(
    system: SDLCS,
    task: Task,
    *,
    method: str,
    solver: str,
    time_limit: float | None,
    mip_gap: float,
    tighten: bool,
    tighten_rounds: int,
    warm_start: bool | Plan,
    warm_start_time: float,
    contact: str,
    polish_with: str | None,
    verbose: bool,
    options: dict[str, Any],
    plan_system: SDLCS | None = None,
    plan_task: Task | None = None,
    Sigma_x: np.ndarray | None = None,
) -> Plan:
    if contact not in CONTACT_FORMS:
        raise ValueError(f"contact: expected one of {CONTACT_FORMS}, got {contact!r}")
    if time_limit is not None and not time_limit > 0:
        raise ValueError(f"time_limit: expected a positive number of seconds, got {time_limit!r}")
    if not 0 <= mip_gap < 1:
        raise ValueError(f"mip_gap: expected a relative gap in [0, 1), got {mip_gap!r}")
    if not (isinstance(warm_start, (bool, Plan))):
        raise TypeError(f"warm_start: expected True, False or a Plan, got {type(warm_start)}")
    name = check_solver(solver)
    t_start = time.perf_counter()

    # 1. constants and the Lemma-1 pre-check: no solver has run yet
    coef = coefficients(system, task, contact=contact, Sigma_x=Sigma_x)
    diagnosis = precheck(system, task, coef=coef)
    if diagnosis.infeasible:
        raise _infeasible(diagnosis, "the MIQPCC is infeasible (pre-check, Lemma 1)")
    coef = coef.replace(forced=diagnosis.forced)

    lp_count = 0

    def tightened(c: Coefficients) -> Coefficients:
        nonlocal lp_count
        if not tighten:
            return c
        c, stats = tighten_bounds(system, task, c, rounds=tighten_rounds)
        lp_count += stats["lp_count"]
        if stats["relaxation_infeasible"]:
            raise _infeasible(
                diagnosis,
                "the MIQPCC is infeasible: its LP relaxation (with the modes the pre-check "
                "forced) has no feasible point",
            )
        if stats["infeasible"]:
            k, i, _ = stats["impossible"][-1]
            raise _infeasible(
                diagnosis,
                "the MIQPCC is infeasible: its LP relaxation admits neither mode at step "
                f"{k}, channel {system.contact_names[i]}",
            )
        return c

    # 2. bound tightening (LPs over the relaxation; still no MIP solver)
    coef = tightened(coef)
    stages: list[dict[str, Any]] = []
    solver_time = 0.0

    def run(c: Coefficients, limit: float | None, start: dict | None, gap: float):
        nonlocal solver_time
        problem, handles = build(system, task, c)
        if start is not None:
            for var, key in ((handles.u, "u"), (handles.x, "x"), (handles.lam, "lam")):
                var.value = start[key]
            handles.z.value = start["z"].astype(np.float64)
        info = solve(
            problem,
            solver=name,
            time_limit=limit,
            mip_gap=gap,
            verbose=verbose,
            warm=start is not None,
            options=options,
        )
        solver_time += info.solve_time
        stages.append(
            {
                "time": info.solve_time,
                "status": info.status,
                "gap": info.gap if np.isfinite(info.gap) else None,
                "warm": start is not None,
            }
        )
        if info.status in ("infeasible", "infeasible_or_unbounded"):
            raise _infeasible(diagnosis, f"{name}: the MIQPCC is infeasible ({info.status})")
        has_point = problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and (
            handles.u.value is not None
        )
        point = read_point(problem, handles, info) if has_point else None
        return info, point

    def finish(c: Coefficients, point: dict[str, Any]) -> dict[str, Any]:
        """The polished point of the modes (exactly feasible; its cost can exceed the solver's
        by what the big-M leak bought); the solver's own point where polishing fails."""
        if polish_with is not None:
            polished = polish(system, task, c, point["z"], solver=polish_with)
            if polished is not None:
                return polished
        return point

    def remaining() -> float | None:
        return None if time_limit is None else max(time_limit - solver_time, 1e-3)

    # 3. solve: a short first solve gives an incumbent; its cost bounds the inputs of every
    # optimum, which tightens the big-M further; the second solve starts from the incumbent.
    incumbent = None
    used_plan = False
    info = None
    point = None
    if isinstance(warm_start, Plan):
        incumbent = _incumbent_from_plan(system, task, coef, warm_start)
        used_plan = incumbent is not None
    elif warm_start:
        first = warm_start_time if time_limit is None else min(warm_start_time, time_limit)
        info, point = run(coef, first, None, mip_gap)
        if point is not None:
            point = finish(coef, point)
            incumbent = None if info.status == "optimal" else point
    out_of_time = time_limit is not None and solver_time >= time_limit
    if incumbent is not None and not out_of_time:
        coef = tightened(with_cost_cutoff(coef, task, incumbent["objective"]))
        info, found = run(coef, remaining(), incumbent, mip_gap)
        point = finish(coef, found) if found is not None else incumbent
    elif point is None and not out_of_time:
        info, point = run(coef, remaining(), None, mip_gap)
        point = finish(coef, point) if point is not None else None
    if point is None:
        if info is not None and info.status == "time_limit":
            raise NoIncumbentError(
                f"{name} reached the time limit ({time_limit} s) without a feasible point; "
                "raise time_limit"
            )
        raise PlanningError(f"{name} ended with status {info.status if info else None!r}")
    gap = info.gap
    if info.dual_bound is not None and abs(info.dual_bound) < 1e19:
        # the gap of the point returned (its polished cost against the final dual bound)
        gap = relative_gap(point["objective"], max(min(info.dual_bound, point["objective"]), 0.0))
    info = dataclasses.replace(info, solve_time=solver_time, gap=gap)
    settings = {
        "sigma_y": task.sigma_y,
        "sigma_x": "paper" if Sigma_x is None else "given",
        "big_m": "tightened" if tighten else "constant",
        "big_m_value": task.big_m,
        "tighten": bool(tighten),
        "tighten_rounds": int(tighten_rounds) if tighten else 0,
        "tighten_lps": int(lp_count),
        "forced_modes": int(np.count_nonzero(coef.forced >= 0)),
        "warm_start": "plan" if isinstance(warm_start, Plan) else bool(warm_start),
        "warm_start_used": bool(used_plan or len(stages) > 1),
        "warm_start_time": float(warm_start_time),
        "cost_cutoff": coef.cost_cutoff,
        "contact": contact,
        "polish": polish_with,
        "time_limit": None if time_limit is None else float(time_limit),
        "mip_gap": float(mip_gap),
        "solver_options": json.loads(json.dumps(options, default=str)),
        "stages": stages,
        "nodes": info.nodes,
        "dual_bound": None if info.dual_bound is None else float(info.dual_bound),
        "planner_time": float(time.perf_counter() - t_start),
        "uncertainty": "removed" if method == "nominal" else "as modelled",
    }
    return retrieve(
        system,
        task,
        coef,
        point,
        info,
        method=method,
        settings=settings,
        plan_system=plan_system,
        plan_task=plan_task,
    )


_COMMON_DOC = r"""
    Arguments:
        system: the SDLCS.
        task: the task; `task.sigma_y` picks the reading of $\Sigma_y$.
        solver: a cvxpy MIQP solver ("SCIP", default; "GUROBI", "CPLEX", ... if installed).
        time_limit: solver seconds in all (None: no limit); at the limit the best point found
            is returned with its gap (status "time_limit"), or `NoIncumbentError` if none.
        mip_gap: the relative gap at which the solver stops (status "optimal").
        tighten: replace the constant big-M by valid per-(k, i) bounds from the LP relaxation
            (same optimum, tighter relaxation); False keeps the paper's constant M.
        tighten_rounds: LP rounds of the tightening.
        warm_start: True: a first solve of at most `warm_start_time` seconds; if it does not
            prove optimality, its incumbent's cost bounds the inputs of every optimum
            ($u_k^\top R u_k \le J$), the big-M is tightened again and a second solve starts
            from the incumbent. A `Plan`: its point (where feasible here) is the incumbent.
            False: one solve.
        warm_start_time: seconds of the first solve.
        contact: "paper" (contact keeps $\bar y \in [\zeta\psi, \epsilon - \zeta\psi]$) or
            "lcp" (contact keeps $\bar y = 0$, what the exact LCP gives noise-free, so that the
            noise-free replay follows the plan; the contact mode's chance constraint is
            dropped, the no-contact mode keeps its margin).
        polish: a QP solver that re-solves the final mode sequence's QP (an exactly feasible
            point; big-M rows leak within the MIP solver's integrality tolerance); None keeps
            the MIP solver's point.
        verbose: the solver's log.
        options: passed to `cvxpy.Problem.solve` (e.g. `scip_params={...}`).
"""


_SIGMA_X_DOC = r"""
        sigma_x: "paper" (default): the paper's state covariance, which treats $\lambda$ as
            deterministic (assumption 2). "modes": the covariance along the plan's own contact
            modes, with the contact forces' response to the state
            (`propagate_covariance_along_modes`); the problem is re-solved with it until the
            modes repeat (the covariance depends on the modes, so this is a fixed point, not
            one MIQP). It keeps the plan's promise where the paper's covariance is too narrow:
            with `contact="lcp"`, the cartpole at Delta = 0.02 gives 0.045 with "paper" and
            1.2e-4 with "modes" (docs/planner.md). It is a linearisation in the planned
            modes: for stiff contacts whose samples switch modes (the dual manipulators) it
            over-predicts the spread and can make the problem infeasible. Each re-plan gets
            `time_limit`; the plan's `solve_time` is their sum, `settings["sigma_x_iterations"]`
            their count, and `settings["sigma_x_paper_steps"]` the steps whose contact set
            has a singular F (sticking friction), where the paper's propagation is kept.
        sigma_x_iterations: the most re-plans; `PlanningError` if the modes have not settled.
"""


def plan_miqpcc(
    system: SDLCS,
    task: Task,
    *,
    solver: str = "SCIP",
    time_limit: float | None = None,
    mip_gap: float = 1e-4,
    tighten: bool = True,
    tighten_rounds: int = 2,
    warm_start: bool | Plan = True,
    warm_start_time: float = 0.25,
    contact: str = "paper",
    polish: str | None = "CLARABEL",
    verbose: bool = False,
    sigma_x: str = "paper",
    sigma_x_iterations: int = 5,
    **options,
) -> Plan:
    if sigma_x not in SIGMA_X_MODES:
        raise ValueError(f"sigma_x: expected one of {SIGMA_X_MODES}, got {sigma_x!r}")
    if isinstance(sigma_x_iterations, bool) or not (
        isinstance(sigma_x_iterations, int) and sigma_x_iterations >= 1
    ):
        raise ValueError(
            f"sigma_x_iterations: expected a positive integer, got {sigma_x_iterations!r}"
        )
    common = dict(
        method="miqpcc",
        solver=solver,
        time_limit=time_limit,
        mip_gap=mip_gap,
        tighten=tighten,
        tighten_rounds=tighten_rounds,
        warm_start=warm_start,
        warm_start_time=warm_start_time,
        contact=contact,
        polish_with=polish,
        verbose=verbose,
        options=options,
    )
    plans = [_plan(system, task, **common)]
    if sigma_x == "paper":
        return plans[0]
    # "modes": re-plan with the covariance along the last plan's modes until they repeat
    for iteration in range(1, sigma_x_iterations + 1):
        Sx, fallback = propagate_covariance_along_modes(
            system, task, plans[-1].z, return_fallback=True
        )
        plans.append(_plan(system, task, Sigma_x=Sx, **common))
        if np.array_equal(plans[-1].z, plans[-2].z):
            times = [float(p.solve_time) for p in plans]
            settings = {
                **plans[-1].settings,
                "sigma_x": "modes",
                "sigma_x_iterations": iteration,
                "sigma_x_paper_steps": fallback,
                "sigma_x_solve_times": times,
            }
            return plans[-1].replace(solve_time=sum(times), settings=settings)
    changed = [int(np.count_nonzero(b.z != a.z)) for a, b in zip(plans, plans[1:], strict=False)]
    raise PlanningError(
        f"sigma_x='modes': the plan's contact modes did not settle in {sigma_x_iterations} "
        f"re-plans (modes changed per re-plan: {changed}); raise sigma_x_iterations or use "
        "sigma_x='paper'"
    )


plan_miqpcc.__doc__ = (
    r"""Plan with the paper's MIQPCC.
"""
    + _COMMON_DOC.rstrip("\n")
    + _SIGMA_X_DOC
    + r"""
    Returns:
        A `Plan` with method "miqpcc"; `plan.settings` records every setting above, the
        number of tightening LPs, the forced modes, each solver stage and the planner's wall
        time.

    Raises:
        InfeasibleError: the pre-check (before any solver runs), the LP relaxation or the
            solver proved the problem infeasible; `err.diagnosis` lists the pre-check's
            findings.
        SolverMissingError: `solver` is not installed or cannot take an MIQP.
        NoIncumbentError: the time limit passed before any feasible point was found.
"""
)


def plan_nominal(
    system: SDLCS,
    task: Task,
    *,
    solver: str = "SCIP",
    time_limit: float | None = None,
    mip_gap: float = 1e-4,
    tighten: bool = True,
    tighten_rounds: int = 2,
    warm_start: bool | Plan = True,
    warm_start_time: float = 0.25,
    contact: str = "paper",
    polish: str | None = "CLARABEL",
    verbose: bool = False,
    **options,
) -> Plan:
    nx = system.nx
    return _plan(
        system.deterministic(),
        task.replace(Sigma0=np.zeros((nx, nx))),
        method="nominal",
        solver=solver,
        time_limit=time_limit,
        mip_gap=mip_gap,
        tighten=tighten,
        tighten_rounds=tighten_rounds,
        warm_start=warm_start,
        warm_start_time=warm_start_time,
        contact=contact,
        polish_with=polish,
        verbose=verbose,
        options=options,
        plan_system=system,
        plan_task=task,
    )


plan_nominal.__doc__ = (
    r"""The deterministic (noise-free) contact-implicit plan: the MIQPCC without uncertainty.

    The same problem as `plan_miqpcc` on `system.deterministic()` with $\Sigma_0 = 0$: then
    $\psi = \kappa = 0$, contact keeps $0 \le \bar y \le \epsilon$ and no contact
    $\bar y \ge \epsilon$. The plan is stored with the real `system` and `task` so that a
    verifier judges it under the real uncertainty (its `Sigma_x` and `psi` are the zeros it
    was planned with).
"""
    + _COMMON_DOC
    + r"""
    Returns:
        A `Plan` with method "nominal".
"""
)
