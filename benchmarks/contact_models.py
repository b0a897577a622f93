"""Verifier throughput under each contact model (exact, margin, regularised), as ratios against
the exact model measured in the same run: the models alternate, repeat after repeat, and the
median of each is compared (this machine is shared; single timings are noise).

Writes benchmarks/results/contact_models.json. Usage:

    python benchmarks/contact_models.py [--quick] [--out PATH]

`--quick` uses fewer samples and repeats (a smoke test; not for the documented numbers).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import jax
from _machine import machine

import sdlcs_jax as sj

ROOT = Path(__file__).resolve().parents[1]

#: A stored plan per benchmark, and a non-exact parameter of each model (in the range the
#: sweeps of docs/results.md look at).
CASES = {
    "cartpole_softwalls": (
        "cartpole_softwalls_miqpcc_d0.1.json",
        "margin:0.0015",
        "regularised:0.001",
    ),
    "sliding_box": ("sliding_box_miqpcc_d0.1.json", "margin:0.001", "regularised:0.001"),
    "dual_manipulators": ("dual_manipulators_miqpcc_d0.3.json", "margin:0.01", "regularised:0.01"),
}


def xla_cost(plan, spec: str) -> dict:
    """XLA's cost analysis of one compiled chunk (flops, bytes accessed): a count of the work
    that does not depend on the machine's load."""
    import jax.numpy as jnp

    from sdlcs_jax import _rollout, _runner, _verify

    model = sj.contact.parse(spec)
    entry = _runner.compiled_runner(plan, "all", None, False, 1, model)
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    args = (_verify.sample_key(plan, 0), jnp.int32(0), dyn, jnp.int32(1 << 20))
    cost = entry.run.lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {k: float(cost[k]) for k in ("flops", "bytes accessed") if k in cost}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "contact_models.json"))
    args = ap.parse_args()
    samples, repeats = (65_536, 2) if args.quick else (131_072, 5)
    out = {
        "machine": machine(jax=jax.__version__, sdlcs_jax=sj.__version__),
        "devices": len(jax.devices()),
        "samples": samples,
        "repeats": repeats,
        "target": "margin and regularised within 10 % of exact (ratio >= 0.9)",
        "systems": {},
    }
    for name, (file, *models) in CASES.items():
        plan = sj.load_plan(ROOT / "verify" / "plans" / file)
        specs = ["exact", *models]
        for spec in specs:  # compile outside the timings
            sj.verify(plan, 1024, contact_model=spec, progress=False)
        rates: dict[str, list[float]] = {s: [] for s in specs}
        for r in range(repeats):
            order = specs if r % 2 == 0 else specs[::-1]
            for spec in order:
                rep = sj.verify(plan, samples, r, contact_model=spec, progress=False)
                rates[spec].append(rep.rollouts_per_s)
        med = {s: statistics.median(v) for s, v in rates.items()}
        cost = {s: xla_cost(plan, s) for s in specs}
        out["systems"][name] = {
            "plan": file,
            "rollouts_per_s": rates,
            "median_rollouts_per_s": med,
            "ratio_to_exact": {s: med[s] / med["exact"] for s in models},
            "xla_cost": cost,
            "xla_flops_ratio_to_exact": {
                s: cost[s]["flops"] / cost["exact"]["flops"] for s in models if "flops" in cost[s]
            },
        }
        flops = out["systems"][name]["xla_flops_ratio_to_exact"]
        print(name, {s: f"{med[s] / med['exact']:.3f}" for s in models}, "flops", flops, flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
