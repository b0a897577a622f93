"""Does a plan survive the linearisation? Every stored cart-pole plan verified on the linear
LCS (the exact LCP, the verdict CI checks) and on the nonlinear cart-pole with spring walls
(`sdlcs_jax.cartpole_nonlinear`), with the same samples; plus the RK4 substep
convergence on one plan.

Writes benchmarks/results/cartpole_nonlinear.json and prints a Markdown table. Usage:

    python benchmarks/cartpole_nonlinear.py [--quick] [--samples N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np
from _machine import machine

import sdlcs_jax as sj
from sdlcs_jax import cartpole_nonlinear as cn

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--samples", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out", default=str(ROOT / "benchmarks" / "results" / "cartpole_nonlinear.json")
    )
    args = ap.parse_args()
    samples = args.samples or (2048 if args.quick else 20_000)
    files = sorted((ROOT / "verify" / "plans").glob("cartpole_softwalls_*.json"))
    rows = []
    for f in files:
        plan = sj.load_plan(f)
        events = "terminal" if plan.method in ("erm", "ccc") else "all"
        lin = sj.verify(plan, samples, args.seed, events=events, progress=False)
        non = cn.verify(plan, samples, args.seed, events=events)
        cont = cn.verify(plan, samples, args.seed, events=events, physics="linear")
        rows.append(
            {
                "plan": f.name,
                "events": events,
                "delta": sj._verify.planned_delta(plan),
                "linear_lcp": {"p": lin.probability, "ci": list(lin.ci)},
                "continuous_linear": {"p": cont.probability, "ci": list(cont.ci)},
                "nonlinear": {
                    "p": non.probability,
                    "ci": list(non.ci),
                    "per_constraint": non.per_constraint,
                },
            }
        )
        print(
            f"{f.name:45s} {events:8s} LCS {lin.probability:.4f}  "
            f"continuous linear {cont.probability:.4f}  nonlinear {non.probability:.4f}",
            flush=True,
        )
    # RK4 convergence: the states of one plan's first samples at 10, 20, 40 and 80 substeps
    plan = sj.load_plan(ROOT / "verify" / "plans" / "cartpole_softwalls_miqpcc_lcp_d0.1.json")
    ref = cn.states(plan, 256, args.seed, substeps=160)
    conv = {
        str(s): float(np.max(np.abs(cn.states(plan, 256, args.seed, substeps=s) - ref)))
        for s in (10, 20, 40, 80)
    }
    print("max |x(substeps) - x(160)|:", conv)
    data = {
        "machine": machine(jax=jax.__version__, sdlcs_jax=sj.__version__),
        "samples": samples,
        "seed": args.seed,
        "substeps": cn.SUBSTEPS,
        "rows": rows,
        "convergence_max_abs_vs_160_substeps": conv,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
