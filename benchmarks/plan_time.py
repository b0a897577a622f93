"""MIQPCC solve time and final gap: every benchmark at every paper Delta, with the paper's
constant big-M and with bound tightening (with and without the warm-started second solve),
in the same run; and solve time against the horizon (N = 10, 20, 40) for the sliding box
(the cartpole is infeasible at N = 10 with |u| <= 3 and at N = 40, where the open-loop
unstable pole's covariance outgrows the terminal set).

Writes benchmarks/results/plan_time.json. Usage:

    python benchmarks/plan_time.py [--time-limit 60] [--systems NAME ...] [--quick] [--out PATH]

`--quick` runs the cartpole only with a 20 s limit (a smoke test, not the README's numbers).
Each solve is single-threaded SCIP; all runs share the machine recorded in the JSON, and
the timings of one run are comparable with each other only.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cvxpy as cp
import numpy as np
import pyscipopt
from _machine import machine

from sdlcs_jax import PlanningError, systems
from sdlcs_jax.planners import plan_miqpcc

ROOT = Path(__file__).resolve().parents[1]

#: the planner variants compared: the paper's formulation, then the levers added one by one;
#: "chained" is the default planner solving a benchmark's Deltas from the smallest up, each
#: warm-started from the previous plan (as `paper_plans` does)
VARIANTS = {
    "paper_constant_M": dict(tighten=False, warm_start=False),
    "tightened": dict(tighten=True, warm_start=False),
    "tightened_warm": dict(tighten=True, warm_start=True),
    "chained": dict(tighten=True, warm_start=True, chain=True),
}


def one(name: str, delta: float, variant: dict, time_limit: float, **task_options) -> dict:
    system, task = systems.get(name, delta, **task_options)
    t0 = time.perf_counter()
    variant = {k: v for k, v in variant.items() if k != "chain"}
    try:
        plan = plan_miqpcc(system, task, time_limit=time_limit, **variant)
    except PlanningError as err:
        print(f"{name:20s} N={task.horizon:2d} Delta={delta:<6g} {type(err).__name__}", flush=True)
        return {
            "system": name,
            "delta": delta,
            "horizon": task.horizon,
            "status": type(err).__name__,
            "message": str(err).splitlines()[0],
            "wall_time": time.perf_counter() - t0,
        }
    wall = time.perf_counter() - t0
    s = plan.settings
    row = {
        "system": name,
        "delta": delta,
        "horizon": task.horizon,
        "objective": plan.objective,
        "status": plan.status,
        "gap": plan.gap if np.isfinite(plan.gap) else None,
        "dual_bound": s["dual_bound"],
        "solve_time": plan.solve_time,
        "planner_time": s["planner_time"],
        "wall_time": wall,
        "nodes": s["nodes"],
        "tighten_lps": s["tighten_lps"],
        "forced_modes": s["forced_modes"],
        "cost_cutoff": s["cost_cutoff"],
        "stages": s["stages"],
        "warm_start": s["warm_start"],
    }
    row["_plan"] = plan
    print(
        f"{name:20s} N={task.horizon:2d} Delta={delta:<6g} {plan.status:10s} "
        f"J={plan.objective:.6g} gap={plan.gap:.2e} solver={plan.solve_time:6.2f}s "
        f"planner={s['planner_time']:6.2f}s nodes={s['nodes']}",
        flush=True,
    )
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--systems", nargs="*", default=None)
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--horizons", nargs="*", type=int, default=[10, 20, 40])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/plan_time.json")
    args = parser.parse_args(argv)
    names = args.systems or list(systems.names())
    limit = args.time_limit
    if args.quick:
        names, limit = ["cartpole_softwalls"], 20.0
    # JAX compiles the sensitivities once per process: keep that out of the first timing
    systems.get("cartpole_softwalls")[0].sensitivities()
    result = {
        "machine": machine(cvxpy=cp.__version__, pyscipopt=pyscipopt.__version__),
        "time_limit": limit,
        "mip_gap": 1e-4,
        "variants": {k: VARIANTS[k] for k in args.variants},
        "notes": {
            "solve_time": "solver seconds, all stages (warm start: the first short solve too)",
            "planner_time": "wall seconds of plan_miqpcc: pre-check, LPs, solves, polish",
            "gap": "|J - dual bound| / |J| (null: no finite bound)",
        },
        "target": "proven optimal (gap <= 1e-4) within 10 s",
        "runs": {},
        "horizon": [],
    }
    start = time.perf_counter()
    for variant in args.variants:
        rows = []
        for name in names:
            deltas = systems.benchmark(name).paper_deltas
            if VARIANTS[variant].get("chain"):
                previous = None
                for delta in sorted(deltas):
                    options = dict(VARIANTS[variant])
                    if previous is not None:
                        options["warm_start"] = previous
                    rows.append(one(name, delta, options, limit))
                    previous = rows[-1].get("_plan")
            else:
                for delta in deltas:
                    rows.append(one(name, delta, VARIANTS[variant], limit))
        for row in rows:
            row.pop("_plan", None)
        result["runs"][variant] = rows
    for N in args.horizons:
        for variant in ("paper_constant_M", "tightened_warm"):
            row = one("sliding_box", 0.5, VARIANTS[variant], limit, horizon=N)
            row.pop("_plan", None)
            row["variant"] = variant
            result["horizon"].append(row)
    result["total_time"] = time.perf_counter() - start
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out} ({result['total_time']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
