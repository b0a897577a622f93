"""Cheaper random numbers? The default (threefry bits, AS 241 by `ndtri`) against the options
`rng="splitmix64"` (SplitMix64 counters, `ndtri_block`) and `rng="threefry_fast"` (threefry's
bits, `ndtri_block`), and the levers measured on the way (each a variant of its own): the
last stop's `splitmix64` (`ndtri_fast`, the bits re-computed in two fusions), the halves of
the option apart, the scan unrolled, JAX's other key implementations ("rbg", "unsafe_rbg")
and normals from 32 bits; A/B in one process with the verifier's own chunk runner on every
device.

Each variant runs the same chunk runner (`_rollout.chunk_counter`, the default 32 blocks per
device) over the same blocks; only the key, the generator, the inversion or the scan differs.
The variants are alternated over `--repeats` rounds and the median of each is reported, so
that the machine's load (shared, noisy) hits them alike; the speed-ups are ratios to the
default ("threefry") measured in the same rounds (the medians' ratio and the median of the
per-round ratios). Recorded per measurement: wall-clock rollouts/s and rollouts per CPU second
of the process (steadier on a loaded machine), and the load average at each round. Also
checked per variant: the counts of a run do not depend on the chunk size (blocks per call 1
vs 32).

Writes benchmarks/results/rng_ab.json. Usage (the cartpole target, >= 3 M rollouts/s, in one
line; the default variant set is the three generators):

    python benchmarks/rng_ab.py --systems cartpole_softwalls --repeats 15

    python benchmarks/rng_ab.py [--quick] [--repeats N] [--systems ...] [--variants ... | --all]
        [--out PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
import types
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _machine import jax_machine
from jax import lax
from rollout_throughput import benchmark_plan

import sdlcs_jax as sj
from sdlcs_jax import _normal, _rollout
from sdlcs_jax._verify import sample_key

ROOT = Path(__file__).resolve().parents[1]
IMPLS = ("rbg", "unsafe_rbg")
SYSTEMS = ("cartpole_softwalls", "dual_manipulators")
BASELINE = "threefry"


def normal_32(key, shape):
    """Normals from 32 random bits each (u = (m + 1/2) 2^-32): half the bits, but the tails end
    at |z| = 6.2 (P(|Z| > 6.2) = 5.6e-10 lost): NOT exact float64 tails, measured only."""
    bits = jax.random.bits(key, shape, jnp.uint32).astype(jnp.float64)
    return _normal.ndtri((bits + 0.5) * 2.0**-32)


def threefry_ndtri_fast(key, shape):
    """Threefry bits inverted by `ndtri_fast` (the last stop's inversion, elementwise)."""
    return _normal.ndtri_fast(_normal.uniform_open(jax.random.bits(key, shape, jnp.uint64)))


def splitmix64_ndtri(seed, first, shape):
    """SplitMix64 bits inverted by the default `ndtri` (the option's generator alone)."""
    return _normal.ndtri(_normal.uniform_open(_normal.splitmix64_bits(seed, first, shape)))


def splitmix64_last_stop(seed, first, shape):
    """The last stop's `splitmix64`: `ndtri_fast` on every value, no barrier (XLA computed the
    bits twice, in the logarithm's fusion and in the rest)."""
    return _normal.ndtri_fast(_normal.uniform_open(_normal.splitmix64_bits(seed, first, shape)))


def splitmix64_no_barrier(seed, first, shape):
    """The option's `ndtri_block` without the barrier that computes the bits once."""
    return _normal.ndtri_block(_normal.uniform_open(_normal.splitmix64_bits(seed, first, shape)))


def _ndtri_near_one_rational(p):
    """`ndtri_near` with the central and the near-tail rationals as one, its coefficients
    selected per lane (one Horner pair instead of two)."""
    q = p - 0.5
    s = jnp.sqrt(-_normal.vector_log(jnp.minimum(p, 1.0 - p)))
    central = jnp.abs(q) <= 0.425
    x = jnp.where(central, 0.180625 - q * q, s - 1.6)

    def poly(c1, c2):
        acc = jnp.where(central, c1[-1], c2[-1])
        for a, b in zip(reversed(c1[:-1]), reversed(c2[:-1]), strict=True):
            acc = acc * x + jnp.where(central, a, b)
        return acc

    sign = jnp.where(central, q, jnp.where(q < 0, -1.0, 1.0))
    return sign * poly(_normal._A, _normal._C) / poly(_normal._B, _normal._D)


def splitmix64_one_rational(seed, first, shape):
    """The option with `_ndtri_near_one_rational` as its near branch."""
    u = lax.optimization_barrier(_normal.uniform_open(_normal.splitmix64_bits(seed, first, shape)))
    far = jnp.any(jnp.minimum(u, 1.0 - u) < _normal.NEAR_MIN)
    return lax.cond(far, _normal.ndtri_fast, _ndtri_near_one_rational, u)


def _lax_with_unroll(unroll: int):
    """`jax.lax` with `scan(..., unroll=unroll)`, to patch into `_rollout`."""
    names = {n: getattr(lax, n) for n in dir(lax) if not n.startswith("__")}
    return types.SimpleNamespace(**{**names, "scan": partial(lax.scan, unroll=unroll)})


def _key(plan, impl: str):
    """The plan's sample key (seed 0) re-made with another implementation, same seed data."""
    base = sample_key(plan, 0)
    if impl == "threefry2x32":
        return base
    seed = int(np.asarray(jax.random.key_data(base)).view(np.uint32)[-1])
    return jax.random.key(seed, impl=impl)


def _runner(spec, blocks_per_device: int):
    return _rollout.chunk_counter(spec, blocks_per_device)  # a fresh jit: traced at lowering


def _compiled(run, key, dyn, n_total, patch=None):
    """Lower and compile `run` with `_rollout`'s generator functions replaced by `patch`."""
    args = (key, jnp.int64(0), dyn, jnp.int64(n_total))
    saved = {name: getattr(_rollout, name) for name in (patch or {})}
    for name, fn in (patch or {}).items():
        setattr(_rollout, name, fn)
    try:
        return run.lower(*args).compile()
    finally:
        for name, fn in saved.items():
            setattr(_rollout, name, fn)


def _throughput(exe, key, dyn, blocks: int, calls: int) -> tuple[float, float, int]:
    """Rollouts per wall second and per CPU second of this process over `calls` chunks of
    `blocks` blocks (all dispatched at once), violations."""
    n_total = jnp.int64(2**62)
    t, c = time.perf_counter(), time.process_time()
    outs = [exe(key, jnp.int64(i * blocks), dyn, n_total) for i in range(calls)]
    viol = sum(int(o.violations) for o in outs)
    n = calls * blocks * _rollout.BLOCK
    return n / (time.perf_counter() - t), n / (time.process_time() - c), viol


def _counts(exe, key, dyn, blocks: int, samples: int) -> tuple[int, ...]:
    total, first = None, 0
    while first * _rollout.BLOCK < samples:
        c = exe(key, jnp.int64(first), dyn, jnp.int64(samples))
        v = tuple(int(x) for x in (c.valid, c.violations, c.lcp_failures))
        total = v if total is None else tuple(a + b for a, b in zip(total, v, strict=True))
        first += blocks
    assert total is not None
    return total


#: The options against the default (what `--variants` gives unless told otherwise).
OPTIONS = (BASELINE, "splitmix64", "threefry_fast")


def variant_table(spec) -> dict:
    """name -> (spec, key implementation, `_rollout` names replaced), every variant."""
    splitmix = dataclasses.replace(spec, rng="splitmix64")
    fast = dataclasses.replace(spec, rng="threefry_fast")
    return {
        BASELINE: (spec, "threefry2x32", None),
        "splitmix64": (splitmix, "threefry2x32", None),
        "threefry_fast": (fast, "threefry2x32", None),
        "splitmix64_last_stop": (splitmix, "threefry2x32",
                                 {"splitmix64_normal": splitmix64_last_stop}),
        "splitmix64_no_barrier": (splitmix, "threefry2x32",
                                  {"splitmix64_normal": splitmix64_no_barrier}),
        "threefry_ndtri_fast": (spec, "threefry2x32", {"normal": threefry_ndtri_fast}),
        "splitmix64_ndtri": (splitmix, "threefry2x32", {"splitmix64_normal": splitmix64_ndtri}),
        "splitmix64_scan_unroll_2": (splitmix, "threefry2x32", {"lax": _lax_with_unroll(2)}),
        "splitmix64_one_rational": (splitmix, "threefry2x32",
                                    {"splitmix64_normal": splitmix64_one_rational}),
        **{impl: (spec, impl, None) for impl in IMPLS},
        "threefry_normals_from_32_bits": (spec, "threefry2x32", {"normal": normal_32}),
    }  # fmt: skip


VARIANTS = (*OPTIONS, "splitmix64_last_stop", "splitmix64_no_barrier", "threefry_ndtri_fast",
            "splitmix64_ndtri", "splitmix64_scan_unroll_2", "splitmix64_one_rational", *IMPLS,
            "threefry_normals_from_32_bits")  # fmt: skip


def bench(name: str, rounds: int, calls: int, names: tuple[str, ...]) -> dict:
    plan, source = benchmark_plan(name)
    spec = _rollout.make_spec(plan.system, plan.task, "all", count=False)
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    table = variant_table(spec)
    variants = {v: table[v] for v in (BASELINE, *names) if v in table}
    exes, chunking = {}, {}
    for v, (sp, impl, patch) in variants.items():
        key = _key(plan, impl)
        (run, blocks), (run1, b1) = _runner(sp, 32), _runner(sp, 1)
        exes[v] = (_compiled(run, key, dyn, 2**62, patch), key, blocks)
        exe1 = _compiled(run1, key, dyn, 2**62, patch)
        samples = 5 * blocks * _rollout.BLOCK + 300
        big = _counts(exes[v][0], key, dyn, blocks, samples)
        small = _counts(exe1, key, dyn, b1, samples)
        chunking[v] = {"counts_32_blocks": big, "counts_1_block": small, "equal": big == small}
    rates: dict[str, list[float]] = {v: [] for v in variants}
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    viol: dict[str, float] = {}
    load: list[list[float]] = []
    for _ in range(rounds):
        load.append(list(os.getloadavg()))
        for v, (exe, key, blocks) in exes.items():
            r, c, k = _throughput(exe, key, dyn, blocks, calls)
            rates[v].append(r)
            cpu[v].append(c)
            viol[v] = k / (calls * blocks * _rollout.BLOCK)
    med = {v: statistics.median(r) for v, r in rates.items()}
    med_cpu = {v: statistics.median(r) for v, r in cpu.items()}
    pair = {v: statistics.median(a / b for a, b in zip(r, rates[BASELINE], strict=True))
            for v, r in rates.items()}  # fmt: skip
    out = {
        "plan": source,
        "normals_per_sample": spec.normals_per_sample,
        "samples_per_measurement": calls * exes[BASELINE][2] * _rollout.BLOCK,
        "baseline": BASELINE,
        "load_average_per_round": load,
        "variants": {
            v: {
                "median_rollouts_per_s": med[v],
                "median_rollouts_per_cpu_s": med_cpu[v],
                "all_rollouts_per_s": rates[v],
                "all_rollouts_per_cpu_s": cpu[v],
                "speedup_vs_threefry": med[v] / med[BASELINE],
                "median_of_round_ratios_vs_threefry": pair[v],
                "cpu_speedup_vs_threefry": med_cpu[v] / med_cpu[BASELINE],
                "violation_probability": viol[v],
                "chunking": chunking[v],
            }
            for v in variants
        },
    }
    for v in variants:
        print(
            f"{name:20s} {v:30s} {med[v] / 1e6:6.2f} M/s x{med[v] / med[BASELINE]:.2f} "
            f"(rounds x{pair[v]:.2f})  {med_cpu[v] / 1e6:6.2f} M/cpu-s "
            f"x{med_cpu[v] / med_cpu[BASELINE]:.2f}",
            flush=True,
        )
    return out


def main() -> None:
    sj.use_host_devices()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 rounds of 2 chunks (a smoke test)")
    ap.add_argument("--repeats", type=int, default=7, help="alternated rounds (default 7)")
    ap.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=SYSTEMS)
    ap.add_argument("--variants", nargs="+", default=list(OPTIONS), help=f"default {OPTIONS}")
    ap.add_argument("--all", action="store_true", help="every variant (levers included)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "rng_ab.json"))
    args = ap.parse_args()
    rounds, calls = (2, 2) if args.quick else (args.repeats, 8)
    names = VARIANTS if args.all else tuple(args.variants)
    unknown = set(names) - set(VARIANTS)
    if unknown:
        ap.error(f"unknown variants {sorted(unknown)}; expected {VARIANTS}")
    results = {
        "machine": jax_machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": "python benchmarks/rng_ab.py " + " ".join(sys.argv[1:]),
        "rounds": rounds,
        "targets_rollouts_per_s": {"cartpole_softwalls": 3e6, "dual_manipulators": 1.5e6},
        "benchmarks": {n: bench(n, rounds, calls, names) for n in args.systems},
        "load_average_at_end": list(os.getloadavg()),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
