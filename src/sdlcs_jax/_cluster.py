r"""Verification past one machine: (plan, block range) tasks on a Dask cluster, counts summed.

Block $b$ of a plan's samples draws from `fold_in(sample_key(plan, seed), b)`, so the counts
of any set of blocks can be computed anywhere and added: they are exact integers. Here a run
is cut into tasks of at most `task_samples` samples (whole blocks), spread over the workers
of a `distributed.Client`, and summed on the client in int64. The counts are those of a
single-process `verify` of the same plan and seed, bit for bit, whatever the number of
workers or the split (tests/test_cluster.py); a task lost with its worker is recomputed by
the scheduler elsewhere, and each task's result is counted once (one result per future).

Security. Dask's wire protocol deserialises pickles: whoever reaches a scheduler can run code
on every worker. `local_cluster` binds every socket to 127.0.0.1 only; on a real
cluster use TLS (`distributed.security.Security`, see docs/cluster.md). The tasks carry the
plan as its validated JSON text (never a pickled `Plan`), and each worker validates it again
(`plan_from_dict`) before it samples.

Compilation. A worker keeps the verifier's compile cache (`_runner.COMPILED`, by plan
structure) for its whole life: it compiles once per plan structure, not once per task.
"""

from __future__ import annotations

import collections
import hashlib
import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from . import _rollout, _runner, _verify
from ._errors import PlanFileError
from ._options import Rng
from ._plan import Plan
from ._plan_io import load_plan, parse_json, plan_from_dict, plan_to_dict

#: Samples per task by default (256 blocks): about 0.1-0.2 s of sampling on one core for the
#: benchmarks, long against the measured per-task overhead (docs/cluster.md).
DEFAULT_TASK_SAMPLES = 256 * _rollout.BLOCK

_COUNT_FIELDS = _rollout.Counts._fields
_PLANS: collections.OrderedDict[str, Plan] = collections.OrderedDict()  # worker-side, by digest
_PLANS_KEPT = 64
_DEVICE_FLAG = "--xla_force_host_platform_device_count"
#: In each process: tasks run, and compiles per compile-cache entry (plan structure).
TASKS_RUN: collections.Counter[str] = collections.Counter()
COMPILES: collections.Counter[int] = collections.Counter()


def plan_text(plan: Plan) -> str:
    """The plan's file content (JSON text): what a task carries instead of a pickled object."""
    return json.dumps(plan_to_dict(plan), separators=(",", ":"))


def _plan_of(text: str) -> Plan:
    """The plan of `text`, validated as a plan file is (cached per process by its digest)."""
    digest = hashlib.sha256(text.encode()).hexdigest()
    if digest not in _PLANS:
        _PLANS[digest] = plan_from_dict(parse_json(text, "<task plan>"), "<task plan>")
        while len(_PLANS) > _PLANS_KEPT:
            _PLANS.popitem(last=False)
    _PLANS.move_to_end(digest)
    return _PLANS[digest]


def _int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


def count_blocks(
    plan: Plan,
    seed: int,
    first_block: int,
    end_block: int,
    samples: int,
    *,
    events: str = "all",
    count_solutions: bool = False,
    chunk_size: int | None = None,
    rng: str = "threefry",
) -> tuple[_rollout.Counts, float, float]:
    """The counts of blocks `first_block` .. `end_block - 1` of `verify(plan, samples, seed)`
    (samples at or past `samples` not counted), int64; and the compile and sampling seconds.

    Any block range of any sample count (int64 throughout): the unit of distributed work.
    """
    first = _int("first_block", first_block, 0)
    end = _int("end_block", end_block, first + 1)
    total = _int("samples", samples, 1)
    stop = min(total, end * _rollout.BLOCK)
    if stop <= first * _rollout.BLOCK:
        raise ValueError(f"blocks {first}..{end - 1}: no sample below samples={total}")
    runner = _runner.Runner(
        plan, seed, events, None, chunk_size, (stop,), count_solutions, first_block=first,
        rng=rng,
    )  # fmt: skip
    while runner.done < stop - first * _rollout.BLOCK:
        runner.run_chunk()
    TASKS_RUN["ranges"] += 1
    if runner.compile_s > 0:
        COMPILES[id(runner.entry)] += 1
    if runner.counts is None:
        raise AssertionError("count_blocks: no chunk was counted")
    return runner.counts, runner.compile_s, runner.sampling_s


def _count_task(
    text: str,
    seed: int,
    first_block: int,
    end_block: int,
    samples: int,
    events: str,
    count_solutions: bool,
    chunk_size: int | None,
    rng: str = "threefry",
) -> dict[str, Any]:
    """One task, run on a worker: re-validate the plan's JSON, count its blocks; plain data back."""
    if not isinstance(text, str):
        raise TypeError("a task's plan must be plan-file JSON text")
    counts, compile_s, sampling_s = count_blocks(
        _plan_of(text),
        seed,
        first_block,
        end_block,
        samples,
        events=events,
        count_solutions=bool(count_solutions),
        chunk_size=chunk_size,
        rng=rng,
    )
    return {
        "counts": {f: np.asarray(v, dtype=np.int64).tolist() for f, v in counts._asdict().items()},
        "compile_s": float(compile_s),
        "sampling_s": float(sampling_s),
        "pid": os.getpid(),
    }


def _counts_of(result: dict[str, Any]) -> _rollout.Counts:
    values: dict[str, Any] = {
        f: np.asarray(result["counts"][f], dtype=np.int64) for f in _COUNT_FIELDS
    }
    return _rollout.Counts(**values)


class _ClusterRunner(_runner.Runner):
    """A `_Runner` whose segments (up to each stop) are counted by tasks on a Dask cluster.

    The stops are those of the caller (verify: the sample count; check: the look schedule,
    fixed in samples), so the counts at a stop are exactly those of its first samples. Up to
    `lookahead` further segments are submitted ahead; a stopped check cancels them.
    """

    def __init__(self, plan, seed, events, chunk_size, stops, count, *, client, text, task_samples,
                 lookahead, workers=None, rng="threefry"):  # fmt: skip
        super().__init__(plan, seed, events, None, chunk_size, stops, count, lookahead, rng=rng)
        self.rng = rng
        self.client, self.text, self.seed, self.events = client, text, int(seed), events
        self.workers = None if workers is None else list(workers)
        self.count, self.chunk_size = bool(count), chunk_size
        self.task_blocks = max(1, -(-_int("task_samples", task_samples, 1) // _rollout.BLOCK))
        self.tasks: list[dict[str, Any]] = []  # the results counted, in order
        self._fill()

    def _fill(self) -> None:
        while len(self.pending) <= self.lookahead and (stop := self._next_stop()) is not None:
            self._dispatch(stop)

    def _dispatch(self, stop: int) -> None:
        last = -(-stop // _rollout.BLOCK)
        futures = [
            self.client.submit(
                _count_task,
                self.text,
                self.seed,
                b,
                min(b + self.task_blocks, last),
                stop,
                self.events,
                self.count,
                self.chunk_size,
                self.rng,
                pure=False,
                workers=self.workers,
            )
            for b in range(self.next_block, last, self.task_blocks)
        ]
        if self._t_start is None:
            self._t_start = time.perf_counter()
        self.pending.append(futures)
        self.next_block = last

    def run_chunk(self) -> None:
        self._fill()
        results = self.client.gather(self.pending.popleft())
        self._fill()  # the next segment starts before this one is added up
        if self._t_start is None:
            raise AssertionError("_ClusterRunner.run_chunk: counts without a dispatched task")
        self.compile_s = max([self.compile_s, *(r["compile_s"] for r in results)])
        # The workers compile inside their first task of a structure, concurrently: the wall
        # time since submission less the longest compile is the sampling time (the rate
        # excludes compilation, as in one process).
        self.sampling_s = max(time.perf_counter() - self._t_start - self.compile_s, 1e-9)
        for r in results:
            c = _counts_of(r)
            self.counts = c if self.counts is None else self.counts.plus(c)
        self.tasks.extend(results)

    def cancel(self) -> None:
        """Cancel the segments still in flight (a decided check needs none of them)."""
        for futures in self.pending:
            self.client.cancel(futures)
        self.pending.clear()


def _local_copy(plan: Plan | str | os.PathLike) -> tuple[str, Plan]:
    """The JSON the tasks carry and the plan it reads back as (what the workers sample). A
    path is read as the plan file's text (cheaper than writing a `Plan` out again: that
    evaluates the model's sensitivities, about 0.2 s per plan)."""
    if isinstance(plan, Plan):
        text = plan_text(plan)
    else:
        try:
            text = Path(plan).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise PlanFileError(f"{plan}: cannot read: {exc}") from None
    return text, _plan_of(text)


def verify_many(
    plans: Sequence[Plan | str | os.PathLike],
    samples: int = 100_000,
    seed: int = 0,
    *,
    client=None,
    task_samples: int = DEFAULT_TASK_SAMPLES,
    workers: Sequence[str] | None = None,
    confidence: float = 0.95,
    events: str = "all",
    chunk_size: int | None = None,
    count_solutions: bool = False,
    keep: int = 0,
    band_levels: tuple[float, ...] = (0.99, 0.999),
    progress: bool | None = None,
    rng: str = "threefry",
) -> list[_verify.Report]:
    """`verify` every plan; with a Dask `client`, their samples as tasks over its workers.

    `plans`: `Plan`s or plan-file paths. Without a client: `[verify(p, ...) for p in plans]`
    (a path loaded with `load_plan`). With one: every plan's samples are cut
    into tasks of at most `task_samples` (whole blocks), all submitted at once, and summed per
    plan. The counts are bit-identical to `verify(load_plan(f), samples, seed)` of the plan's
    file whatever the workers or the split (the plan travels as its file's JSON; a plan that
    is not yet a file is verified as its file would read). `rollouts_per_s` is then samples
    over the wall time from submission to the plan's last result less `compile_s`, the
    longest compile of one of its tasks (workers compile concurrently, inside their first task
    of a structure): the rate excludes compilation, as `verify`'s does. Each worker compiles
    once per plan structure. `workers`: run on these worker addresses only (default: any).
    """
    settings: dict[str, Any] = dict(
        confidence=confidence,
        events=events,
        chunk_size=chunk_size,
        count_solutions=count_solutions,
        keep=keep,
        band_levels=band_levels,
        progress=progress,
        rng=rng,
    )
    if client is None:
        return [
            _verify.verify(p if isinstance(p, Plan) else load_plan(p), samples, seed, **settings)
            for p in plans
        ]
    _verify.validate_arguments(samples, confidence, events)
    runners, local = [], []
    for p in plans:
        text, copy = _local_copy(p)
        local.append(copy)
        runners.append(
            _ClusterRunner(copy, seed, events, chunk_size, (int(samples),), count_solutions,
                           client=client, text=text, task_samples=task_samples, lookahead=0,
                           workers=workers, rng=rng)
        )  # fmt: skip
    return [
        _verify.verify(copy, samples, seed, _runner=lambda *_, r=r, **__: r, **settings)
        for copy, r in zip(local, runners, strict=True)
    ]


def check_many(
    plans: Sequence[Plan | str | os.PathLike],
    delta: float | None = None,
    *,
    client,
    confidence: float = 0.95,
    max_samples: int = 1_000_000,
    seed: int = 0,
    events: str = "all",
    chunk_size: int | None = None,
    task_samples: int = DEFAULT_TASK_SAMPLES,
    workers: Sequence[str] | None = None,
    lookahead: int = 1,
    rng: Rng = "threefry",
) -> list[_verify.CheckResult]:
    """The sequential `check` of every plan, its samples counted on the cluster of `client`.

    The looks are `look_schedule(max_samples)`, fixed in samples: each look's counts are those
    of exactly its first samples, so verdicts, samples used and intervals are those of `check`
    in one process with the same seed. The plans are checked concurrently (one client thread
    each, at most 16); each keeps `lookahead` segments in flight and cancels them once decided.
    `rng`: the generator, as for `check`.
    """

    def one(p: Plan | str | os.PathLike) -> _verify.CheckResult:
        text, copy = _local_copy(p)
        made: list[_ClusterRunner] = []

        def factory(plan, seed_, events_, solver, chunk_size_, stops, count=False, rng=rng):
            made.append(
                _ClusterRunner(plan, seed_, events_, chunk_size_, stops, count, client=client,
                               text=text, task_samples=task_samples, lookahead=lookahead,
                               workers=workers, rng=rng)
            )  # fmt: skip
            return made[-1]

        try:
            return _verify.check(
                copy, delta, confidence=confidence, max_samples=max_samples, seed=seed,
                events=events, chunk_size=chunk_size, progress=False, _runner=factory, rng=rng,
            )  # fmt: skip
        finally:
            for r in made:
                r.cancel()

    if not plans:
        return []
    with ThreadPoolExecutor(max_workers=min(len(plans), 16)) as pool:
        return list(pool.map(one, plans))


def local_cluster(n_workers: int, **kwargs):
    """A `distributed.LocalCluster` of `n_workers` processes, one thread each, every socket on
    127.0.0.1 only (scheduler, nannies, workers and their HTTP servers), one XLA device per
    worker. Keyword arguments go to `LocalCluster` (`env` is added to the workers'
    environment), except the host and the HTTP addresses, which stay on loopback."""
    try:
        from distributed import LocalCluster
    except ImportError as exc:  # pragma: no cover - the [cluster] extra is missing
        raise ImportError(
            "the cluster needs dask.distributed: pip install 'sdlcs_jax[cluster]'"
        ) from exc
    n = _int("n_workers", n_workers, 1)
    for k in ("host", "ip", "dashboard_address", "worker_dashboard_address"):
        if k in kwargs:
            raise ValueError(f"{k}: a local cluster binds to 127.0.0.1 only")
    # One XLA device per worker (a worker is a core): the device count that `use_host_devices`
    # may have put into XLA_FLAGS for this process is not passed on.
    flags = " ".join(
        f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith(_DEVICE_FLAG)
    )
    opts: dict[str, Any] = dict(
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",  # its HTTP server (health, metrics) on loopback too
        scheduler_port=0,
    )
    env = {"XLA_FLAGS": flags, **kwargs.pop("env", {})}
    opts.update(kwargs, env=env)
    return LocalCluster(n_workers=n, host="127.0.0.1", **opts)


__all__ = ["verify_many", "check_many", "count_blocks", "local_cluster", "plan_text"]
