"""LCP throughput: LCPs per second of each JAX solver on friction-like problems from the
benchmark matrices, against a sequential baseline measured in the same run: `numpy_lemke`,
Lemke's method in a Python loop over the problems, one at a time, its pivots on numpy arrays.

n = 2 is the cartpole (F = diag(1/k)), n = 3 the sliding box, n = 5 the dual manipulators;
q = D x + E u + h (+ V noise) at random states and inputs spread over contact and no contact,
stick and slip (the dual manipulators' q has exact zeros on the friction rows: degenerate).
"shared" F is the nominal matrix for the whole batch; "per_lane" F has the uncertain
parameters (1/k) sampled per problem. Compilation is excluded (one warm-up call), each figure
is the best of `--repeats` timed calls with `block_until_ready`.

Writes benchmarks/results/lcp_throughput.json. Usage:

    python benchmarks/lcp_throughput.py [--quick] [--batch 100000] [--repeats 5] [--devices 1]
        [--out PATH]

`--devices D` (default: 2, or 1 on a 1-core machine) splits the host into D XLA CPU devices,
one per core; every case runs on one device (one core) and sharded over all D with
`jax.shard_map` (how the verifier scales across cores). The timings of one run are comparable
with each other only; the JSON records the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _parse():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", type=int, default=3000, help="problems for numpy_lemke")
    parser.add_argument(
        "--devices",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="XLA CPU devices (one per core); every case runs on 1 and on all of them",
    )
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument(
        "--quick", action="store_true", help="batch 20000, 2 repeats (a smoke test; own JSON)"
    )
    args = parser.parse_args()
    if args.quick:
        args.batch, args.repeats, args.baseline = 20_000, 2, 300
    name = "lcp_throughput_quick.json" if args.quick else "lcp_throughput.json"
    args.out = args.out or ROOT / "benchmarks" / "results" / name
    return args


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None and ARGS.devices > 1:
    # Must precede the first JAX import: the device count is fixed when the backend starts.
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={ARGS.devices}"
    )

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import jaxlib  # noqa: E402
import numpy as np  # noqa: E402
from _machine import machine  # noqa: E402
from jax.sharding import Mesh, PartitionSpec  # noqa: E402

from sdlcs_jax import lcp, systems  # noqa: E402

#: what the baseline is, as written in the JSON
BASELINE = (
    "numpy_lemke: sequential Python loop, one problem at a time, Lemke pivots on numpy "
    "arrays (per-lane F where sampled)"
)
#: benchmark system per n, and the spread of the states that makes q friction-like.
SYSTEMS = {2: "cartpole_softwalls", 3: "sliding_box", 5: "dual_manipulators"}


def machine_info() -> dict:
    return machine(
        jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        numpy=np.__version__,
        devices=[str(d) for d in jax.devices()],
    )


def problems(name: str, batch: int, rng: np.random.Generator):
    """(F shared (n, n), F per lane (n, n, B) or None, q (n, B)) for one benchmark system."""
    system, _ = systems.get(name)
    m = system.nominal.as_dict()
    if name == "cartpole_softwalls":
        # Cart position and pole angle spread across both walls (d = 0.15).
        x = rng.normal(scale=[0.15, 0.1, 0.5, 0.5], size=(batch, 4))
        u = rng.normal(scale=5.0, size=(batch, 1))
    elif name == "sliding_box":
        x = rng.normal(size=(batch, 2))
        u = rng.normal(scale=1.5, size=(batch, 1))  # |u| < mu m g = 0.981: stick
    else:
        # Box and arm positions such that each arm touches about half the time.
        x = rng.normal(scale=0.01, size=(batch, 6))
        u = rng.normal(size=(batch, 2))
    q = x @ m["D"].T + u @ m["E"].T + m["h"]
    V = np.asarray(system.V)
    if np.any(V):
        q = q + rng.multivariate_normal(np.zeros(len(V)), V, size=batch)
    per_lane = None
    if system.param_std:
        params = {
            k: rng.normal(system.params[k], std, size=batch) for k, std in system.param_std.items()
        }
        F = jax.jit(jax.vmap(lambda p: system.matrices(p).F))(params)
        per_lane = np.moveaxis(np.asarray(F), 0, -1)
    return m["F"], per_lane, np.ascontiguousarray(q.T)


def solvers(F_shared: np.ndarray, F: np.ndarray) -> dict:
    """The solvers to time, by label; `F` is the batch's F (shared or per lane)."""
    n = F_shared.shape[0]
    rows, cols = np.nonzero(F_shared == 0)
    zeros = tuple((int(i), int(j)) for i, j in zip(rows, cols, strict=True))
    out = {f"Auto -> {type(lcp.Auto().resolve(F)).__name__}": lcp.Auto()}
    # What the verifier uses: Auto told which entries vary per problem (block structure).
    varying = np.any(F != F[..., :1], axis=-1) if F.ndim == 3 else np.zeros((n, n), bool)
    picked = lcp.Auto().select(F_shared, varying=varying)
    out[f"Auto.select(varying) -> {type(picked).__name__}"] = picked
    if n > 2:  # the verifier's choice since stop 14: constant blocks baked (docs/lcp.md)
        baked = lcp.Auto(bake=True).select(F_shared, varying=varying)
        out[f"Auto(bake=True).select(varying) -> {type(baked).__name__}"] = baked
        if isinstance(baked, lcp.BlockTriangular):  # stop 15: fused (materialise), and without
            unfused = lcp.BlockTriangular(baked.blocks, baked.solvers, baked.shared, baked.coupling)
            out["Auto(bake=True) with fused=False"] = unfused
        if F.ndim == 2:
            matrix = tuple(tuple(float(v) for v in row) for row in F_shared)
            out["Enumeration(matrix=F)"] = lcp.Enumeration(matrix=matrix)
    if n == 2:
        out.update({"Diagonal": lcp.Diagonal(), "PGS": lcp.PGS()})
    out.update(
        {
            "Enumeration": lcp.Enumeration(),
            "Enumeration(zeros=F's zeros)": lcp.Enumeration(zeros=zeros),
            "Enumeration(count=True)": lcp.Enumeration(count=True),
            "Lemke": lcp.Lemke(),
        }
    )
    return out


def timed(fn, args, repeats: int, min_total: float = 0.5) -> tuple[float, object]:
    """Best wall time of at least `repeats` calls (more for fast calls), after a warm-up."""
    out = jax.block_until_ready(fn(*args))  # compile and warm up
    best, total, calls = np.inf, 0.0, 0
    while calls < repeats or total < min_total:
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        elapsed = time.perf_counter() - start
        best, total, calls = min(best, elapsed), total + elapsed, calls + 1
    return best, out


def batch_solver(solver, F, n_devices: int):
    """A jitted `q -> Solution` over the whole batch, sharded over the devices if several."""
    resolved = solver.resolve(F) if isinstance(solver, lcp.Auto) else solver
    per_lane = F.ndim == 3

    def solve(F, q):
        sol = lcp.solve_lcp_batch(F, q, resolved)
        # Every output is returned, so that XLA cannot drop work (e.g. the counting).
        ok = sol.result == lcp.RESULTS.successful
        return sol.lam, sol.y, ok, sol.stats["steps"], sol.stats["num_solutions"]

    if n_devices == 1:
        return jax.jit(solve)
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("lanes",))
    lanes = PartitionSpec(None, "lanes")
    F_spec = PartitionSpec(None, None, "lanes") if per_lane else PartitionSpec()
    out_specs = (lanes, lanes, *[PartitionSpec("lanes")] * 3)
    return jax.jit(jax.shard_map(solve, mesh=mesh, in_specs=(F_spec, lanes), out_specs=out_specs))


def baseline(F_shared, F_lane, q, count: int) -> tuple[float, float]:
    """`numpy_lemke` in a Python loop, one problem at a time: LCPs per second, success fraction."""
    count = min(count, q.shape[1])
    ok = 0
    start = time.perf_counter()
    for b in range(count):
        F = F_shared if F_lane is None else F_lane[..., b]
        ok += lcp.numpy_lemke(F, q[:, b])[2] == "success"
    return count / (time.perf_counter() - start), ok / count


def main(args) -> dict:
    rng = np.random.default_rng(20220302)
    report = {
        "machine": machine_info(),
        "batch": args.batch,
        "repeats": args.repeats,
        "devices": args.devices,
        "baseline": {},
        "results": [],
    }
    for n, name in SYSTEMS.items():
        F_shared, F_lane, q = problems(name, args.batch, rng)
        rate, ok = baseline(F_shared, F_lane, q, args.baseline)
        report["baseline"][str(n)] = {
            "solver": BASELINE,
            "system": name,
            "lcp_per_s": rate,
            "success_fraction": ok,
        }
        layouts = {"shared": F_shared}
        if F_lane is not None:
            layouts["per_lane"] = F_lane
        for layout, F in layouts.items():
            for label, solver in solvers(F_shared, F).items():
                for devices in sorted({1, args.devices}):
                    fn = batch_solver(solver, F, devices)
                    seconds, (_, _, ok, steps, _) = timed(
                        fn, (jnp.asarray(F), jnp.asarray(q)), args.repeats
                    )
                    success = float(jnp.mean(ok))
                    row = {
                        "n": n,
                        "system": name,
                        "F": layout,
                        "solver": label,
                        "devices": devices,
                        "lcp_per_s": args.batch / seconds,
                        "ratio_to_baseline": args.batch / seconds / rate,
                        "success_fraction": success,
                        "max_steps": int(jnp.max(steps)),
                    }
                    report["results"].append(row)
                    print(
                        f"n={n} {layout:8s} {label:30s} dev={devices} "
                        f"{row['lcp_per_s'] / 1e6:8.2f} M/s x{row['ratio_to_baseline']:7.0f}  "
                        f"ok={success:.4f}",
                        flush=True,
                    )
    best = {}
    for n in SYSTEMS:
        for layout in ("shared", "per_lane"):
            for devices in sorted({1, args.devices}):
                rows = [
                    r
                    for r in report["results"]
                    if (r["n"], r["F"], r["devices"]) == (n, layout, devices)
                    and r["success_fraction"] == 1.0
                ]
                if rows:
                    top = max(rows, key=lambda r: r["lcp_per_s"])
                    keys = ("solver", "lcp_per_s", "ratio_to_baseline")
                    best[f"n={n} F={layout} devices={devices}"] = {k: top[k] for k in keys}
    report["best"] = best
    report["machine"]["load_average_at_end"] = (
        list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    )
    return report


if __name__ == "__main__":
    result = main(ARGS)
    ARGS.out.parent.mkdir(parents=True, exist_ok=True)
    ARGS.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {ARGS.out}", file=sys.stderr)
