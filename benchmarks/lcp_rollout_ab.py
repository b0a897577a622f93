"""Dual manipulators' rollouts/s: this tree against a baseline commit, in one process.

The baseline's `sdlcs_jax` is extracted with `git archive` (default: the commit this branch
started from, 3fb6ff4) into a temporary folder and imported under another name, so that both
run the verifier's own chunk runner (`_rollout.chunk_counter`, 32 blocks per device, every
device) on the same plan, seed and blocks, alternated over `--repeats` rounds (the machine is
shared: the load hits both alike; the JSON records the load average per round). Each
generator ("threefry", the default, and "splitmix64") is measured for both trees. Checked
before timing: the counts of every variant equal the baseline's with the same generator on
the same blocks (the solver change must not move a count).

`--check-plans N` instead verifies every stored plan in verify/plans with both trees (N
samples, seed 0, both generators) and compares the whole report but its clocks (counts,
per-constraint and per-step rates, mode agreement, replay): they must be equal (written to
benchmarks/results/lcp_rollout_ab_plans.json, or `--out`).

Reported: median rollouts per wall second and per CPU second of the process, and their
ratios to the baseline's threefry (today's default) and to the baseline with the same
generator. Writes benchmarks/results/lcp_rollout_ab.json. Usage:

    python benchmarks/lcp_rollout_ab.py [--quick] [--repeats 7] [--baseline REV] [--out PATH]
    python benchmarks/lcp_rollout_ab.py --check-plans 20000
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "3fb6ff4"
SYSTEMS = {"dual_manipulators": 1.5e6, "cartpole_softwalls": 3.0e6}  # the targets
RNGS = ("threefry", "splitmix64")
BLOCK = 1024  # samples per block (`_rollout.BLOCK`, the same in both trees)


def baseline_package(rev: str, folder: Path):
    """`sdlcs_jax` at `rev`, imported as `sdlcs_jax_baseline` (its imports are relative)."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "src/sdlcs_jax"],
        check=True,
        capture_output=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    (folder / "src" / "sdlcs_jax").rename(folder / "sdlcs_jax_baseline")
    sys.path.insert(0, str(folder))
    return importlib.import_module("sdlcs_jax_baseline")


def runners(pkg, plan_file: Path, blocks: int) -> dict:
    """Per generator: (compiled chunk runner, key, dyn, blocks per call, solver) for `pkg`."""
    import jax.numpy as jnp

    rollout = importlib.import_module(f"{pkg.__name__}._rollout")
    plan = importlib.import_module(f"{pkg.__name__}._plan_io").load_plan(plan_file)
    key = importlib.import_module(f"{pkg.__name__}._verify").sample_key(plan, 0)
    out = {}
    for rng in RNGS:
        spec = rollout.make_spec(plan.system, plan.task, "all", count=False, rng=rng)
        dyn = rollout.plan_arrays(plan.task, plan.u, plan.z)
        run, per_call = rollout.chunk_counter(spec, blocks)
        exe = run.lower(key, jnp.int64(0), dyn, jnp.int64(2**62)).compile()
        out[rng] = (exe, key, dyn, per_call, type(spec.solver).__name__, repr(spec.solver))
    return out


def counts(entry, calls: int) -> list:
    import jax.numpy as jnp

    exe, key, dyn, per_call, *_ = entry
    total = None
    for i in range(calls):
        c = exe(key, jnp.int64(i * per_call), dyn, jnp.int64(calls * per_call * BLOCK - 300))
        v = [int(x) for x in (c.valid, c.violations, c.lcp_failures, c.failed_solves)]
        v += [int(c.mode_agree), int(c.mode_agree_acting)]
        v += [int(x) for x in c.mode_agree_channel] + [int(x) for x in c.per_step]
        total = v if total is None else [a + b for a, b in zip(total, v, strict=True)]
    return total or []


def rate(entry, calls: int) -> tuple[float, float]:
    """Rollouts per wall second and per CPU second over `calls` chunks."""
    import jax
    import jax.numpy as jnp

    exe, key, dyn, per_call, *_ = entry
    t, c = time.perf_counter(), time.process_time()
    outs = [exe(key, jnp.int64(i * per_call), dyn, jnp.int64(2**62)) for i in range(calls)]
    jax.block_until_ready(outs)
    n = calls * per_call * BLOCK
    return n / (time.perf_counter() - t), n / (time.process_time() - c)


CLOCKS = ("wall_s", "compile_s", "rollouts_per_s")


def check_plans(base, new, samples: int) -> dict:
    """Every stored plan verified by both trees: equal reports (clocks left out)?"""
    import numpy as np

    out = {}
    for f in sorted((ROOT / "verify" / "plans").glob("*.json")):
        for rng in RNGS:
            reports = []
            for pkg in (base, new):
                plan = pkg.load_plan(f)
                rep = pkg.verify(plan, samples, seed=0, progress=False, rng=rng).to_dict()
                # "solver": since 9afeca7 it names what was baked (the baseline's says less)
                reports.append({k: v for k, v in rep.items() if k not in (*CLOCKS, "solver")})
            # keys the baseline's report lacks (since 26460f5: "terminal_violations") are
            # additions, not differences: the comparison is over the baseline's keys
            reports[1] = {k: v for k, v in reports[1].items() if k in reports[0]}
            a, b = (json.dumps(r, sort_keys=True, default=np.asarray) for r in reports)
            out[f"{f.name}/{rng}"] = a == b
            print(f"{f.name:45s} {rng:10s} {'equal' if a == b else 'DIFFERENT'}", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 rounds of 2 chunks (a smoke test)")
    ap.add_argument("--repeats", type=int, default=7, help="alternated rounds (default 7)")
    ap.add_argument("--baseline", default=BASELINE_REV, help="the commit to measure against")
    ap.add_argument("--out", default=None)
    ap.add_argument("--check-plans", type=int, default=0, metavar="N")
    ap.add_argument(
        "--system",
        choices=sorted(SYSTEMS),
        default="dual_manipulators",
        help="the benchmark whose first stored miqpcc plan is rolled out (default: the dual "
        "manipulators; cartpole_softwalls: the 3 M/s target's A/B against the baseline commit)",
    )
    args = ap.parse_args()
    SYSTEM = args.system
    import sdlcs_jax as sj

    sj.use_host_devices()
    from _machine import jax_machine

    if args.check_plans:
        with tempfile.TemporaryDirectory(prefix="lcp_rollout_ab-") as tmp:
            same = check_plans(baseline_package(args.baseline, Path(tmp)), sj, args.check_plans)
        default = ROOT / "benchmarks" / "results" / "lcp_rollout_ab_plans.json"
        out = Path(args.out) if args.out else default
        record = {"baseline_commit": args.baseline, "samples": args.check_plans, "equal": same}
        out.write_text(json.dumps(record, indent=1) + "\n")
        print(f"{sum(same.values())} of {len(same)} equal; wrote {out}")
        return

    rounds, calls = (2, 2) if args.quick else (args.repeats, 6)
    plan_file = sorted((ROOT / "verify" / "plans").glob(f"{SYSTEM}_miqpcc_*.json"))[0]
    with tempfile.TemporaryDirectory(prefix="lcp_rollout_ab-") as tmp:
        base = baseline_package(args.baseline, Path(tmp))
        trees = {"baseline": runners(base, plan_file, 32), "this": runners(sj, plan_file, 32)}
    variants = {f"{tree}/{rng}": trees[tree][rng] for tree in trees for rng in RNGS}
    same = {}
    for name, entry in variants.items():
        ref = counts(trees["baseline"][name.split("/")[1]], 3)
        same[name] = counts(entry, 3) == ref
        # the default's counts must not move; the splitmix64 option's normals moved in the
        # last ulp at this change (docs/generators.md), so its equality is recorded only
        assert same[name] or name.endswith("splitmix64"), f"{name}: counts differ"
    wall: dict[str, list[float]] = {v: [] for v in variants}
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    load = []
    for _ in range(rounds):
        load.append(list(os.getloadavg()))
        for name, entry in variants.items():
            w, c = rate(entry, calls)
            wall[name].append(w)
            cpu[name].append(c)
    med = {v: statistics.median(r) for v, r in wall.items()}
    med_cpu = {v: statistics.median(r) for v, r in cpu.items()}
    ref = "baseline/threefry"
    result = {
        "machine": jax_machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "system": SYSTEM,
        "plan": plan_file.name,
        "baseline_commit": args.baseline,
        "rounds": rounds,
        "samples_per_measurement": calls * variants[ref][3] * BLOCK,
        "target_rollouts_per_s": SYSTEMS[SYSTEM],
        "load_average_per_round": load,
        "variants": {
            v: {
                "solver": variants[v][5],
                "counts_equal_baseline_same_rng": same[v],
                "median_rollouts_per_s": med[v],
                "median_rollouts_per_cpu_s": med_cpu[v],
                "ratio_vs_baseline_threefry": med[v] / med[ref],
                "cpu_ratio_vs_baseline_threefry": med_cpu[v] / med_cpu[ref],
                "ratio_vs_baseline_same_rng": med[v] / med[f"baseline/{v.split('/')[1]}"],
                # the ratio within each round (the same load), then its median
                "round_ratio_median_vs_baseline_threefry": statistics.median(
                    a / b for a, b in zip(wall[v], wall[ref], strict=True)
                ),
                "all_rollouts_per_s": wall[v],
                "all_rollouts_per_cpu_s": cpu[v],
            }
            for v in variants
        },
    }
    for v, r in result["variants"].items():
        print(
            f"{v:22s} {med[v] / 1e6:6.3f} M/s x{r['ratio_vs_baseline_threefry']:.2f} "
            f"(same rng x{r['ratio_vs_baseline_same_rng']:.2f})  "
            f"{med_cpu[v] / 1e6:6.3f} M/cpu-s x{r['cpu_ratio_vs_baseline_threefry']:.2f}  "
            f"round ratios' median x{r['round_ratio_median_vs_baseline_threefry']:.2f}",
            flush=True,
        )
    print("load average per round:", [round(x[0], 1) for x in load])
    stem = "lcp_rollout_ab" if SYSTEM == "dual_manipulators" else f"rollout_ab_{SYSTEM}"
    default = f"{stem}_quick.json" if args.quick else f"{stem}.json"
    out = Path(args.out) if args.out else ROOT / "benchmarks" / "results" / default
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
