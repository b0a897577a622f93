"""Verifier throughput: rollouts per second for the three benchmarks, against a sequential
numpy baseline measured in the same run; growth with the sample count and with n_c.

Writes benchmarks/results/rollout_throughput.json. Usage:

    python benchmarks/rollout_throughput.py [--quick] [--out PATH]

`--quick` uses smaller sample counts (for a smoke test; not for the README's numbers).
`--feedback-only` runs only the feedback case (each benchmark's plan with TV-LQR gains
against the same plan open-loop, alternated in one process; the target is a ratio >= 0.8).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from _machine import jax_machine

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax._plan import plan_from_inputs
from sdlcs_jax._plan_io import load_plan
from sdlcs_jax._reference import verify_numpy
from sdlcs_jax._verify import verify

ROOT = Path(__file__).resolve().parents[1]


def benchmark_plan(name: str):
    """The stored MIQPCC plan at the paper's largest Delta, else a fixed open-loop input."""
    stored = sorted((ROOT / "verify" / "plans").glob(f"{name}_miqpcc_*.json"))
    if stored:
        return load_plan(stored[0]), stored[0].name
    system, task = systems.get(name)
    u = np.zeros((task.horizon, system.nu))
    u[:3] = 1.0
    return plan_from_inputs(system, task, u), "open-loop input"


def friction_like_system(nc: int):
    """A random system with nc complementarity channels: soft contacts plus one friction cone."""
    rng = np.random.default_rng(nc)
    nx = 4
    A = np.eye(nx) + 0.03 * rng.normal(size=(nx, nx))
    B = 0.03 * rng.normal(size=(nx, 1))
    C = 0.03 * rng.normal(size=(nx, nc))
    D = rng.normal(size=(nc, nx))
    M = rng.normal(size=(nc, nc))
    F0 = M @ M.T / nc + 0.1 * np.eye(nc)

    def model(p):
        F = sj._lcs.jnp.asarray(F0) + p["s"] * sj._lcs.jnp.eye(nc)
        return sj.lcs(A=A, B=B, C=C, D=D, E=np.zeros((nc, 1)), F=F, h=np.full(nc, 0.05))

    system = sj.SDLCS(model, {"s": 0.0}, {"s": 1e-3}, W=1e-6 * np.eye(nx))
    task = sj.Task(
        horizon=20,
        dt=0.03,
        x0=np.zeros(nx),
        Q=np.zeros((nx, nx)),
        R=[[1.0]],
        constraints=[sj.upper(0, 1.0, nx, 0.1, "all", "x1")],
        epsilon=0.01,
        big_m=100.0,
        lambda_u=np.full(nc, 10.0),
        delta=0.2,
    )
    return plan_from_inputs(system, task, np.full((20, 1), 0.5))


def timed_verify(plan, samples: int, seed: int = 0) -> dict:
    report = verify(plan, samples, seed, progress=False)
    return {
        "samples": samples,
        "wall_s": report.wall_s,
        "compile_s": report.compile_s,
        "rollouts_per_s": report.rollouts_per_s,
        "violation_probability": report.probability,
        "solver": report.solver,
    }


def profile(plan, blocks: int = 200) -> dict:
    """Where the time goes: drawing the random numbers alone vs the whole rollout, per sample.

    Both on one device (no sharding), over the same `blocks` random-number blocks.
    """
    import jax.numpy as jnp
    from jax import lax

    from sdlcs_jax import _rollout

    spec = _rollout.make_spec(plan.system, plan.task, "all")
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    key = jax.random.key(0)
    ids = jnp.arange(blocks, dtype=jnp.int64)  # int64 block ids and totals, as the verifier
    lanes = _rollout.BLOCK

    def rng_only(ids):
        def one(b):
            return sum(jnp.sum(a) for a in _rollout._draw(spec, key, b))

        return jnp.sum(lax.map(one, ids))

    def full(ids):
        def one(b):
            out = _rollout._block(spec, key, b, dyn, jnp.int64(2**63 - 1), record=False)
            return out.violations

        return jnp.sum(lax.map(one, ids))

    out = {"samples": blocks * lanes, "normals_per_sample": spec.normals_per_sample}
    for name, fn in (("random_numbers_only", rng_only), ("full_rollout", full)):
        f = jax.jit(fn)
        f(ids).block_until_ready()
        best = min(_timed(f, ids) for _ in range(3))
        out[f"{name}_us_per_sample"] = 1e6 * best / (blocks * lanes)
    out["random_fraction"] = (
        out["random_numbers_only_us_per_sample"] / out["full_rollout_us_per_sample"]
    )
    return out


def feedback_ratio(plan, samples: int, repeats: int = 7) -> dict:
    """Rollouts/s of `plan` open-loop and as a policy with TV-LQR gains (unit weights), in
    alternation (open, feedback, open, ...) after one warm-up call each; medians and ratio.

    Two clocks: the verifier's own rate (samples over its sampling wall time) and samples over
    the process CPU time of the whole `verify` call (both devices' threads; less sensitive to
    other processes on a loaded machine, and it includes the replay and set-up)."""
    policy = sj.with_gains(plan, sj.lqr_gains(plan.system, plan.task, plan))
    for p in (plan, policy):  # compile both first
        verify(p, 1024, 0, progress=False)
    rates: dict[str, list[float]] = {"open_loop": [], "feedback": []}
    cpu: dict[str, list[float]] = {"open_loop": [], "feedback": []}
    for r in range(repeats):
        for label, p in (("open_loop", plan), ("feedback", policy)):
            c = time.process_time()
            rates[label].append(verify(p, samples, r, progress=False).rollouts_per_s)
            cpu[label].append(samples / (time.process_time() - c))
    med = {k: float(np.median(v)) for k, v in rates.items()}
    med_cpu = {k: float(np.median(v)) for k, v in cpu.items()}
    pairs = [f / o for f, o in zip(rates["feedback"], rates["open_loop"], strict=True)]
    return {
        "samples": samples,
        "repeats": repeats,
        "open_loop_rollouts_per_s": rates["open_loop"],
        "feedback_rollouts_per_s": rates["feedback"],
        "median_open_loop": med["open_loop"],
        "median_feedback": med["feedback"],
        "ratio": med["feedback"] / med["open_loop"],
        "pair_ratios": pairs,
        "pair_ratio_median": float(np.median(pairs)),
        "open_loop_per_cpu_s": cpu["open_loop"],
        "feedback_per_cpu_s": cpu["feedback"],
        "ratio_cpu": med_cpu["feedback"] / med_cpu["open_loop"],
        "target_ratio": 0.8,
    }


def _timed(f, *args) -> float:
    t = time.perf_counter()
    f(*args).block_until_ready()
    return time.perf_counter() - t


def main() -> None:
    sj.use_host_devices()  # one XLA device per core, as the CLI does
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--feedback-only", action="store_true")
    ap.add_argument(
        "--repeats", type=int, default=7, help="alternated open-loop/feedback pairs (default 7)"
    )
    default_out = ROOT / "benchmarks" / "results" / "rollout_throughput.json"
    ap.add_argument("--out", default=str(default_out))
    args = ap.parse_args()
    # The largest size first: its wall time includes the compilation (the "1e6 samples in
    # under 5 s including compilation" target); the later call reuses the compiled code.
    sizes = (10**5, 10**4) if args.quick else (10**6, 10**5)
    baseline_n = 50 if args.quick else 300
    results: dict = {
        "machine": jax_machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "benchmarks": {},
    }
    fb_samples = 2**16 if args.quick else 2**19
    if args.feedback_only:
        results["feedback"] = {}
        for name in systems.names():
            plan, source = benchmark_plan(name)
            rec = feedback_ratio(plan, fb_samples, args.repeats) | {"plan": source}
            results["feedback"][name] = rec
            print(
                f"{name:22s} feedback / open-loop = {rec['ratio']:.2f} "
                f"(per CPU second {rec['ratio_cpu']:.2f}, "
                f"median pair {rec['pair_ratio_median']:.2f})"
            )
        suffix = "_quick" if args.quick else ""
        out = Path(args.out).with_name(f"rollout_throughput_feedback{suffix}.json")
        out.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {out}")
        return
    for name in systems.names():
        plan, source = benchmark_plan(name)
        entry = {"plan": source, "jax": [timed_verify(plan, n) for n in sizes]}
        entry["first_call_wall_s_including_compile"] = entry["jax"][0]["wall_s"]
        base = verify_numpy(plan, baseline_n, seed=0)
        entry["numpy_sequential"] = base
        best = max(r["rollouts_per_s"] for r in entry["jax"])
        entry["speedup_vs_numpy"] = best / base["rollouts_per_s"]
        entry["profile_one_device"] = profile(plan, 20 if args.quick else 200)
        entry["feedback"] = feedback_ratio(plan, fb_samples)
        # the "1e6 samples in < 5 s including compilation" target: a fresh process would
        # compile; here the compile time of the first call is reported separately.
        results["benchmarks"][name] = entry
        print(
            f"{name:22s} best {best / 1e3:9.0f} k/s  numpy {base['rollouts_per_s']:7.0f}/s  "
            f"x{entry['speedup_vs_numpy']:,.0f}"
        )
    plan, _ = benchmark_plan("sliding_box")
    scale = (10**3, 10**4, 10**5) if args.quick else (10**3, 10**4, 10**5, 10**6, 10**7)
    results["sample_scaling_sliding_box"] = [timed_verify(plan, n) for n in scale]
    results["nc_scaling"] = []
    for nc in (2, 3, 4, 5, 6, 8):
        rec = timed_verify(friction_like_system(nc), min(sizes))
        rec["nc"] = nc
        results["nc_scaling"].append(rec)
        print(f"nc={nc}: {rec['rollouts_per_s'] / 1e3:8.0f} k/s ({rec['solver']})")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
