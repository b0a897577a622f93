"""The sliding box's root bounds: the big-M relaxation's (the paper's rows, z in [0, 1]) and
the per-step hull's (`formulation="hull"`), at the constants of the planner's second solve
(tightened with the cost cutoff at the stored plan's cost), and the mode-count bounds at that
cost (`mode_counts=True`). Adds the key "root_bounds" to benchmarks/results/plan_box_proof.json.

    python benchmarks/plan_box_root.py [--deltas 0.5 0.1 0.01 0.002]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from sdlcs_jax import load_plan, systems
from sdlcs_jax.planners.miqp import build, coefficients, precheck, tighten, with_cost_cutoff
from sdlcs_jax.planners.miqp._hull import count_bounds, relaxation_bound, step_modes
from sdlcs_jax.planners.miqp._scip import solve_scip

ROOT = Path(__file__).resolve().parents[1]


def row(delta: float) -> dict:
    system, task = systems.get("sliding_box", delta)
    stored = load_plan(ROOT / f"verify/plans/sliding_box_miqpcc_d{delta:g}.json").objective
    coef = coefficients(system, task)
    coef = coef.replace(forced=precheck(system, task, coef=coef).forced)
    coef, _ = tighten(system, task, coef)
    coef, _ = tighten(system, task, with_cost_cutoff(coef, task, stored))
    problem, h = build(system, task, coef)
    relaxed = solve_scip(
        problem, time_limit=60, mip_gap=1e-6, restrict=(h.z, -np.ones(h.z.shape, dtype=int))
    )
    big_m = float(relaxed.model.getObjVal())
    t0 = time.perf_counter()
    modes = step_modes(system, task, coef)
    hull = relaxation_bound(system, task, coef, modes)
    lo, hi, solves = count_bounds(system, task, coef, modes, stored)
    return {
        "delta": delta,
        "stored_objective": stored,
        "big_m_root": big_m,
        "hull_root": hull,
        "hull_root_rel_gap": None if hull is None else (stored - hull) / stored,
        "modes_per_step": [int(m.shape[0]) for m in modes.modes],
        "count_lo": lo.tolist(),
        "count_hi": hi.tolist(),
        "count_solves": solves,
        "hull_seconds": time.perf_counter() - t0,
        "load_average": list(os.getloadavg()),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--deltas", nargs="*", type=float, default=[0.5, 0.1, 0.01, 0.002])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/plan_box_proof.json")
    args = parser.parse_args(argv)
    rows = []
    for delta in args.deltas:
        rows.append(row(delta))
        r = rows[-1]
        print(
            f"Delta={delta:<6g} stored={r['stored_objective']:.6f} big-M root={r['big_m_root']:.2e}"
            f" hull root={r['hull_root']:.6f} ({100 * r['hull_root_rel_gap']:.3f} % below)"
            f" counts {r['count_lo']}..{r['count_hi']}",
            flush=True,
        )
    result = json.loads(args.out.read_text()) if args.out.exists() else {}
    result["root_bounds"] = rows
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
