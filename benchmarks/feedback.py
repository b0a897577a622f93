"""Feedback policies on the 12 paper (system, Delta) pairs: open-loop vs feedback after the fact
vs planned with feedback (issue 15).

For each pair, with the `contact="lcp"` task (the paper's contact form is a force at a
distance that no feedback undoes):

- open-loop: the stored plan verify/plans/<system>_miqpcc_lcp_d<Delta>.json;
- after the fact: the same inputs with TV-LQR gains along its modes (`lqr_gains`, unit
  weights), `with_gains`;
- planned: `plan_miqpcc(..., contact="lcp", feedback="lqr")` (closed-loop covariance, input
  chance constraints, re-planned until the modes repeat).

Each is verified on fresh samples (seed 1; the stored plans' golden counts use seed 0; the
planner draws no samples): P with its Clopper-Pearson 95 % interval, the saturation rate
(mean and worst over steps and inputs), the plan's cost. Writes benchmarks/results/feedback.json.

    python benchmarks/feedback.py [--quick] [--samples N] [--time-limit S] [--systems ...]

`--quick`: the cartpole only, 20k samples, 10 s per MIQP (a smoke test, not the table).
`--feedback-forces lambda_u planned`: also plan with `feedback_forces="planned"` (the
closed-loop covariance's parametric spread at the last plan's own forces; key
`planned_forces_planned`), beside the paper's worst case (key `planned`); `--first-point erm`
the MIQPs' first incumbent from the ERM modes (`MIQPSettings.first_point`); `--deltas` a subset.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import jax
import numpy as np
from _machine import machine

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.paper._tables import LCP_VARIANT_TASK
from sdlcs_jax.planners import plan_miqpcc

ROOT = Path(__file__).resolve().parents[1]
SEED = 1


def _verified(plan, samples: int) -> dict:
    rep = sj.verify(plan, samples, SEED, progress=False)
    sat = rep.saturation
    delta = plan.task.delta
    return {
        "cost": plan.objective,
        "P": rep.probability,
        "ci": list(rep.ci),
        "keeps_promise": rep.ci[1] <= delta,
        "saturation_mean": None if sat is None else float(sat.mean()),
        "saturation_max": None if sat is None else float(sat.max()),
        "mode_agreement": rep.mode_agreement,
        "rollouts_per_s": rep.rollouts_per_s,
    }


def one_pair(
    name: str,
    delta: float,
    samples: int,
    time_limit: float,
    forces=("lambda_u",),
    first_point: str = "solver",
) -> dict:
    stored = sj.load_plan(ROOT / "verify" / "plans" / f"{name}_miqpcc_lcp_d{delta:g}.json")
    out: dict = {"system": name, "delta": delta, "samples": samples}
    out["open_loop"] = _verified(stored, samples)
    K = sj.lqr_gains(stored.system, stored.task, stored)
    out["after_the_fact"] = _verified(sj.with_gains(stored, K), samples)
    system, task = systems.get(name, delta, **LCP_VARIANT_TASK.get(name, {}))
    for f in forces:  # "planned" (the paper's lambda_u worst case), "planned_planned" ...
        key = "planned" if f == "lambda_u" else f"planned_forces_{f}"
        out[key] = _planned(system, task, samples, time_limit, f, first_point)
    return out


def _planned(
    system, task, samples: int, time_limit: float, forces: str, first_point: str = "solver"
) -> dict:
    """plan_miqpcc(feedback="lqr", feedback_forces=forces), verified; or the planner's error."""
    t = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            plan = plan_miqpcc(
                system,
                task,
                contact="lcp",
                feedback="lqr",
                feedback_forces=forces,
                time_limit=time_limit,
                first_point=first_point,
            )
        rec = _verified(plan, samples)
        s = plan.settings
        rec |= {
            "status": plan.status,
            "gap": plan.gap if np.isfinite(plan.gap) else None,
            "iterations": s["feedback_iterations"],
            "stopped": s["feedback_stopped"],
            "uncontrollable_steps": len(s["feedback_uncontrollable_steps"]),
            "paper_steps": len(s["feedback_paper_steps"]),
            "warnings": [str(w.message) for w in caught],
        }
    except sj.PlanningError as exc:
        rec = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}"}
    rec["planner_wall_s"] = time.perf_counter() - t
    rec["feedback_forces"] = forces
    return rec


def main() -> None:
    sj.use_host_devices()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--samples", type=int, default=None)
    ap.add_argument("--time-limit", type=float, default=None, help="seconds per MIQP")
    ap.add_argument("--systems", nargs="+", default=None)
    ap.add_argument("--deltas", nargs="+", type=float, default=None, help="default: the paper's")
    ap.add_argument(
        "--first-point",
        default="solver",
        choices=["solver", "erm"],
        help="the MIQPs' first incumbent (MIQPSettings.first_point; default the solver's)",
    )
    ap.add_argument(
        "--feedback-forces",
        nargs="+",
        default=["lambda_u"],
        choices=["lambda_u", "planned"],
        help="plan with each (feedback_forces of plan_miqpcc; default the paper's lambda_u)",
    )
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "feedback.json"))
    args = ap.parse_args()
    samples = args.samples or (20_000 if args.quick else 1_000_000)
    limit = args.time_limit or (10.0 if args.quick else 60.0)
    names = args.systems or (["cartpole_softwalls"] if args.quick else list(systems.names()))
    results: dict = {
        "machine": machine(jax=jax.__version__, devices=[str(d) for d in jax.devices()]),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "settings": {
            "samples": samples,
            "seed": SEED,
            "time_limit": limit,
            "quick": args.quick,
            "feedback_forces": args.feedback_forces,
            "first_point": args.first_point,
        },
        "targets": {
            "planned": "upper CI <= Delta at every paper Delta, cost <= the open-loop lcp plan's"
        },
        "pairs": [],
    }
    for name in names:
        for delta in sorted(args.deltas or systems.benchmark(name).paper_deltas):
            rec = one_pair(
                name, delta, samples, limit, tuple(args.feedback_forces), args.first_point
            )
            results["pairs"].append(rec)
            o, a = rec["open_loop"], rec["after_the_fact"]
            planned = []
            for key in (k for k in rec if k.startswith("planned")):
                p = rec[key]
                planned.append(
                    f"{key} "
                    + (
                        p["error"]
                        if "error" in p
                        else (
                            f"P={p['P']:.4g} [{p['ci'][1]:.3g}] cost={p['cost']:.4g} "
                            f"sat={p['saturation_max']:.2g}"
                        )
                    )
                )
            print(
                f"{name:20s} {delta:<6g} open P={o['P']:.4g} cost={o['cost']:.4g} | "
                f"after P={a['P']:.4g} sat={a['saturation_max']:.2g} | " + " | ".join(planned),
                flush=True,
            )
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
