"""Does the plan keep its promise? The paper's state covariance against the covariance along
the plan's own contact modes (`plan_miqpcc(..., sigma_x="modes")`), both with
`contact="lcp"`, every benchmark at every paper Delta, verified with the same samples.

For each plan: the obtained violation probability with its 95 % Clopper-Pearson interval,
the objective, the planner time, and the terminal state's planned std (the plan's
Sigma_x[N]) beside the std of 20,000 verified samples.

Writes benchmarks/results/sigma_x_modes.json. Usage:

    python benchmarks/sigma_x_modes.py [--systems NAME ...] [--samples N] [--time-limit S]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from _machine import machine

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper import LCP_VARIANT_TASK
from sdlcs_jax.planners import plan_miqpcc

ROOT = Path(__file__).resolve().parents[1]


def one(name: str, delta: float, sigma_x: str, samples: int, time_limit: float) -> dict:
    system, task = systems.get(name, delta, **LCP_VARIANT_TASK.get(name, {}))
    t = time.perf_counter()
    plan = plan_miqpcc(system, task, contact="lcp", sigma_x=sigma_x, time_limit=time_limit)
    seconds = time.perf_counter() - t
    rep = sj.verify(plan, samples, seed=0, progress=False)
    xN = sj.trajectories(plan, 20_000, seed=1)["x"][:, -1]
    return {
        "system": name,
        "delta": delta,
        "sigma_x": sigma_x,
        "status": plan.status,
        "gap": plan.gap,
        "objective": plan.objective,
        "planner_s": seconds,
        "iterations": plan.settings.get("sigma_x_iterations", 0),
        "violation_probability": rep.probability,
        "ci": list(rep.ci),
        "verdict": rep.verdict,
        "terminal_std_planned": np.sqrt(np.diag(np.asarray(plan.Sigma_x[-1]))).tolist(),
        "terminal_std_sampled": xN.std(axis=0).tolist(),
    }


def main() -> None:
    sj.use_host_devices()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="+", default=list(systems.names()))
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "sigma_x_modes.json"))
    args = ap.parse_args()
    runs = []
    for name in args.systems:
        for delta in systems.benchmark(name).paper_deltas:
            for mode in ("paper", "modes"):
                r = one(name, delta, mode, args.samples, args.time_limit)
                runs.append(r)
                print(
                    f"{name:20s} Delta {delta:<6g} sigma_x={mode:<6} {r['status']:<10} "
                    f"J {r['objective']:.4f}  P {r['violation_probability']:.2e} "
                    f"[{r['ci'][0]:.2e}, {r['ci'][1]:.2e}] {r['verdict']:<12} "
                    f"{r['planner_s']:.1f} s",
                    flush=True,
                )
    out = {
        "machine": machine(jax=jax.__version__),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "samples": args.samples,
        "time_limit": args.time_limit,
        "contact": "lcp",
        "runs": runs,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
