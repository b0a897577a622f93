"""Dask scaling on this machine: a batch of plans verified in one process (every core as an
XLA device, as `sdlcs verify` does) against a LocalCluster of 1 and 2 workers (one device
each), with identical counts; and the cluster's overhead per task.

The batch cycles through the stored plans (verify/plans) up to `--plans` plans. Every
configuration is warmed up first (its compilations excluded: each worker compiles once per
plan structure), then timed over `--rounds` alternated rounds (median). The overhead per task
is measured on one worker: the same batch cut into four-block tasks against whole-plan tasks,
(T_small - T_large) / (tasks_small - tasks_large).

Writes benchmarks/results/cluster_scaling.json. Usage:

    python benchmarks/cluster_scaling.py [--quick] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from _machine import jax_machine

import sdlcs_jax as sj
from sdlcs_jax._cluster import local_cluster, verify_many

ROOT = Path(__file__).resolve().parents[1]


def batch(n: int) -> list:
    """n plan files (the stored plans, cycled), as `sdlcs verify --scheduler` passes them."""
    files = sorted((ROOT / "verify" / "plans").glob("*.json"))
    return [str(files[i % len(files)]) for i in range(n)]


def _counts(reports) -> list[tuple]:
    return [(r.samples, r.violations, r.lcp_failures, r.failed_solves) for r in reports]


def _timed(fn) -> tuple[float, list]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    sj.use_host_devices()
    from distributed import Client

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plans", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "cluster_scaling.json"))
    args = ap.parse_args()
    n_plans = args.plans or (20 if args.quick else 100)
    samples = 5_000 if args.quick else 50_000
    rounds = 1 if args.quick else 3
    plans = batch(n_plans)
    total = n_plans * samples
    res: dict = {
        "machine": jax_machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "plans": n_plans,
        "samples_per_plan": samples,
        "rounds": rounds,
        "note": "shared 2-core machine, loaded by other work: compare the ratios, not the rates",
    }
    single = lambda: verify_many(plans, samples, 0)  # noqa: E731
    single()  # warm-up: every structure compiled in this process
    clusters = {n: local_cluster(n) for n in (1, 2)}
    clients = {n: Client(c) for n, c in clusters.items()}
    for n, c in clients.items():
        c.wait_for_workers(n)
        verify_many(plans, samples, 0, client=c)  # warm-up: every worker compiles
    times: dict[str, list[float]] = {"one_process": [], "workers_1": [], "workers_2": []}
    ref = None
    identical = True
    for _ in range(rounds):
        t, reps = _timed(single)
        times["one_process"].append(t)
        ref = _counts(reps)
        for n, c in clients.items():
            t, reps = _timed(lambda c=c: verify_many(plans, samples, 0, client=c))
            times[f"workers_{n}"].append(t)
            identical &= _counts(reps) == ref
    med = {k: statistics.median(v) for k, v in times.items()}
    res["wall_s"] = times
    res["rollouts_per_s"] = {k: total / v for k, v in med.items()}
    res["two_workers_vs_one_process"] = med["one_process"] / med["workers_2"]
    res["two_workers_vs_one_worker"] = med["workers_1"] / med["workers_2"]
    res["counts_identical"] = identical
    # overhead per task, one worker: one-block tasks vs one task per plan
    c = clients[1]
    small, big = 4096, samples
    tasks_small = n_plans * -(-samples // small)
    t_small = _timed(lambda: verify_many(plans, samples, 0, client=c, task_samples=small))[0]
    t_big = _timed(lambda: verify_many(plans, samples, 0, client=c, task_samples=big))[0]
    res["overhead_per_task_s"] = (t_small - t_big) / (tasks_small - n_plans)
    res["overhead_measurement"] = {
        "tasks_small": tasks_small,
        "wall_small_s": t_small,
        "tasks_large": n_plans,
        "wall_large_s": t_big,
    }
    for cl in clients.values():
        cl.close()
    for cluster in clusters.values():
        cluster.close()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    for k, v in res["rollouts_per_s"].items():
        print(f"{k:12s} {v / 1e3:8.0f} k/s")
    print(
        f"2 workers / 1 process: {res['two_workers_vs_one_process']:.2f}; "
        f"overhead per task {1e3 * res['overhead_per_task_s']:.1f} ms; identical {identical}"
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
