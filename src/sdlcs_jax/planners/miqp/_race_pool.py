"""The worker processes of `race_miqp` (`_race.py`): each runs `_race_child`, one job at a
time, and is kept between races, idle and blocked on its stdin, so that a process's imports
and JAX compilations are paid once. A worker ends with `shutdown_race_workers`, at this
process's exit, or with this process (Linux: `PR_SET_PDEATHSIG`, set by the child).

The pool is shared by the threads of this process: one lock guards it, and `workers`
reserves the workers it hands out (marks them busy) under that lock, so that two races
started at once from two threads never share a worker.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

__all__ = ["JOBS", "Worker", "race_processes", "shutdown_race_workers", "workers"]

#: every worker process of this process's races: busy ones and idle ones waiting for a job
_WORKERS: dict[int, Worker] = {}
#: guards `_WORKERS` and the reservation of idle workers (races from several threads)
_LOCK = threading.RLock()


class Worker:
    """A child process that solves one job at a time (`_race_child`); kept between races
    (idle, blocked on its stdin) so that its imports and JAX compilations are paid once."""

    def __init__(self, verbose: bool):
        root = str(Path(__file__).resolve().parents[3])  # the directory holding sdlcs_jax
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env["SDLCS_RACE_PARENT"] = str(os.getpid())
        env["JAX_PLATFORMS"] = "cpu"  # the planner's arithmetic is on the host: no GPU each
        self.verbose = verbose
        self.log = None if verbose else tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sdlcs_jax.planners.miqp._race_child"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.log,
            env=env,
        )
        self.busy: str | None = None  # the run it is solving (or is reserved for)
        self.buffer = b""
        with _LOCK:
            _WORKERS[self.proc.pid] = self

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def start(self, ident: int, run: str, job: dict[str, Any]) -> None:
        """Send the job. A worker that has ended is a crash (`RuntimeError` with its log's
        tail), not the `BrokenPipeError` of its stdin, which `sdlcs` reads as "stdout
        closed" (141)."""
        if not self.alive:
            self._ended_before_job(self.log_tail())
        if self.log is not None:  # the log of this job only (its tail names a crash)
            self.log.seek(0)
            self.log.truncate()
        self.busy, self.buffer = run, b""
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write((json.dumps({**job, "job": ident}) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, ConnectionResetError):  # it ended since the check above
            self._ended_before_job(self.log_tail())

    def _ended_before_job(self, tail: str):
        raise RuntimeError(
            f"race worker {self.proc.pid} ended before its job" + (f": {tail}" if tail else "")
        )

    def messages(self, chunk: bytes, ident: int) -> list[dict[str, Any]]:
        self.buffer += chunk
        *lines, self.buffer = self.buffer.split(b"\n")
        out = []
        for line in lines:
            try:
                message = json.loads(line)
            except ValueError:  # a line cut by a kill: not a report
                continue
            if isinstance(message, dict) and message.get("job") == ident:
                out.append(message)  # not a late line of an earlier job
        return out

    def log_tail(self) -> str:
        if self.log is None:
            return ""
        try:
            self.log.flush()
            self.log.seek(0)
            text = self.log.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError):
            return ""
        return text.splitlines()[-1] if text else ""

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(sig)

    def end(self) -> None:
        """Kill the process and wait for it."""
        if self.alive:
            self.signal(signal.SIGKILL)
        with contextlib.suppress(Exception):
            self.proc.wait(timeout=10)
        for stream in (self.proc.stdin, self.proc.stdout, self.log):
            with contextlib.suppress(Exception):
                if stream is not None:
                    stream.close()
        with _LOCK:
            _WORKERS.pop(self.proc.pid, None)


def race_processes() -> dict[int, str | None]:
    """The race worker processes alive now, pid -> the run each is solving (None: idle,
    waiting for the next race; `shutdown_race_workers` ends those)."""
    with _LOCK:
        pool = list(_WORKERS.items())
    return {pid: w.busy for pid, w in pool if w.alive}


def shutdown_race_workers() -> None:
    """End every idle race worker (they end with this process in any case)."""
    with _LOCK:
        idle = [w for w in _WORKERS.values() if w.busy is None]
        for worker in idle:
            worker.busy = "ending"  # no other thread reserves it meanwhile
    for worker in idle:
        worker.end()


def _end_all() -> None:
    with _LOCK:
        pool = list(_WORKERS.values())
    for worker in pool:
        worker.end()


atexit.register(_end_all)


def workers(runs: tuple[str, ...], verbose: bool) -> list[Worker]:
    """One worker per run, reserved for it (busy): the pool's idle ones first, new ones for
    the rest. Safe from several threads at once: no worker is handed out twice."""
    with _LOCK:
        idle = [w for w in _WORKERS.values() if w.busy is None and w.verbose == verbose]
        dead = [w for w in idle if not w.alive]
        taken = [w for w in idle if w.alive][: len(runs)]
        for w, run in zip(taken, runs, strict=False):
            w.busy = run
    for w in dead:
        w.end()
    fresh: list[Worker] = []
    try:
        for run in runs[len(taken) :]:
            fresh.append(Worker(verbose))
            fresh[-1].busy = run
    except BaseException:  # a process that would not start: nothing stays reserved
        for w in taken:
            w.busy = None
        for w in fresh:
            w.end()
        raise
    return taken + fresh


#: the number of the next job (a worker's late line of an earlier job is told apart by it)
JOBS = itertools.count(1)
