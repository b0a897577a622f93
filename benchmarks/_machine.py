"""The machine a benchmark ran on, recorded beside its numbers (these machines are shared)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def machine(**versions: str) -> dict:
    """CPU model, cores, load average at start, Python and platform, plus `versions`."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        **versions,
    }


def jax_machine() -> dict:
    """`machine()` plus the JAX version, its devices and the XLA flags the run used."""
    import jax

    return machine(
        jax=jax.__version__,
        devices=[str(d) for d in jax.devices()],
        xla_flags=os.environ.get("XLA_FLAGS", ""),
    )
