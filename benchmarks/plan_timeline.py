"""Time to a first incumbent, to a point within 1 % of the optimum, to a 1 % gap and to the
proof, per paper problem, for the first-point strategies of the MIQPCC planner, each problem
solved independently (no chaining), every strategy in the same run.

Adds the key "timeline" to benchmarks/results/plan_time.json (the other keys, the grid of
`plan_time.py`, are kept; `--quick` writes "timeline_quick"). Usage:

    python benchmarks/plan_timeline.py [--time-limit 60] [--systems NAME ...]
                                       [--strategies solver erm nominal ...] [--quick]
    python benchmarks/plan_timeline.py --table [--quick]   # the markdown table of a run
    python benchmarks/plan_timeline.py --systems sliding_box --time-limit 10
        --strategies erm hull --out benchmarks/results/plan_box_proof.json --key box_10s
        # the box proofs of docs/planner.md (one command; --deltas D ... for some Deltas)
    python benchmarks/plan_timeline.py --time-limit 10 --strategies auto erm
        --out benchmarks/results/plan_auto.json --key auto_10s
        # one setting (formulation="auto", mode_counts="auto") on all 12 paper problems

`--quick`: the first paper Delta of each system with a 10 s limit (for development). Times
are wall seconds from the call of `plan_miqpcc` (pre-check, tightening LPs, the NLP and QPs
of "erm"/"nominal", every SCIP stage, polish); JAX's per-process compilation of each
system's sensitivities is done before the clock starts (a first plan in a fresh process
pays it once, 1-3 s). Incumbents are reported at once (SCIP's event handler, each
improvement of the local search), the dual bound at most every 0.5 s (not at all inside a
concurrent solve: there only the proof's time counts). The strategies of one problem run
one after another in a rotated order (each problem starts with the next strategy), so that
slow phases of the shared machine's load do not fall on one strategy; the load average is
recorded at every run. Compare strategies within one run only.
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

from sdlcs_jax import PlanningError, load_plan, systems
from sdlcs_jax.planners import plan_miqpcc

ROOT = Path(__file__).resolve().parents[1]

#: strategy name -> plan_miqpcc settings (tightening and the warm-started second solve on)
STRATEGIES = {
    "solver": dict(first_point="solver"),  # the default: SCIP's own 0.25 s first solve
    "erm": dict(first_point="erm"),
    "nominal": dict(first_point="nominal"),
    "nominal_t2": dict(first_point="nominal", threads=2),  # SCIP's concurrent solve
    "conflict": dict(conflict_cuts=True),  # the default's first point, with the inequalities
    "nominal_conflict": dict(first_point="nominal", conflict_cuts=True),
    # the per-step hull of the modes and the perspective cost, with the mode counts (and
    # their bounds from the hull relaxation at the incumbent's cost): docs/planner.md
    "hull": dict(first_point="erm", formulation="hull", mode_counts=True),
    "hull_only": dict(first_point="erm", formulation="hull"),
    "counts_only": dict(first_point="erm", mode_counts=True),
    "nominal_hull": dict(first_point="nominal", formulation="hull", mode_counts=True),
    "solver_hull": dict(formulation="hull", mode_counts=True),
    # one setting for every system: the hull and the counts where the contact rows do not
    # depend on the states (D = 0, the box), the big-M rows elsewhere (`auto_formulation`)
    "auto": dict(first_point="erm", formulation="auto", mode_counts="auto"),
    # SCIP settings on top of the erm point (exact: the same optimum; the dual manipulators'
    # proof, benchmarks/results/plan_dual_proof.json, docs/planner.md)
    "erm_noheur": dict(first_point="erm", scip_heuristics="off"),
    "erm_norestart": dict(first_point="erm", scip_params={"presolving/maxrestarts": 0}),
    "erm_inference": dict(first_point="erm", scip_params={"branching/inference/priority": 99999}),
    "erm_dfs": dict(first_point="erm", scip_params={"nodeselection/dfs/stdpriority": 999999}),
    "erm_nosepa": dict(
        first_point="erm",
        scip_params={"separating/maxrounds": 0, "separating/maxroundsroot": 0},
    ),
    "erm_optimality": dict(first_point="erm", scip_emphasis="optimality"),
    # the modes of the channels whose gap depends on the state branched first (kept)
    "erm_state_first": dict(first_point="erm", branching="state_first"),
    "erm_state_first_norestart": dict(
        first_point="erm", branching="state_first", scip_params={"presolving/maxrestarts": 0}
    ),
    "erm_state_first_sb": dict(  # less strong branching (reliable after 1 branching)
        first_point="erm",
        branching="state_first",
        scip_params={"branching/relpscost/minreliable": 0, "branching/relpscost/maxreliable": 1},
    ),
    # the CPLEX Community Edition through cvxpy (pip install cplex), default settings
    # otherwise; no progress reports, so only the final point is timed (`history`: False)
    "cplex": dict(solver="CPLEX"),
}
DEFAULT_STRATEGIES = ["solver", "erm", "nominal", "nominal_t2", "conflict"]


def recorder():
    """(incumbents, bounds, progress, t0): a planner's progress callback that keeps each
    improving incumbent and bound with the seconds since this call (t0)."""
    incumbents: list[tuple[float, float]] = []
    bounds: list[tuple[float, float]] = []
    t0 = time.perf_counter()

    def progress(p) -> None:
        now = time.perf_counter() - t0
        if np.isfinite(p.incumbent) and (not incumbents or p.incumbent < incumbents[-1][1]):
            incumbents.append((now, float(p.incumbent)))
        if np.isfinite(p.bound) and (not bounds or p.bound > bounds[-1][1]):
            bounds.append((now, float(p.bound)))

    return incumbents, bounds, progress, t0


def run(name: str, delta: float, strategy: str, limit: float) -> dict:
    system, task = systems.get(name, delta)
    incumbents, bounds, progress, t0 = recorder()

    row: dict = {
        "system": name,
        "delta": delta,
        "strategy": strategy,
        "load_average": list(os.getloadavg()),
    }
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
        nodes=s["nodes"],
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
        f"gap={plan.gap:.1e} wall={wall:6.2f}s first={incumbents[0][0]:.2f}s "
        f"load={row['load_average'][0]:.1f}",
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


def _stored(name: str, delta: float) -> tuple[float, bool] | None:
    """The stored paper plan's objective and whether it is proven (verify/plans)."""
    path = ROOT / f"verify/plans/{name}_miqpcc_d{delta:g}.json"
    if not path.exists():
        return None
    plan = load_plan(path)
    return float(plan.objective), plan.status == "optimal"


def summarise(rows: list[dict]) -> None:
    """Add the times to each row, against the best objective of that problem in this run or
    in its stored plan ("reference"; proven where some run or the stored plan proved it)."""
    for key in {(r["system"], r["delta"]) for r in rows}:
        group = [r for r in rows if (r["system"], r["delta"]) == key and "objective" in r]
        if not group:
            continue
        proven = [r["objective"] for r in group if r["status"] == "optimal"]
        reference = min(proven) if proven else min(r["objective"] for r in group)
        stored = _stored(*key)  # the stored paper plan: proven, or the best known (box)
        if stored is not None and stored[0] < reference:
            reference = stored[0]
        if stored is not None and stored[1]:
            proven.append(stored[0])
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


def table(timeline: dict) -> str:
    """The markdown table of a run: per problem and strategy, the first incumbent, the time
    to within 1 %, to the proof, the gap at 10 s and at the end."""
    strategies = list(timeline["strategies"])

    def cell(r: dict | None, key: str, fmt: str) -> str:
        if r is None or r.get(key) is None:
            return "-"
        return format(r[key], fmt)

    head = "| system | Delta | best (proven) | " + " | ".join(
        f"{k} [s]" for k in ("first incumbent", "within 1 %", "proof")
    )
    lines = [
        head + " | gap at 10 s | gap at end |",
        "|---|---|---|---|---|---|---|---|",
        "",
    ]
    lines[2] = "(each cell: " + " / ".join(strategies) + ")"
    lines = lines[:2]
    keys = sorted(
        {(r["system"], r["delta"]) for r in timeline["runs"]}, key=lambda k: (k[0], -k[1])
    )
    for name, delta in keys:
        rows = {
            r["strategy"]: r for r in timeline["runs"] if (r["system"], r["delta"]) == (name, delta)
        }
        any_row = next(iter(rows.values()))
        ref = f"{any_row.get('reference', float('nan')):.6g}" + (
            " yes" if any_row.get("reference_proven") else " no"
        )
        cols = []
        for key, fmt in (
            ("time_first_incumbent", ".1f"),
            ("time_within_1pct", ".1f"),
            ("time_proof", ".1f"),
        ):
            cols.append(" / ".join(cell(rows.get(s), key, fmt) for s in strategies))
        for key in ("gap_at_10s", "gap_at_end"):
            cols.append(
                " / ".join(
                    "-" if rows.get(s, {}).get(key) is None else f"{100 * rows[s][key]:.1f} %"
                    for s in strategies
                )
            )
        lines.append(f"| {name} | {delta:g} | {ref} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--systems", nargs="*", default=None)
    parser.add_argument(
        "--strategies", nargs="*", default=DEFAULT_STRATEGIES, choices=list(STRATEGIES)
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--table", action="store_true", help="print the table of the last run")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/plan_time.json")
    parser.add_argument("--key", default=None, help="the JSON key (default: timeline[_quick])")
    parser.add_argument(
        "--deltas",
        nargs="*",
        type=float,
        default=None,
        help="only these Deltas (of the problems chosen)",
    )
    args = parser.parse_args(argv)
    key = args.key or ("timeline_quick" if args.quick else "timeline")
    if args.table:
        print(table(json.loads(args.out.read_text())[key]))
        return 0
    names = args.systems or systems.names()
    problems = [(name, delta) for name in names for delta in systems.benchmark(name).paper_deltas]
    limit = args.time_limit
    if args.quick:
        problems = [(name, systems.benchmark(name).paper_deltas[0]) for name in names]
        limit = 10.0
    if args.deltas:
        problems = [(n, d) for n, d in problems if any(abs(d - e) < 1e-12 for e in args.deltas)]
    for name in names:  # JAX compiles each system's sensitivities once per process
        systems.get(name)[0].sensitivities()
    host = machine(cvxpy=cp.__version__, pyscipopt=pyscipopt.__version__)  # load at start
    start = time.perf_counter()
    rows: list[dict] = []

    def save(complete: bool) -> dict:  # after every problem: a crash keeps what ran
        summarise(rows)
        timeline = _timeline(args, host, limit, rows, time.perf_counter() - start)
        timeline["complete"] = complete
        result = json.loads(args.out.read_text()) if args.out.exists() else {}
        result[key] = timeline
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        return timeline

    for n, (name, delta) in enumerate(problems):
        k = n % len(args.strategies)
        rows += [run(name, delta, s, limit) for s in args.strategies[k:] + args.strategies[:k]]
        save(complete=False)
    timeline = save(complete=True)
    print(table(timeline))
    print(f"wrote {args.out} ({timeline['total_time']:.0f} s)")
    return 0


def _timeline(args, host: dict, limit: float, rows: list[dict], seconds: float) -> dict:
    return {
        "machine": host,
        "load_average_at_end": list(os.getloadavg()),
        "time_limit": limit,
        "strategies": {k: STRATEGIES[k] for k in args.strategies},
        "notes": {
            "times": "wall seconds from the call of plan_miqpcc, everything included but "
            "JAX's per-process compilation of the system's sensitivities",
            "time_within_1pct": "first incumbent with cost <= 1.01 * reference",
            "time_gap_1pct": "first time (best incumbent - best bound) / incumbent <= 0.01",
            "reference": "best objective of the problem in this run or its stored plan "
            "(verify/plans; proven where noted)",
            "order": "strategies rotated per problem; load_average per run",
        },
        "targets": "proven (gap <= 1e-4) within 10 s; within 1 % of the optimum within 2 s",
        "runs": rows,
        "total_time": seconds,
    }


if __name__ == "__main__":
    raise SystemExit(main())
