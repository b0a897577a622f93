"""The margin model's compiled chunk against the exact model's, without `verify` around it:
the chunk executables (32 blocks of 1,024 samples, 4 calls per timing) of exact, margin,
margin before the fix (`MarginRestacked`: per-channel re-stack) and exact compiled a second
time (the noise floor), alternated repeat after repeat, medians. Also counts the loop fusions
that contain a concatenate in each compiled program (the re-stack's trace).

    python benchmarks/contact_ab.py [--plan FILE] [--margin M] [--repeats R]

Prints the ratios (rate / exact's; also the median of each repeat's own ratio); writes
nothing (docs/contact.md quotes a run).
"""

from __future__ import annotations

import argparse
import re
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
from contact_models import model_of

import sdlcs_jax as sj
from sdlcs_jax import _rollout, _runner, _verify

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--plan", default="sliding_box_miqpcc_d0.1.json")
    ap.add_argument("--margin", default="0.001")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    plan = sj.load_plan(ROOT / "verify" / "plans" / args.plan)
    labels = ["exact", f"margin:{args.margin}", f"restacked-margin:{args.margin}", "exact again"]
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    key = _verify.sample_key(plan, 0)
    n = jnp.int32(1 << 20)
    run = {}
    for label in labels:
        model = model_of(label.removesuffix(" again"))
        entry = _runner.compiled_runner(plan, "all", None, False, 32, model)
        compiled = entry.run.lower(key, jnp.int32(0), dyn, n).compile()
        fusions = re.findall(r"^%fused_computation[\w.\-]* .*?^\}", compiled.as_text(), re.S | re.M)
        print(label, "fusions with a concatenate:", sum("concatenate(" in f for f in fusions))
        jax.block_until_ready(compiled(key, jnp.int32(0), dyn, n))
        run[label] = compiled
    times: dict[str, list[float]] = {s: [] for s in labels}
    for r in range(args.repeats):
        for label in labels if r % 2 == 0 else labels[::-1]:
            t0 = time.perf_counter()
            for b in range(4):
                jax.block_until_ready(run[label](key, jnp.int32(32 * b), dyn, n))
            times[label].append(time.perf_counter() - t0)
    med = {s: statistics.median(v) for s, v in times.items()}
    print({s: f"{med[s] * 1e3:.0f} ms, rate ratio {med['exact'] / med[s]:.3f}" for s in labels})
    # each repeat's own ratio (timings next to each other), then the median over repeats
    paired = {
        s: statistics.median(e / t for e, t in zip(times["exact"], times[s], strict=True))
        for s in labels[1:]
    }
    print("paired rate ratios to exact:", {s: round(v, 3) for s, v in paired.items()})


if __name__ == "__main__":
    main()
