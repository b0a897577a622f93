r"""SCIP through PySCIPOpt directly, on cvxpy's public problem data, with a start solution,
a progress callback and the solve's history.

The route is public on both sides: `cvxpy.Problem.get_problem_data("SCIP")` gives the conic
data (the documented keys `c`, `A`, `b`, `dims`, `bool_vars_idx`, `int_vars_idx`,
`lower_bounds`, `upper_bounds`, and `param_prob`, whose `var_id_to_col` places each variable
of the problem in the stacked vector $x$, column-major); the model is made with PySCIPOpt's
own API (`addVar`, `addCons`, `createPartialSol`/`addSol`, an `Eventhdlr`), in the same order
as cvxpy's SCIP interface makes it, so SCIP's search is the same; the solution is written back
through `Variable.value`. Nothing here calls a private cvxpy method: a cvxpy upgrade that
changed the data's form would fail loudly (the returned point is checked against every
constraint of the MIQPCC, `check_point`), not silently.

Data convention (cvxpy's SCIP data): rows $[0, n_{eq})$ are $A_i x = b_i$, the next
$n_{ineq}$ rows $A_i x \le b_i$, then each second-order cone of size $m$ is
$t = b - A x$, $\|t_{1:}\| \le t_0$ (with $t$ as auxiliary variables, as cvxpy does).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..._errors import PlanningError

__all__ = ["INTEGRALITY_TOL", "Progress", "ScipRun", "solve_scip"]

#: the largest distance from an integer accepted in a binary variable of SCIP's point
INTEGRALITY_TOL = 1e-4


@dataclasses.dataclass(frozen=True)
class Progress:
    """A snapshot of a running solve: seconds, incumbent cost (inf: none yet, and
    `has_incumbent` False), dual bound (-inf: none yet), relative gap $|p - d| / |p|$ (inf
    where undefined). Through `solve_miqp` the seconds are the planner's (since the solve
    began) and the incumbent and bound the best of all its stages (`_carry`)."""

    elapsed: float
    incumbent: float
    bound: float
    gap: float

    @property
    def has_incumbent(self) -> bool:
        """Whether a feasible point is known (else `incumbent` is inf: none yet)."""
        return math.isfinite(self.incumbent)


@dataclasses.dataclass(frozen=True)
class ScipRun:
    """What one SCIP solve did: the model (for status and bounds), whether it has a point, the
    incumbents found `(seconds, cost)` in order, the dual bound's improvements
    `(seconds, bound)`, and whether SCIP accepted the start solution as its first incumbent.
    """

    model: Any
    has_point: bool
    incumbents: tuple[tuple[float, float], ...]
    bounds: tuple[tuple[float, float], ...]
    start_accepted: bool | None
    #: the best point's values by variable id (written into the variables unless restricted)
    raw: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)


def _gap(primal: float, dual: float) -> float:
    if not (np.isfinite(primal) and np.isfinite(dual)) or abs(primal) >= 1e19:
        return float("inf")
    diff = abs(primal - dual)
    if diff <= 1e-12 * max(1.0, abs(primal)):
        return 0.0
    return float(diff / abs(primal)) if primal != 0 else float("inf")


def scip_finite(value: float) -> float:
    """SCIP's +-1e20 (no solution, no bound) as +-inf: the one reading of SCIP's infinity
    (`_solvers`, `_carry`, `_race` call it)."""
    value = float(value)
    return value if abs(value) < 1e19 else float(np.copysign(np.inf, value))


def _event_handler(progress: Callable[[Progress], None] | None, every: float):
    """A PySCIPOpt event handler recording incumbents and bounds (and calling `progress` at
    most every `every` seconds, and at each new incumbent)."""
    from pyscipopt import SCIP_EVENTTYPE, Eventhdlr

    class _Recorder(Eventhdlr):
        def __init__(self):
            self.incumbents: list[tuple[float, float]] = []
            self.bounds: list[tuple[float, float]] = []
            self.last_report = -np.inf

        def eventinit(self):
            for kind in (
                SCIP_EVENTTYPE.BESTSOLFOUND,
                SCIP_EVENTTYPE.NODESOLVED,
                SCIP_EVENTTYPE.DUALBOUNDIMPROVED,
            ):
                self.model.catchEvent(kind, self)

        def eventexit(self):
            for kind in (
                SCIP_EVENTTYPE.BESTSOLFOUND,
                SCIP_EVENTTYPE.NODESOLVED,
                SCIP_EVENTTYPE.DUALBOUNDIMPROVED,
            ):
                self.model.dropEvent(kind, self)

        def eventexec(self, event):
            m = self.model
            now = float(m.getSolvingTime())
            new_sol = event.getType() == SCIP_EVENTTYPE.BESTSOLFOUND
            primal = scip_finite(m.getSolObjVal(m.getBestSol())) if m.getNSols() else np.inf
            if new_sol and np.isfinite(primal):
                self.incumbents.append((now, primal))
            dual = scip_finite(m.getDualbound())
            if np.isfinite(dual) and (not self.bounds or dual > self.bounds[-1][1]):
                self.bounds.append((now, dual))
            if progress is not None and (new_sol or now - self.last_report >= every):
                self.last_report = now
                progress(Progress(now, primal, dual, _gap(primal, dual)))
            return {}

    return _Recorder()


def _add_model(model, data: dict[str, Any]) -> list:
    """The variables and constraints of cvxpy's SCIP data in `model` (cvxpy's order)."""
    from pyscipopt import quicksum

    c = np.asarray(data["c"], dtype=np.float64)
    A = sp.csr_matrix(data["A"])
    b = np.asarray(data["b"], dtype=np.float64)
    dims = data["dims"]
    binary = {int(i) for i in data.get("bool_vars_idx", ())}
    integer = {int(i) for i in data.get("int_vars_idx", ())}
    lb, ub = data.get("lower_bounds"), data.get("upper_bounds")
    variables = []
    for n, obj in enumerate(c):
        lo: float | None
        hi: float | None
        if n in binary:
            vtype, lo, hi = "B", 0.0, 1.0
        else:
            vtype = "I" if n in integer else "C"
            lo = None if lb is None or not np.isfinite(lb[n]) else float(lb[n])
            hi = None if ub is None or not np.isfinite(ub[n]) else float(ub[n])
        variables.append(model.addVar(name=f"x_{n}", vtype=vtype, lb=lo, ub=hi, obj=float(obj)))

    def row(i: int):
        lo, hi = A.indptr[i], A.indptr[i + 1]
        return quicksum(
            float(a) * variables[j] for a, j in zip(A.data[lo:hi], A.indices[lo:hi], strict=True)
        )

    n_eq, n_le = int(dims.zero), int(dims.nonneg)
    for i in range(n_eq):
        if A.indptr[i + 1] > A.indptr[i]:
            model.addCons(row(i) == float(b[i]))
    for i in range(n_eq, n_eq + n_le):
        if A.indptr[i + 1] > A.indptr[i]:
            model.addCons(row(i) <= float(b[i]))
    start = n_eq + n_le
    for size in dims.soc:
        rows = range(start, start + int(size))
        t = [
            model.addVar(name=f"soc_t_{i}", vtype="C", lb=0 if k == 0 else None, ub=None, obj=0)
            for k, i in enumerate(rows)
        ]
        for k, i in enumerate(rows):
            model.addCons(t[k] == float(b[i]) - row(i))
        model.addCons(quicksum(v * v for v in t[1:]) <= t[0] * t[0])
        start += int(size)
    if dims.exp or dims.psd or getattr(dims, "p3d", ()):
        raise ValueError("solve_scip: only linear and second-order cone constraints")
    return variables


def _integral(data: dict[str, Any]) -> set[int]:
    return {int(i) for i in data.get("bool_vars_idx", ())} | {
        int(i) for i in data.get("int_vars_idx", ())
    }


def _columns(data: dict[str, Any]) -> dict[int, int]:
    return {int(k): int(v) for k, v in data["param_prob"].var_id_to_col.items()}


def solve_scip(
    problem: cp.Problem,
    *,
    time_limit: float | None,
    mip_gap: float,
    verbose: bool = False,
    warm: bool = False,
    options: dict[str, Any] | None = None,
    progress: Callable[[Progress], None] | None = None,
    progress_every: float = 0.5,
    restrict: tuple[cp.Variable, np.ndarray] | None = None,
    cuts: tuple[cp.Variable | cp.Parameter, tuple] | None = None,
    threads: int = 1,
    priorities: tuple[cp.Variable | cp.Parameter, np.ndarray] | None = None,
) -> ScipRun:
    r"""Solve `problem` (an MIQP made by `build`) with SCIP; write the point into its variables.

    Arguments:
        problem: a cvxpy problem with linear and second-order cone constraints.
        time_limit, mip_gap: SCIP's `limits/time` and `limits/gap`.
        verbose: SCIP's log on stdout.
        warm: the variables' current values are SCIP's start, a partial solution: SCIP's
            `completesol` heuristic fixes its integer values (the modes), re-optimises the
            continuous ones and completes the auxiliary variables; where that is feasible it
            is SCIP's first incumbent (`ScipRun.start_accepted`), at a cost no higher than the
            start's.
        options: `{"scip_params": {...}}` (SCIP parameters), `scip_emphasis` (a
            `SCIP_PARAMEMPHASIS` name), `scip_heuristics` (a `SCIP_PARAMSETTING` name), other
            keys are SCIP parameters too.
        progress: called with a `Progress` at each new incumbent and at most every
            `progress_every` seconds while SCIP solves nodes.

        restrict: `(variable, codes)` for a boolean variable: per entry 0 or 1 fixes it, -1
            relaxes it to [0, 1], 2 keeps it binary.
        cuts: `(variable, pairs)`: for a boolean matrix variable, each pair
            `((k, i, v), (l, j, w))` adds $\ell_{ki} + \ell_{lj} \le 1$ with the literal
            $\ell = z$ for value 1 and $1 - z$ for value 0 (`_conflicts`).
        threads: 1 runs `optimize`; more runs `solveConcurrent` with that many threads
            (SCIP's concurrent solvers race on copies of the problem with different settings
            and seeds, the first to finish wins; the start goes to every one). No event
            handler then: no progress, no history of incumbents and bounds.
        priorities: `(variable, priority)` for a boolean variable: SCIP's branching
            priority of each entry (integers, same shape; SCIP branches on the fractional
            variables of the highest priority first; the default is 0 for all).

    Returns:
        A `ScipRun`; the variables hold the best point where `has_point`.
    """
    from pyscipopt import SCIP_PARAMEMPHASIS, SCIP_PARAMSETTING, Model

    data, _, _ = problem.get_problem_data(cp.SCIP)
    model = Model()
    model.hideOutput(not verbose)
    variables = _add_model(model, data)
    opts = dict(options or {})
    emphasis = opts.pop("scip_emphasis", None)
    heuristics = opts.pop("scip_heuristics", None)
    if emphasis is not None:
        model.setEmphasis(getattr(SCIP_PARAMEMPHASIS, str(emphasis).upper()))
    if heuristics is not None:
        model.setHeuristics(getattr(SCIP_PARAMSETTING, str(heuristics).upper()))
    params: dict[str, Any] = {"limits/gap": float(mip_gap)}
    if time_limit is not None:
        params["limits/time"] = float(time_limit)
    params.update(opts.pop("scip_params", {}))  # the caller's parameters win
    params.update(opts)
    try:
        model.setParams(params)
    except KeyError as err:
        raise ValueError(f"SCIP parameters {sorted(params)}: {err}") from None

    columns = _columns(data)
    if cuts is not None:
        var, pairs = cuts
        rows = var.shape[0]

        def literal(k: int, i: int, v: int):
            column = variables[columns[var.id] + k + rows * i]  # column-major
            return column if v == 1 else 1 - column

        for (k, i, v), (l, j, w) in pairs:
            model.addCons(
                literal(k, i, v) + literal(l, j, w) <= 1, name=f"conflict_{k}_{i}_{l}_{j}"
            )
    if priorities is not None and priorities[0].id in columns:  # (a fixed z: no columns)
        var, prio = priorities
        for k, value in enumerate(np.asarray(prio).ravel(order="F")):
            model.chgVarBranchPriority(variables[columns[var.id] + k], int(value))
    if restrict is not None:
        var, codes = restrict
        flat = np.asarray(codes).ravel(order="F")
        for k, code in enumerate(flat):
            column = variables[columns[var.id] + k]
            if code == -1:
                model.chgVarType(column, "C")
            elif code in (0, 1):
                model.chgVarLb(column, float(code))
                model.chgVarUb(column, float(code))
    start: dict[int, float] = {}
    if warm:
        for var in problem.variables():
            if var.value is None or var.id not in columns:
                continue
            values = np.asarray(var.value, dtype=np.float64).ravel(order="F")
            col = columns[var.id]
            start.update({col + k: float(v) for k, v in enumerate(values) if np.isfinite(v)})
    if start:
        sol = model.createPartialSol()
        for col, given in start.items():
            model.setSolVal(sol, variables[col], given)
        model.addSol(sol)

    recorder = _event_handler(progress, progress_every)
    if threads == 1:
        model.includeEventhdlr(recorder, "sdlcs_progress", "incumbents, bounds and progress")
        model.optimize()
    else:
        # no Python event handler in a concurrent solve: SCIP's solver threads would call
        # back into Python (a process running threads=2 with it died twice of a segfault)
        model.setParams({"parallel/maxnthreads": threads, "parallel/minnthreads": threads})
        model.solveConcurrent()
    has_point = model.getNSols() > 0
    start_accepted = None
    if start:
        start_accepted = _first_is_start(model, variables, start, _integral(data))
    raw: dict[int, np.ndarray] = {}
    if has_point:
        best = model.getBestSol()
        x = np.array([model.getSolVal(best, v) for v in variables[: len(data["c"])]])
        for var in problem.variables():
            if var.id in columns:
                col = columns[var.id]
                value = x[col : col + var.size].reshape(var.shape, order="F")
                raw[var.id] = value
                if restrict is not None:
                    continue  # relaxed binaries are not cvxpy values: `raw` only
                if var.attributes["boolean"] or var.attributes["integer"]:
                    # SCIP accepts integrality within its tolerance; cvxpy takes exact
                    # integers (the modes are checked integral to 1e-4 first)
                    worst = float(np.abs(value - np.round(value)).max(initial=0.0))
                    if worst > INTEGRALITY_TOL:
                        raise PlanningError(
                            f"SCIP returned non-integral values of {var.name()} (max {worst:.3g})"
                        )
                    value = np.round(value)
                var.value = value
    return ScipRun(
        model=model,
        has_point=has_point,
        incumbents=tuple(recorder.incumbents),
        bounds=tuple(recorder.bounds),
        start_accepted=start_accepted,
        raw=raw,
    )


def _first_is_start(model, variables, start: dict[int, float], integral: set[int]) -> bool:
    """Whether SCIP's earliest stored solution has the start's integer values (the modes).

    SCIP completes a partial solution with its `completesol` heuristic: the integer values
    are fixed, the continuous ones re-optimised around the values given, so the completed
    point keeps the start's modes at a cost no higher than the start's.
    """
    sols = model.getSols()
    given = [(col, value) for col, value in start.items() if col in integral]
    if not sols or not given:
        return False
    first = min(sols, key=model.getSolTime)
    return all(abs(model.getSolVal(first, variables[col]) - value) <= 0.5 for col, value in given)
