"""The child process of `race_miqp`: `python -m sdlcs_jax.planners.miqp._race_child`.

A worker: it reads one job per line on stdin (a JSON document: the problem as plain data,
`_problem_data`, the solve settings as numbers and option strings), solves it with
`solve_miqp` and writes JSON lines tagged with the job's number on its protocol stream (the
original stdout; the solvers' own output goes to stderr): `{"progress": [seconds,
incumbent, bound]}` while it runs, then one `{"result": {...}}` (the plan's arrays and
numbers) or `{"error": {"type", "message", "diagnosis"}}`; then it waits for the next job.
SIGINT stops a job (SCIP ends its solve and the point is still reported; elsewhere the job
ends with the error "KeyboardInterrupt"). It exits when stdin closes, and dies with its
parent (Linux: `PR_SET_PDEATHSIG`; elsewhere at the next read of stdin).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import sys
import time
from typing import Any

#: Linux prctl option: the signal sent to this process when its parent thread exits
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(3)


def _settings(data: dict[str, Any], progress):
    from .._miqpcc import MIQPSettings
    from ._problem_data import allocation_from_data

    fields = dict(data)
    fields["allocation"] = allocation_from_data(fields.get("allocation"))
    return MIQPSettings(**fields, progress=progress)


def _solve(job: dict[str, Any], send) -> dict[str, Any]:
    import numpy as np

    from ._problem_data import system_from_data, task_from_data
    from ._strategy import solve_miqp

    system = system_from_data(job["system"])
    task = task_from_data(job["task"])
    t0 = time.perf_counter()

    def progress(p) -> None:
        send({"progress": [time.perf_counter() - t0, p.incumbent, p.bound]})

    settings = _settings(job["settings"], progress)

    def array(key: str):
        value = job.get(key)
        return None if value is None else np.asarray(value, dtype=np.float64)

    plan = solve_miqp(
        system,
        task,
        settings,
        method=job["method"],
        Sigma_x=array("Sigma_x"),
        input_backoff=array("input_backoff"),
    )
    return {
        "u": np.asarray(plan.u).tolist(),
        "x": np.asarray(plan.x).tolist(),
        "lam": np.asarray(plan.lam).tolist(),
        "z": np.asarray(plan.z, dtype=bool).tolist(),
        "Sigma_x": np.asarray(plan.Sigma_x).tolist(),
        "psi": np.asarray(plan.psi).tolist(),
        "objective": float(plan.objective),
        "status": plan.status,
        "gap": float(plan.gap),
        "solve_time": float(plan.solve_time),
        "solver": plan.solver,
        "settings": plan.settings,
    }


def main() -> int:
    parent = int(os.environ.get("SDLCS_RACE_PARENT", os.getppid()))
    _die_with_parent(parent)
    # the protocol keeps the original stdout; everything else written to fd 1 (SCIP's log,
    # a print) goes to stderr
    proto = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    while True:  # one job per line, until stdin closes (the parent ended the worker or died)
        try:
            line = sys.stdin.readline()
        except KeyboardInterrupt:  # a stop that came after the job had ended: nothing to do
            continue
        if not line:
            return 0
        job = json.loads(line)
        ident = job["job"]

        ended = [False]  # the result line is out (set before a pending SIGINT can land)

        def send(message: dict[str, Any], ident=ident, ended=ended) -> None:
            text = json.dumps({"job": ident, **message}, default=float) + "\n"
            # a stop (SIGINT) must not cut a line in two: it waits until the line is out
            old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                proto.write(text)
                proto.flush()
                ended[0] = ended[0] or "result" in message
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)

        try:
            result = _solve(job, send)
            send({"result": result})
        except KeyboardInterrupt:
            if not ended[0]:  # a stop after the result was out has nothing to report
                with contextlib.suppress(KeyboardInterrupt):
                    send({"error": {"type": "KeyboardInterrupt", "message": "stopped"}})
        except Exception as err:  # noqa: BLE001 - reported to the parent, which decides
            diagnosis = [str(d) for d in getattr(err, "diagnosis", ())]
            error = {"type": type(err).__name__, "message": str(err), "diagnosis": diagnosis}
            with contextlib.suppress(KeyboardInterrupt):
                send({"error": error})


if __name__ == "__main__":
    raise SystemExit(main())
