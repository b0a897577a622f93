"""Two SCIP runs racing in two processes (`plan_miqpcc(race=...)`) against one process with
one thread, on the 12 paper problems, each solved independently, in the same run.

Per problem and variant: the time to the proof (status "optimal", gap <= 1e-4), the time to a
point within 1 % of the best known optimum, and the gap at 10 s (best incumbent against the
best bound reported by then). The variants of one problem alternate their order (each
problem starts with the next one), and the load average is recorded at each run: the
machine is shared, so compare ratios within this run only. Writes the key "full" (or
"quick", or `--key`) of benchmarks/results/plan_race.json. Usage:

    python benchmarks/plan_race.py [--time-limit 10] [--baseline nominal]
                                   [--pairs erm,nominal nominal,nominal_optimality] [--quick]

`--quick`: the first paper Delta of each system. Times are wall seconds from the call of
`plan_miqpcc`. Before the clock starts, each system is planned once by every variant with a
1 s limit: the parent's JAX compilations and the race's worker processes (kept between
races: `planners/miqp/_race.py`) are then warm, as in a process that plans many problems;
a fresh process pays a few seconds more for a race (each worker's imports and compiles).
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
from plan_timeline import recorder, summarise

from sdlcs_jax import PlanningError, systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import shutdown_race_workers

ROOT = Path(__file__).resolve().parents[1]


def variants(baseline: str, pairs: list[str]) -> dict[str, dict]:
    out = {f"one:{baseline}": dict(first_point=baseline)}
    for pair in pairs:
        out[f"race:{pair}"] = dict(race=tuple(pair.split(",")))
    return out


def run(name: str, delta: float, variant: str, settings: dict, limit: float) -> dict:
    system, task = systems.get(name, delta)
    incumbents, bounds, progress, t0 = recorder()

    row: dict = {
        "system": name,
        "delta": delta,
        "strategy": variant,
        "load_average": list(os.getloadavg()),
    }
    try:
        plan = plan_miqpcc(system, task, time_limit=limit, progress=progress, **settings)
    except PlanningError as err:
        row.update(status=type(err).__name__, message=str(err).splitlines()[0])
        return row
    wall = time.perf_counter() - t0
    s = plan.settings
    if plan.status == "optimal" and s["dual_bound"] is not None:
        bounds.append((wall, min(float(s["dual_bound"]), plan.objective)))
    incumbents.append((wall, plan.objective))
    row.update(
        objective=plan.objective,
        status=plan.status,
        gap=plan.gap if np.isfinite(plan.gap) else None,
        dual_bound=s["dual_bound"],
        wall_time=wall,
        incumbents=incumbents,
        bounds=bounds,
        race=s.get("race"),
    )
    print(
        f"{name:18s} Delta={delta:<5g} {variant:28s} {plan.status:14s} J={plan.objective:.6g} "
        f"gap={plan.gap:.1e} wall={wall:6.2f}s load={row['load_average'][0]:.1f}",
        flush=True,
    )
    return row


def ratios(rows: list[dict], baseline: str) -> list[dict]:
    """Per problem and race variant: race / one-thread for the time to proof and to 1 %
    (None where either never got there), and both gaps at 10 s."""
    out = []
    for key in sorted({(r["system"], r["delta"]) for r in rows}):
        group = {r["strategy"]: r for r in rows if (r["system"], r["delta"]) == key}
        base = group.get(baseline, {})
        for variant, r in group.items():
            if variant == baseline:
                continue
            entry = {"system": key[0], "delta": key[1], "variant": variant}
            for k in ("time_proof", "time_within_1pct", "time_gap_1pct"):
                a, b = r.get(k), base.get(k)
                entry[k] = [b, a]
                entry[k + "_ratio"] = None if a is None or b is None else a / b
            entry["gap_at_10s"] = [base.get("gap_at_10s"), r.get("gap_at_10s")]
            entry["objective_diff"] = (
                None
                if "objective" not in r or "objective" not in base
                else r["objective"] - base["objective"]
            )
            out.append(entry)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--baseline", default="nominal", help="first_point of the one-thread run")
    parser.add_argument("--pairs", nargs="+", default=["erm,nominal"])
    parser.add_argument("--systems", nargs="*", default=None)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--key", default=None, help="the JSON key (default: full or quick)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/plan_race.json")
    args = parser.parse_args(argv)
    names = args.systems or systems.names()
    problems = [(n, d) for n in names for d in systems.benchmark(n).paper_deltas]
    if args.quick:
        problems = [(n, systems.benchmark(n).paper_deltas[0]) for n in names]
    table = variants(args.baseline, args.pairs)
    order = list(table)
    host = machine(cvxpy=cp.__version__, pyscipopt=pyscipopt.__version__)
    for name in names:  # warm: the parent's compiles, the race's workers
        for settings in table.values():
            system, task = systems.get(name, systems.benchmark(name).paper_deltas[0])
            try:
                plan_miqpcc(system, task, time_limit=1.0, **settings)
            except PlanningError:
                pass
    start = time.perf_counter()
    rows: list[dict] = []
    key = args.key or ("quick" if args.quick else "full")

    def save(complete: bool) -> None:
        summarise(rows)
        result = json.loads(args.out.read_text()) if args.out.exists() else {}
        result[key] = {
            "machine": host,
            "load_average_at_end": list(os.getloadavg()),
            "time_limit": args.time_limit,
            "variants": {
                k: {a: list(v) if isinstance(v, tuple) else v for a, v in s.items()}
                for k, s in table.items()
            },
            "baseline": order[0],
            "notes": {
                "times": "wall seconds from the call of plan_miqpcc; warm process and workers",
                "order": "variants rotated per problem; load_average per run",
                "ratios": "race / one thread (time_proof, time_within_1pct, time_gap_1pct); "
                "[one thread, race] for gap_at_10s",
            },
            "targets": "proven (gap <= 1e-4) within 10 s; within 1 % of the optimum within 2 s",
            "runs": rows,
            "ratios": ratios(rows, order[0]),
            "complete": complete,
            "total_time": time.perf_counter() - start,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")

    for n, (name, delta) in enumerate(problems):
        k = n % len(order)
        for variant in order[k:] + order[:k]:
            rows.append(run(name, delta, variant, table[variant], args.time_limit))
        save(complete=False)
    save(complete=True)
    shutdown_race_workers()
    for r in ratios(rows, order[0]):
        print(
            f"{r['system']:18s} {r['delta']:<5g} {r['variant']:26s} proof {r['time_proof']} "
            f"1% {r['time_within_1pct']} gap10 {r['gap_at_10s']}"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
