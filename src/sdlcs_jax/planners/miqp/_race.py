r"""`race=(...)`: several SCIP runs with different settings, each in its own OS process, on
the same MIQP; the first proof wins.

Each run is a job for a worker process (`python -m sdlcs_jax.planners.miqp._race_child`)
that builds the problem from plain data (`_problem_data`: numbers, arrays, option strings;
no pickle, no plan file), runs `solve_miqp` with its run's settings (`RACE_SETTINGS`) and
reports its progress and its plan as JSON lines. The workers are kept between races, idle
and blocked on their stdin (a fresh process pays its imports and JAX compilations, a few
seconds, once; `_race_pool.py`); `shutdown_race_workers` ends them, and they end with this
process. The parent:

- stops the race (SIGINT: SCIP ends its solve and the child still reports its point; SIGKILL
  after `GRACE` seconds) as soon as one run proves its point within `mip_gap` (status
  "optimal"; "gap_unverified" proves nothing), or the best incumbent of all runs is within
  `mip_gap` of the best bound of all runs;
- stops it at the time limit (each run has the MIQP's `time_limit`; the parent's own clock
  allows `time_limit + SLACK` seconds for start-up, the first point and the tightening);
- on its way out, whatever happened (a proof, the limit, a `KeyboardInterrupt`, an error),
  kills every worker that has not reported the end of its job: none is left running a job
  after the call (`race_processes`), and a worker dies with its parent in any case;
- keeps the other runs' results when one run crashes; raises where every run failed.

Reporting: the plan returned is the cheapest point of all runs; its lower bound is the
largest of the runs' bounds (each is a valid bound on the same MIQP's optimum: the runs
differ only in how they search, and a cost cutoff from an incumbent keeps every optimum),
taken at the end of each run (the last bound a stopped or crashed run reported); its gap is
`relative_gap(cost, bound)`, and the status is "optimal" only where that gap is at most
`mip_gap`. `settings["race"]` records the runs, which one proved first (`winner`), which
point is returned, and each run's status, cost, bound and seconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import selectors
import signal
import subprocess
import time
from typing import Any

import numpy as np

from ..._errors import InfeasibleError, NoIncumbentError, PlanningError
from ..._lcs import SDLCS
from ..._options import RaceRun
from ..._plan import Plan
from ..._task import Task
from ._problem_data import allocation_data, system_data, task_data
from ._race_pool import JOBS, Worker, race_processes, shutdown_race_workers, workers
from ._scip import Progress, scip_finite
from ._solvers import UNVERIFIED, relative_gap

__all__ = [
    "GRACE",
    "RACE_SETTINGS",
    "SLACK",
    "race_processes",
    "race_miqp",
    "shutdown_race_workers",
]

#: what each named run changes in the MIQP's settings (everything else is the caller's)
RACE_SETTINGS: dict[str, dict[str, Any]] = {
    "solver": {"first_point": "solver"},
    "erm": {"first_point": "erm"},
    "nominal": {"first_point": "nominal"},
    "erm_optimality": {"first_point": "erm", "scip_emphasis": "optimality"},
    "nominal_optimality": {"first_point": "nominal", "scip_emphasis": "optimality"},
    "nominal_seed": {"first_point": "nominal", "scip_params": {"randomization/randomseedshift": 7}},
}

#: seconds a stopped child has to report its point before it is killed
GRACE = 2.0
#: seconds the parent allows beyond `time_limit` (a child's start-up, first point, LPs)
SLACK = 30.0


@dataclasses.dataclass
class _Child:
    """One run of a race: its worker and what it has reported."""

    run: str
    worker: Worker
    job: int
    started: float
    incumbent: float = math.inf
    bound: float = -math.inf
    result: dict[str, Any] | None = None
    error: tuple[str, str, tuple[str, ...]] | None = None
    ended: float | None = None
    stopped: bool = False
    killed: bool = False

    @property
    def open(self) -> bool:
        return self.ended is None


def _release(children: list[_Child]) -> None:
    """Back to the pool: each worker whose job ended with its report; every other one is
    killed (it crashed, did not stop in time, or the race was left by an exception)."""
    for child in children:
        w = child.worker
        if child.open or child.killed or not w.alive:
            w.end()
        else:
            w.busy = None


#: the `MIQPSettings` fields the race sets itself in each child (every other is the caller's)
_RACE_OWNED = frozenset({"race", "progress", "threads", "allocation", "options"})


def _run_settings(settings, run: str) -> dict[str, Any]:
    """The child's `MIQPSettings` fields as plain data: the caller's, with `run`'s changes."""
    change = dict(RACE_SETTINGS[run])
    options = dict(settings.options)
    if "scip_emphasis" in change:
        options["scip_emphasis"] = change.pop("scip_emphasis")
    if "scip_params" in change:
        options["scip_params"] = {**options.get("scip_params", {}), **change.pop("scip_params")}
    fields = {
        f.name: getattr(settings, f.name)
        for f in dataclasses.fields(settings)
        if f.name not in _RACE_OWNED
    }
    fields.update(
        allocation=allocation_data(settings.allocation), options=options, threads=1, **change
    )
    return fields


def race_miqp(
    system: SDLCS,
    task: Task,
    settings,
    *,
    method: str,
    Sigma_x: np.ndarray | None = None,
    plan_system: SDLCS | None = None,
    plan_task: Task | None = None,
    input_backoff: np.ndarray | None = None,
) -> Plan:
    """`solve_miqp` as a race of the runs `settings.race` (module docstring).

    Raises:
        InfeasibleError: a run proved the MIQPCC infeasible.
        NoIncumbentError: no run found a point (each reached the limit without one, or the
            race was stopped at its time limit before any run had one).
        PlanningError: every run failed otherwise (the message lists each run's failure).
    """
    runs: tuple[RaceRun, ...] = tuple(settings.race)
    base = {
        "system": system_data(system),
        "task": task_data(task),
        "method": method,
        "Sigma_x": None if Sigma_x is None else np.asarray(Sigma_x, np.float64).tolist(),
        "input_backoff": (
            None if input_backoff is None else np.asarray(input_backoff, np.float64).tolist()
        ),
    }
    jobs: dict[str, dict[str, Any]] = {
        run: {**base, "settings": _run_settings(settings, run)} for run in runs
    }
    for run, job in jobs.items():
        try:
            json.dumps(job, allow_nan=True)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"race: the settings of run {run!r} are not plain data ({err}); give "
                "`options` as numbers and strings"
            ) from None
    t0 = time.perf_counter()
    children: list[_Child] = []
    try:
        reserved = workers(runs, settings.verbose)  # every one released below, started or not
        children += [
            _Child(run, worker, next(JOBS), time.perf_counter())
            for run, worker in zip(runs, reserved, strict=True)
        ]
        for child in children:
            child.worker.start(child.job, child.run, jobs[child.run])
        winner, timed_out = _wait(children, settings, t0)
    finally:
        _release(children)
    return _combined(
        children,
        winner,
        settings,
        t0,
        method,
        plan_system or system,
        plan_task or task,
        timed_out=timed_out,
    )


def _wait(children: list[_Child], settings, t0: float) -> tuple[str | None, bool]:
    """Read the children's reports until every one has ended; stop them at the first proof
    or the limit. Returns the run that proved first (None: no proof) and whether the race
    was stopped at its time limit.

    A run wins only with status "optimal" (its gap proven within `mip_gap`), not
    "gap_unverified" (the solver said so, the gap read back does not prove it); the joint
    check (best incumbent against the best bound of all runs) stops the race too."""
    limit = settings.time_limit
    deadline = None if limit is None else t0 + limit + SLACK + 2 * settings.first_point_time
    mip_gap = settings.mip_gap
    winner: str | None = None
    stopping: float | None = None
    timed_out = False
    sel = selectors.DefaultSelector()
    for child in children:
        assert child.worker.proc.stdout is not None
        sel.register(child.worker.proc.stdout, selectors.EVENT_READ, child)
    last_report: tuple[float, float] | None = None
    while any(c.open for c in children):
        for key, _ in sel.select(timeout=0.2):
            child = key.data
            chunk = os.read(key.fd, 1 << 16)
            if not chunk:  # the process ended before its report: a crash (or our kill)
                sel.unregister(key.fileobj)
                child.ended = time.perf_counter()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.worker.proc.wait(timeout=5)
                code = child.worker.proc.returncode
                tail = child.worker.log_tail()
                if child.killed:
                    child.error = ("killed", f"not stopped within {GRACE} s of the stop", ())
                else:
                    child.error = (
                        "crashed",
                        f"the child process ended with status {code}"
                        + (f" ({tail})" if tail else ""),
                        (),
                    )
                continue
            for message in child.worker.messages(chunk, child.job):
                if "progress" in message:
                    _, incumbent, bound = message["progress"]
                    child.incumbent = min(child.incumbent, float(incumbent))
                    child.bound = max(child.bound, float(bound))
                    continue
                if "result" in message:
                    child.result = message["result"]
                    if winner is None and child.result["status"] == "optimal":
                        winner = child.run
                elif "error" in message:
                    e = message["error"]
                    kind = "stopped" if e["type"] == "KeyboardInterrupt" else e["type"]
                    child.error = (kind, e["message"], tuple(e.get("diagnosis", ())))
                child.ended = time.perf_counter()
                sel.unregister(key.fileobj)
                break
        incumbent = min((_incumbent(c) for c in children), default=math.inf)
        bound = max((_bound(c) for c in children), default=-math.inf)
        # a report once some run has an incumbent (the first call carries one), then at
        # each change of the best incumbent or bound
        known = math.isfinite(incumbent)
        if settings.progress is not None and known and (incumbent, bound) != last_report:
            last_report = (incumbent, bound)
            lower = max(bound, 0.0)
            settings.progress(
                Progress(time.perf_counter() - t0, incumbent, bound, relative_gap(incumbent, lower))
            )
        now = time.perf_counter()
        if stopping is None:
            proven = winner is not None or relative_gap(incumbent, max(bound, 0.0)) <= mip_gap
            infeasible = any(c.error and c.error[0] == "InfeasibleError" for c in children)
            if proven or infeasible or (deadline is not None and now >= deadline):
                timed_out = not (proven or infeasible)
                stopping = now
                for child in children:
                    if child.open:
                        child.stopped = True
                        child.worker.signal(signal.SIGINT)
        elif now - stopping >= GRACE:
            for child in children:
                if child.open and not child.killed:
                    child.killed = True
                    child.worker.signal(signal.SIGKILL)
    sel.close()
    return winner, timed_out


def _incumbent(child: _Child) -> float:
    if child.result is not None:
        return min(child.incumbent, float(child.result["objective"]))
    return child.incumbent


def _final_bound(result: dict[str, Any]) -> float | None:
    """A finished run's final dual bound (None: SCIP had none, its +-1e20)."""
    final = result["settings"].get("dual_bound")
    final = None if final is None else scip_finite(final)
    return final if final is not None and math.isfinite(final) else None


def _bound(child: _Child) -> float:
    """The child's last lower bound: its final dual bound where it finished."""
    final = None if child.result is None else _final_bound(child.result)
    return child.bound if final is None else max(child.bound, final)


#: the child's errors that are planning outcomes; any other is a crash (a bug, a lost
#: process), which must not read as a planning failure (`sdlcs plan`'s exit status 1)
_PLANNING_ERRORS = frozenset(
    {"PlanningError", "NoIncumbentError", "InfeasibleError", "SolverError", "stopped"}
)


def _failure(children: list[_Child], limit: float | None = None) -> Exception:
    """Why every run failed. `limit`: the race was stopped at this time limit, where a run
    stopped without a point is no failure of planning but of time (`NoIncumbentError`, as
    for one solve)."""
    errors = [c.error for c in children if c.error is not None]
    lines = "; ".join(f"{c.run}: {c.error[0]}: {c.error[1]}" for c in children if c.error)
    kinds = {e[0] for e in errors}
    if kinds == {"NoIncumbentError"}:
        return NoIncumbentError(f"race: no run found a feasible point ({lines})")
    if limit is not None and errors and kinds <= {"NoIncumbentError", "stopped"}:
        return NoIncumbentError(
            f"race: reached the time limit ({limit} s) without a feasible point in any run; "
            f"raise time_limit ({lines})"
        )
    if not kinds <= _PLANNING_ERRORS:
        return RuntimeError(f"race: every run failed, not by a planning outcome ({lines})")
    return PlanningError(f"race: every run failed ({lines})")


def _combined(
    children: list[_Child],
    winner: str | None,
    settings,
    t0: float,
    method: str,
    system: SDLCS,
    task: Task,
    *,
    timed_out: bool = False,
) -> Plan:
    infeasible = [c for c in children if c.error and c.error[0] == "InfeasibleError"]
    if infeasible:
        c = infeasible[0]
        assert c.error is not None
        raise InfeasibleError(f"race (run {c.run}): {c.error[1]}", diagnosis=c.error[2])
    done = [c for c in children if c.result is not None]
    if not done:
        raise _failure(children, settings.time_limit if timed_out else None)
    best = min(done, key=lambda c: float(c.result["objective"]))  # type: ignore[index]
    r = best.result
    assert r is not None
    objective = float(r["objective"])
    bounds = [b for b in (_bound(c) for c in children) if math.isfinite(b)]
    bound = max(bounds) if bounds else None
    if bound is None:
        gap = float(r["gap"])
    else:
        gap = relative_gap(objective, max(min(bound, objective), 0.0))
    if gap <= settings.mip_gap:
        status = "optimal"
    elif r["status"] == "optimal":
        status = UNVERIFIED  # the run's own check passed; the bound read back does not prove it
    else:
        status = r["status"]
    wall = time.perf_counter() - t0
    record = dict(r["settings"])
    record["dual_bound"] = bound
    record["planner_time"] = wall
    record["race"] = {
        "runs": [c.run for c in children],
        "winner": winner,
        "returned": best.run,
        "time": wall,
        "results": [_run_record(c, t0) for c in children],
    }
    return Plan(
        system=system,
        task=task,
        method=method,  # type: ignore[arg-type]
        u=r["u"],
        x=r["x"],
        lam=r["lam"],
        z=r["z"],
        Sigma_x=r["Sigma_x"],
        psi=r["psi"],
        objective=objective,
        status=status,
        gap=gap,
        solve_time=float(r["solve_time"]),
        solver=r["solver"],
        settings=record,
    )


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _run_record(child: _Child, t0: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "run": child.run,
        "stopped": child.stopped,
        "wall_time": None if child.ended is None else child.ended - t0,
        "bound": _finite(_bound(child)),
    }
    if child.result is not None:
        r = child.result
        out.update(
            status=r["status"],
            objective=float(r["objective"]),
            gap=_finite(float(r["gap"])) if _final_bound(r) is not None else None,
            solve_time=float(r["solve_time"]),
            planner_time=r["settings"].get("planner_time"),
        )
    else:
        assert child.error is not None or child.stopped
        kind, message = child.error[:2] if child.error else ("stopped", "")
        out.update(status=kind, message=message, incumbent=_finite(child.incumbent))
    return out
