"""Verifier throughput under each contact model (exact, margin, regularised), as ratios against
the exact model measured in the same run: the models alternate, repeat after repeat, and the
median of each is compared, as is the median over repeats of each repeat's own ratio (runs
next to each other in time; this machine is shared, single timings are noise).

Writes benchmarks/results/contact_models.json. Usage:

    python benchmarks/contact_models.py [--quick] [--repeats R] [--systems NAME ...] [--out PATH]

`--quick` uses fewer samples and repeats (a smoke test; not for the documented numbers);
`--repeats` sets the alternated repeats (default 5; more on a loaded machine).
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
    "sliding_box": (
        "sliding_box_miqpcc_d0.1.json",
        "margin:0.001",
        "regularised:0.001",
        "restacked-margin:0.001",
    ),
    "dual_manipulators": ("dual_manipulators_miqpcc_d0.3.json", "margin:0.01", "regularised:0.01"),
}


class MarginRestacked(sj.contact.Margin):
    """The margin model as it was before the fix (kept here for the A/B in the same run): q
    and the gap sliced per channel and re-stacked. Same numbers as `Margin`; in the compiled
    rollout the re-stack is a concatenate inside the step loop's contact-mode fusion."""

    @property
    def name(self) -> str:
        return "restacked-" + super().name

    def shift(self, q):
        import jax.numpy as jnp

        m = self._per_channel(q.shape[0])
        return jnp.stack([q[i] - m[i] if m[i] else q[i] for i in range(q.shape[0])])

    def gap(self, y, lam):
        import jax.numpy as jnp

        m = self._per_channel(y.shape[0])
        return jnp.stack([y[i] + m[i] if m[i] else y[i] for i in range(y.shape[0])])


def model_of(spec: str):
    """The contact model a benchmark label names (`restacked-margin:M`: `MarginRestacked`)."""
    if spec.startswith("restacked-"):
        return MarginRestacked(sj.contact.parse(spec.removeprefix("restacked-")).m)
    return sj.contact.parse(spec)


def xla_cost(plan, spec: str) -> dict:
    """XLA's cost analysis of one compiled chunk (flops, bytes accessed): a count of the work
    that does not depend on the machine's load."""
    import jax.numpy as jnp

    from sdlcs_jax import _rollout, _runner, _verify

    model = model_of(spec)
    entry = _runner.compiled_runner(plan, "all", None, False, 1, model)
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    args = (_verify.sample_key(plan, 0), jnp.int32(0), dyn, jnp.int32(1 << 20))
    cost = entry.run.lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {k: float(cost[k]) for k in ("flops", "bytes accessed") if k in cost}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None, help="alternated repeats (default 5)")
    ap.add_argument("--systems", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "contact_models.json"))
    args = ap.parse_args()
    samples, repeats = (65_536, 2) if args.quick else (131_072, 5)
    repeats = args.repeats or repeats
    out = {
        "machine": machine(jax=jax.__version__, sdlcs_jax=sj.__version__),
        "devices": len(jax.devices()),
        "samples": samples,
        "repeats": repeats,
        "target": "margin and regularised within 10 % of exact (ratio >= 0.9)",
        "systems": {},
    }
    for name, (file, *models) in CASES.items():
        if name not in args.systems:
            continue
        plan = sj.load_plan(ROOT / "verify" / "plans" / file)
        specs = ["exact", *models]
        for spec in specs:  # compile outside the timings
            sj.verify(plan, 1024, contact_model=model_of(spec), progress=False)
        rates: dict[str, list[float]] = {s: [] for s in specs}
        for r in range(repeats):
            order = specs if r % 2 == 0 else specs[::-1]
            for spec in order:
                rep = sj.verify(plan, samples, r, contact_model=model_of(spec), progress=False)
                rates[spec].append(rep.rollouts_per_s)
        med = {s: statistics.median(v) for s, v in rates.items()}
        # each repeat's ratio of runs next to each other in time: robust to a load that
        # drifts over the run (the median of the medians is not, at a load of 15)
        paired = {
            s: statistics.median(a / b for a, b in zip(rates[s], rates["exact"], strict=True))
            for s in models
        }
        cost = {s: xla_cost(plan, s) for s in specs}
        out["systems"][name] = {
            "plan": file,
            "rollouts_per_s": rates,
            "median_rollouts_per_s": med,
            "ratio_to_exact": {s: med[s] / med["exact"] for s in models},
            "paired_ratio_to_exact": paired,
            "xla_cost": cost,
            "xla_flops_ratio_to_exact": {
                s: cost[s]["flops"] / cost["exact"]["flops"] for s in models if "flops" in cost[s]
            },
        }
        flops = out["systems"][name]["xla_flops_ratio_to_exact"]
        print(
            name,
            {s: f"{med[s] / med['exact']:.3f} (paired {paired[s]:.3f})" for s in models},
            "flops",
            flops,
            flush=True,
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
