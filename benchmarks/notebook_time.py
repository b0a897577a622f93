"""Wall time of each notebook in full mode (no small-sample switch), top to bottom, as a user
runs it: issue 8 asks for under two minutes each on this machine.

Each notebook runs in a fresh kernel of this interpreter (nbclient; a kernel spec in a
temporary folder, as tests/test_notebooks.py does), working directory `notebooks/`, with the
inline backend a user's Jupyter has (figures are rendered), `SDLCS_NOTEBOOK_SMALL` removed
from the environment, and no persistent JAX compilation cache: every notebook compiles what it
needs, as on a fresh install. The time is from the kernel's start to the end of the last cell,
and each cell's own time from the kernel's timestamps (the slowest cells are listed).

Writes benchmarks/results/notebook_time.json. Usage:

    python benchmarks/notebook_time.py [NAME ...] [--out PATH]

NAME selects notebooks by a part of the file name (default: all of them). The machine is
shared: the JSON records its load at the start and the end, and the times of one run are
comparable with each other only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import nbclient
import nbformat
from _machine import machine

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
KERNEL = "sdlcs-notebook-time"
LIMIT_S = 120.0  # issue 8: "in under two minutes on this machine"


def kernel_env(folder: Path) -> dict[str, str]:
    """A kernel spec for this interpreter under `folder`, and the kernel's environment."""
    spec_dir = folder / "kernels" / KERNEL
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "sdlcs_jax notebook timing",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    os.environ["JUPYTER_PATH"] = str(folder)  # read by the kernel manager
    os.environ["JUPYTER_PLATFORM_DIRS"] = "1"
    env = dict(os.environ)
    for name in ("SDLCS_NOTEBOOK_SMALL", "MPLBACKEND", "JAX_COMPILATION_CACHE_DIR"):
        env.pop(name, None)
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def cell_seconds(cell) -> float:
    """A cell's execution time, from the kernel's execute_input to its execute_reply."""
    times = cell.metadata["execution"]
    start, end = (
        datetime.fromisoformat(times[k].replace("Z", "+00:00"))
        for k in ("iopub.execute_input", "shell.execute_reply")
    )
    return (end - start).total_seconds()


def run(path: Path, env: dict[str, str]) -> dict:
    """Execute one notebook; its total and per-cell wall times (s)."""
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name=KERNEL,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
        record_timing=True,  # the kernel's timestamps per cell, in cell.metadata.execution
    )
    start = time.perf_counter()
    client.execute(env=env)  # raises CellExecutionError on the first failing cell
    seconds = time.perf_counter() - start
    code = [i for i, cell in enumerate(nb.cells) if cell.cell_type == "code"]
    per_cell = sorted(((i, cell_seconds(nb.cells[i])) for i in code), key=lambda c: -c[1])
    return {
        "notebook": path.name,
        "seconds": round(seconds, 1),
        "under_two_minutes": seconds < LIMIT_S,
        "code_cells": len(code),
        "slowest_cells": [{"cell": i, "seconds": round(s, 1)} for i, s in per_cell[:3]],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="parts of notebook file names (default: all)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/notebook_time.json")
    args = parser.parse_args()
    paths = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
    if args.names:
        paths = [p for p in paths if any(n in p.name for n in args.names)]
    import ipykernel
    import jax
    import matplotlib

    report = {
        "date": datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": machine(
            jax=jax.__version__,
            matplotlib=matplotlib.__version__,
            nbclient=nbclient.__version__,
            ipykernel=ipykernel.__version__,
        ),
        "mode": "full (SDLCS_NOTEBOOK_SMALL unset), inline backend, cold JAX compilation",
        "limit_s": LIMIT_S,
        "notebooks": [],
    }
    with tempfile.TemporaryDirectory() as folder:
        env = kernel_env(Path(folder))
        for path in paths:
            row = run(path, env)
            report["notebooks"].append(row)
            print(f"{row['notebook']:32s} {row['seconds']:7.1f} s", flush=True)
    report["total_seconds"] = round(sum(r["seconds"] for r in report["notebooks"]), 1)
    report["machine"]["load_average_at_end"] = (
        list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
