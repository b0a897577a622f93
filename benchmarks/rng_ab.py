"""Cheaper random numbers? JAX's key implementations (threefry, the default; "rbg";
"unsafe_rbg"), normals from 32 bits instead of 64, the inversion with one division instead
of three, and SplitMix64 counters (`rng="splitmix64"`), A/B in one process on the cartpole and
the dual manipulators, with the verifier's own chunk runner on every device.

Each variant runs the same chunk runner (`_rollout.chunk_counter`, the default 32 blocks per
device) over the same blocks; only the key, the generator or the inversion differs. The
baseline "today" is the generator as it was before this benchmark's changes: threefry bits and
AS 241 with a division in each branch (`ndtri_three_divisions`, kept here). The variants are
alternated over `--rounds` rounds and the median throughput of each is reported, so that the
machine's load (shared, noisy) hits them alike; the speed-ups are ratios to "today" measured
in the same rounds, and the load average is recorded at each round. Also checked per variant:
the counts of a run do not depend on the chunk size (blocks per call 1 vs 32).

Writes benchmarks/results/rng_ab.json. Usage:

    python benchmarks/rng_ab.py [--quick] [--out PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _machine import machine
from rollout_throughput import benchmark_plan

import sdlcs_jax as sj
from sdlcs_jax import _normal, _rollout
from sdlcs_jax._verify import sample_key

ROOT = Path(__file__).resolve().parents[1]
IMPLS = ("rbg", "unsafe_rbg")
BASELINE = "today_threefry_three_divisions"


def ndtri_three_divisions(p):
    """AS 241 as it was before the one-division form: a quotient in each branch."""
    A, B, C, D, E, F = (_normal._A, _normal._B, _normal._C, _normal._D, _normal._E, _normal._F)
    q = p - 0.5
    r = 0.180625 - q * q
    central = q * _normal._poly(A, r) / _normal._poly(B, r)
    s = jnp.sqrt(-jnp.log(jnp.minimum(p, 1.0 - p)))
    tail = jnp.where(
        s <= 5.0,
        _normal._poly(C, s - 1.6) / _normal._poly(D, s - 1.6),
        _normal._poly(E, s - 5.0) / _normal._poly(F, s - 5.0),
    )
    return jnp.where(jnp.abs(q) <= 0.425, central, jnp.where(q < 0, -tail, tail))


def normal_today(key, shape):
    """Today's normals: threefry bits, three-division AS 241."""
    return ndtri_three_divisions(_normal.uniform_open(jax.random.bits(key, shape, jnp.uint64)))


def normal_32(key, shape):
    """Normals from 32 random bits each (u = (m + 1/2) 2^-32): half the bits, but the tails end
    at |z| = 6.2 (P(|Z| > 6.2) = 5.6e-10 lost): NOT exact float64 tails, measured only."""
    bits = jax.random.bits(key, shape, jnp.uint32).astype(jnp.float64)
    return ndtri_three_divisions((bits + 0.5) * 2.0**-32)


def _key(plan, impl: str):
    """The plan's sample key (seed 0) re-made with another implementation, same seed data."""
    base = sample_key(plan, 0)
    if impl == "threefry2x32":
        return base
    seed = int(np.asarray(jax.random.key_data(base)).view(np.uint32)[-1])
    return jax.random.key(seed, impl=impl)


def _runner(spec, blocks_per_device: int):
    return _rollout.chunk_counter(spec, blocks_per_device)  # a fresh jit: traced at lowering


def _compiled(run, key, dyn, n_total, normal_fn=None):
    args = (key, jnp.int64(0), dyn, jnp.int64(n_total))
    saved = _rollout.normal
    if normal_fn is not None:
        _rollout.normal = normal_fn
    try:
        return run.lower(*args).compile()
    finally:
        _rollout.normal = saved


def _throughput(exe, key, dyn, blocks: int, calls: int) -> tuple[float, int]:
    """Rollouts/s over `calls` chunks of `blocks` blocks (one in flight ahead), violations."""
    n_total = jnp.int64(2**62)
    t = time.perf_counter()
    outs = [exe(key, jnp.int64(i * blocks), dyn, n_total) for i in range(calls)]
    viol = sum(int(o.violations) for o in outs)
    return calls * blocks * _rollout.BLOCK / (time.perf_counter() - t), viol


def _counts(exe, key, dyn, blocks: int, samples: int) -> tuple[int, ...]:
    total, first = None, 0
    while first * _rollout.BLOCK < samples:
        c = exe(key, jnp.int64(first), dyn, jnp.int64(samples))
        v = tuple(int(x) for x in (c.valid, c.violations, c.lcp_failures))
        total = v if total is None else tuple(a + b for a, b in zip(total, v, strict=True))
        first += blocks
    assert total is not None
    return total


def bench(name: str, rounds: int, calls: int) -> dict:
    plan, source = benchmark_plan(name)
    spec = _rollout.make_spec(plan.system, plan.task, "all", count=False)
    splitmix = dataclasses.replace(spec, rng="splitmix64")
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    # name -> (spec, key implementation, normal generator patched in; None: the module's own)
    variants = {
        BASELINE: (spec, "threefry2x32", normal_today),
        "threefry_one_division": (spec, "threefry2x32", None),
        "splitmix64": (splitmix, "threefry2x32", None),
        **{f"{impl}_three_divisions": (spec, impl, normal_today) for impl in IMPLS},
        "threefry_normals_from_32_bits": (spec, "threefry2x32", normal_32),
    }
    exes, chunking = {}, {}
    for v, (sp, impl, fn) in variants.items():
        key = _key(plan, impl)
        (run, blocks), (run1, b1) = _runner(sp, 32), _runner(sp, 1)
        exes[v] = (_compiled(run, key, dyn, 2**62, fn), key, blocks)
        exe1 = _compiled(run1, key, dyn, 2**62, fn)
        samples = 5 * blocks * _rollout.BLOCK + 300
        big = _counts(exes[v][0], key, dyn, blocks, samples)
        small = _counts(exe1, key, dyn, b1, samples)
        chunking[v] = {"counts_32_blocks": big, "counts_1_block": small, "equal": big == small}
    rates: dict[str, list[float]] = {v: [] for v in variants}
    viol: dict[str, float] = {}
    load: list[list[float]] = []
    for _ in range(rounds):
        load.append(list(os.getloadavg()))
        for v, (exe, key, blocks) in exes.items():
            r, k = _throughput(exe, key, dyn, blocks, calls)
            rates[v].append(r)
            viol[v] = k / (calls * blocks * _rollout.BLOCK)
    med = {v: statistics.median(r) for v, r in rates.items()}
    base = med[BASELINE]
    out = {
        "plan": source,
        "normals_per_sample": spec.normals_per_sample,
        "samples_per_measurement": calls * exes[BASELINE][2] * _rollout.BLOCK,
        "baseline": BASELINE,
        "load_average_per_round": load,
        "variants": {
            v: {
                "median_rollouts_per_s": med[v],
                "all_rollouts_per_s": rates[v],
                "speedup_vs_today": med[v] / base,
                "violation_probability": viol[v],
                "chunking": chunking[v],
            }
            for v in variants
        },
    }
    for v in variants:
        print(f"{name:20s} {v:36s} {med[v] / 1e3:8.0f} k/s  x{med[v] / base:.2f}", flush=True)
    return out


def main() -> None:
    sj.use_host_devices()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "rng_ab.json"))
    args = ap.parse_args()
    rounds, calls = (2, 2) if args.quick else (7, 8)
    results = {
        "machine": machine(
            jax=jax.__version__,
            devices=[str(d) for d in jax.devices()],
            xla_flags=os.environ.get("XLA_FLAGS", ""),
        ),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "rounds": rounds,
        "targets_rollouts_per_s": {"cartpole_softwalls": 3e6, "dual_manipulators": 1.5e6},
        "benchmarks": {
            n: bench(n, rounds, calls) for n in ("cartpole_softwalls", "dual_manipulators")
        },
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
