"""Time to a first incumbent, to a point within 1 % of the optimum, to a 1 % gap and to the
proof, per paper problem, for the first-point strategies of the MIQPCC planner, each problem
solved independently (no chaining), every strategy in the same run.

Adds the key "timeline" to benchmarks/results/plan_time.json (the other keys, the grid of
`plan_time.py`, are kept). Usage:

    python benchmarks/plan_timeline.py [--time-limit 60] [--systems NAME ...]
                                       [--strategies solver erm cplex] [--quick]

`--quick`: the cartpole at Delta = 0.5 with a 10 s limit (a smoke test). Times are wall
seconds from the call of `plan_miqpcc` (pre-check, tightening LPs, the ERM NLP and the QPs of
"erm", every SCIP stage, polish); incumbents are reported by SCIP's event handler at once,
the dual bound at most every 0.5 s. SCIP is single-threaded; the machine is shared (its load
average is recorded at the start and the end): compare strategies within one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cvxpy as cp
import numpy as np
import pyscipopt
from _machine import machine

from sdlcs_jax import PlanningError, systems
from sdlcs_jax.planners import plan_miqpcc

ROOT = Path(__file__).resolve().parents[1]

#: strategy name -> plan_miqpcc settings (tightening and the warm-started second solve on)
STRATEGIES = {
    "solver": dict(first_point="solver"),  # the default: SCIP's own 0.25 s first solve
    "erm": dict(first_point="erm"),
    # the CPLEX Community Edition through cvxpy (pip install cplex), default settings
    # otherwise; no progress reports, so only the final point is timed (`history`: False)
    "cplex": dict(solver="CPLEX"),
}


def run(name: str, delta: float, strategy: str, limit: float) -> dict:
    system, task = systems.get(name, delta)
    incumbents: list[tuple[float, float]] = []
    bounds: list[tuple[float, float]] = []
    t0 = time.perf_counter()

    def progress(p) -> None:
        now = time.perf_counter() - t0
        if np.isfinite(p.incumbent) and (not incumbents or p.incumbent < incumbents[-1][1]):
            incumbents.append((now, float(p.incumbent)))
        if np.isfinite(p.bound) and (not bounds or p.bound > bounds[-1][1]):
            bounds.append((now, float(p.bound)))

    row: dict = {"system": name, "delta": delta, "strategy": strategy}
    try:
        plan = plan_miqpcc(
            system, task, time_limit=limit, progress=progress, **STRATEGIES[strategy]
        )
    except PlanningError as err:
        row.update(status=type(err).__name__, message=str(err).splitlines()[0])
        return row
    wall = time.perf_counter() - t0
    s = plan.settings
    row.update(
        objective=plan.objective,
        status=plan.status,
        gap=plan.gap if np.isfinite(plan.gap) else None,
        dual_bound=s["dual_bound"],
        solve_time=plan.solve_time,
        wall_time=wall,
        stages=s["stages"],
        first_point_record=s.get("first_point_record"),
        incumbents=incumbents,
        bounds=bounds,
        history=bool(incumbents),
    )
    if plan.status == "optimal" and s["dual_bound"] is not None:
        bounds.append((wall, min(float(s["dual_bound"]), plan.objective)))
    incumbents.append((wall, plan.objective))  # the polished point returned
    print(
        f"{name:20s} Delta={delta:<6g} {strategy:7s} {plan.status:10s} J={plan.objective:.6g} "
        f"gap={plan.gap:.1e} wall={wall:6.2f}s first={incumbents[0][0]:.2f}s",
        flush=True,
    )
    return row


def _first_time(pairs, ok) -> float | None:
    return next((float(t) for t, v in pairs if ok(v)), None)


def _gap_at(row: dict, t: float) -> float | None:
    inc = [v for s, v in row["incumbents"] if s <= t]
    bnd = [v for s, v in row["bounds"] if s <= t]
    if not inc:
        return None
    best, bound = min(inc), max(bnd, default=0.0)  # every cost term is >= 0: 0 is a bound
    return float(abs(best - max(bound, 0.0)) / best)


def summarise(rows: list[dict]) -> None:
    """Add the times to each row, against the best objective of that problem in this run
    ("reference": proven where some run proved it)."""
    for key in {(r["system"], r["delta"]) for r in rows}:
        group = [r for r in rows if (r["system"], r["delta"]) == key and "objective" in r]
        if not group:
            continue
        proven = [r["objective"] for r in group if r["status"] == "optimal"]
        reference = min(proven) if proven else min(r["objective"] for r in group)
        for r in group:
            r["reference"] = reference
            r["reference_proven"] = bool(proven)
            r["time_first_incumbent"] = r["incumbents"][0][0]
            r["first_incumbent_cost"] = r["incumbents"][0][1]
            near = 1.01 * reference
            r["time_within_1pct"] = _first_time(r["incumbents"], lambda v, n=near: v <= n)
            # the gap by the run's own bound: the first time it is proven within 1 %
            r["time_gap_1pct"] = next(
                (
                    t
                    for t in sorted({s for s, _ in r["incumbents"] + r["bounds"]})
                    if (_gap_at(r, t) or 1.0) <= 0.01
                ),
                None,
            )
            r["time_proof"] = r["wall_time"] if r["status"] == "optimal" else None
            r["gap_at_10s"] = _gap_at(r, 10.0)
            r["gap_at_end"] = _gap_at(r, r["wall_time"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--systems", nargs="*", default=None)
    parser.add_argument(
        "--strategies", nargs="*", default=["solver", "erm"], choices=list(STRATEGIES)
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/plan_time.json")
    args = parser.parse_args(argv)
    problems = [
        (name, delta)
        for name in (args.systems or systems.names())
        for delta in systems.benchmark(name).paper_deltas
    ]
    limit = args.time_limit
    if args.quick:
        problems, limit = [("cartpole_softwalls", 0.5)], 10.0
    systems.get("cartpole_softwalls")[0].sensitivities()  # JAX compiles once per process
    host = machine(cvxpy=cp.__version__, pyscipopt=pyscipopt.__version__)  # load at start
    start = time.perf_counter()
    rows = [run(n, d, s, limit) for n, d in problems for s in args.strategies]
    summarise(rows)
    timeline = {
        "machine": host,
        "load_average_at_end": list(os.getloadavg()),
        "time_limit": limit,
        "strategies": {k: STRATEGIES[k] for k in args.strategies},
        "notes": {
            "times": "wall seconds from the call of plan_miqpcc, everything included",
            "time_within_1pct": "first incumbent with cost <= 1.01 * reference",
            "time_gap_1pct": "first time (best incumbent - best bound) / incumbent <= 0.01",
            "reference": "best objective of the problem in this run (proven where noted)",
        },
        "targets": "proven (gap <= 1e-4) within 10 s; within 1 % of the optimum within 2 s",
        "runs": rows,
        "total_time": time.perf_counter() - start,
    }
    result = json.loads(args.out.read_text()) if args.out.exists() else {}
    result["timeline"] = timeline
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out} ({timeline['total_time']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
