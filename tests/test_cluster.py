"""Verification on a Dask LocalCluster (one cluster of 3 worker processes for the module):
counts bit-identical to one process for 1, 2 and 3 workers and any split, a worker killed
mid-run, the sequential check's looks, one compile per worker and plan structure, loopback
only, plan JSON in the tasks."""

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import _cli, _cluster
from sdlcs_jax._cluster import (
    _ClusterRunner,
    _count_task,
    check_many,
    local_cluster,
    plan_text,
    verify_many,
)
from sdlcs_jax._errors import PlanFileError
from sdlcs_jax._plan_io import save_plan
from sdlcs_jax._verify import check, verify

distributed = pytest.importorskip("distributed")  # the [test] extra installs it

STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"
SAMPLES = 40_000
TIMING = ("wall_s", "compile_s", "rollouts_per_s", "devices")


@pytest.fixture(scope="module")
def plans():
    """Two stored plans of one structure: P(violation) about 0.008 and 0.72."""
    return [sj.load_plan(STORED / f"sliding_box_{n}.json") for n in ("miqpcc_d0.1", "nominal")]


@pytest.fixture(scope="module")
def client(plans):
    with local_cluster(3) as cluster, distributed.Client(cluster) as c:
        c.wait_for_workers(3, timeout=120)
        # every worker compiles the module's one plan structure now, all at once
        c.run(_count_task, plan_text(plans[0]), 0, 0, 1, 1024, "all", False, None)
        yield c


def _numbers(report) -> dict:
    return {k: v for k, v in report.to_dict().items() if k not in TIMING}


@pytest.fixture(scope="module")
def single(plans):
    return [_numbers(verify(p, SAMPLES, seed=11)) for p in plans]


def _workers(client) -> list[str]:
    return sorted(client.scheduler_info()["workers"])


def test_local_cluster_binds_loopback_only(client):
    """Every listening socket of the scheduler, nannies and workers is on 127.0.0.1. Catches:
    a local cluster reachable from the network (e.g. the default dashboard address ":8787",
    which listens on all interfaces), or a host a caller could override."""
    import psutil  # a dependency of distributed

    addresses = [client.scheduler.address, *_workers(client)]
    assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
    listening = [
        c.laddr
        for pid in (os.getpid(), *client.run(os.getpid).values())  # scheduler, nannies: here
        for c in psutil.Process(pid).net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN
    ]
    assert len(listening) >= 2 * 3 + 2, listening  # each worker and nanny; scheduler + HTTP
    assert {a.ip for a in listening} == {"127.0.0.1"}, listening
    for bad in ({"host": "0.0.0.0"}, {"dashboard_address": ":8787"}):
        with pytest.raises(ValueError, match="127.0.0.1"):
            local_cluster(1, **bad)


@pytest.mark.parametrize("n_workers", [1, 2, 3])
@pytest.mark.parametrize("task_samples", [3 * 1024, 5000, SAMPLES])
def test_counts_bit_identical_to_one_process(client, plans, single, n_workers, task_samples):
    """Every number of the report (counts, rates, intervals, per step and constraint, replay)
    equals a single-process `verify` with the same seed, on 1, 2 or 3 workers and splits into
    14, 8 (5000 rounds up to whole blocks) or 1 task per plan. Catches: a block counted twice
    or skipped at a task boundary, a task's last block counted past its range, per-task keys
    instead of per-block keys, int32 sums, a plan sampled from its object instead of its JSON."""
    workers = _workers(client)[:n_workers]
    reports = verify_many(
        plans, SAMPLES, 11, client=client, task_samples=task_samples, workers=workers
    )
    assert [_numbers(r) for r in reports] == single


def test_sequential_check_over_cluster_equals_one_process(client, plans):
    """Verdict, samples used, looks and interval equal `check` in one process (the looks fixed
    in samples: each segment ends at a look, whatever the task size). Catches: counts read
    at task boundaries instead of the looks, segments in flight added after a decision."""
    budget = 60_000
    got = check_many(plans, 0.1, client=client, max_samples=budget, seed=5, task_samples=2048)
    want = [check(p, 0.1, max_samples=budget, seed=5) for p in plans]
    strip = lambda r: {k: v for k, v in r.to_dict().items() if k != "wall_s"}  # noqa: E731
    assert [strip(r) for r in got] == [strip(r) for r in want]
    assert [r.verdict for r in got] == ["PASS", "FAIL"]  # p = 0.008 and 0.72 against 0.1


def test_each_worker_compiles_once_per_plan_structure(client, plans):
    """After many tasks of the module's plans (one structure) on every worker, each worker
    process has compiled once. Catches: a compile per task or per plan (a worker-side cache
    keyed by the range or the plan's values, or dropped between tasks)."""
    verify_many(plans, 30 * 1024, 3, client=client, task_samples=1024)
    stats = client.run(lambda: (dict(_cluster.TASKS_RUN), dict(_cluster.COMPILES)))
    assert len(stats) == 3
    for tasks, compiles in stats.values():
        assert tasks["ranges"] >= 5, stats  # every worker ran tasks
        assert list(compiles.values()) == [1], stats  # one structure, compiled once


class _RecordingClient:
    """Runs tasks in this process and keeps what each carries."""

    def __init__(self):
        self.args: list[tuple] = []

    def submit(self, fn, *args, **kwargs):
        from concurrent.futures import Future

        self.args.append(args)
        f: Future = Future()
        f.set_result(fn(*args))
        return f

    def gather(self, futures):
        return [f.result() for f in futures]

    def cancel(self, futures):
        pass


def test_tasks_carry_plan_json_and_workers_revalidate(plans):
    """Catches: a pickled Plan (or any object) in a task, or a worker that samples a plan it
    has not validated (a NaN input accepted)."""
    fake = _RecordingClient()
    (rep,) = verify_many(plans[:1], 3000, 11, client=fake, task_samples=1024)
    assert rep.samples == 3000 and len(fake.args) == 3
    for args in fake.args:
        assert all(isinstance(a, (str, int, bool, type(None))) for a in args), args
        assert json.loads(args[0])["format"].startswith("sdlcs-plan")
    bad = json.loads(fake.args[0][0])
    bad["arrays"]["u"][0][0] = float("nan")
    with pytest.raises(PlanFileError, match="u"):
        _count_task(json.dumps(bad), 11, 0, 1, 1024, "all", False, None)
    with pytest.raises(TypeError, match="JSON text"):
        _count_task(plans[0], 11, 0, 1, 1024, "all", False, None)  # type: ignore[arg-type]


def test_cli_scheduler_same_json_as_one_process(client, plans, tmp_path, capsys):
    """`sdlcs verify --scheduler` writes the numbers of a plain run. Catches: the option
    ignored, other settings (seed, samples) not passed to the cluster."""
    f = tmp_path / "plan.json"
    save_plan(plans[0], f)
    out = {}
    for name, extra in (("local", []), ("cluster", ["--scheduler", client.scheduler.address])):
        argv = ["verify", str(f), "--samples", "5000", "--seed", "4", "--quiet", "--json"]
        assert _cli.main([*argv, str(tmp_path / f"{name}.json"), *extra]) == 0  # PASS
        recs = json.loads((tmp_path / f"{name}.json").read_text())["results"]
        out[name] = [{k: v for k, v in r.items() if k not in TIMING} for r in recs]
    assert out["cluster"] == out["local"]
    assert _cli.main(["verify", str(f), "--scheduler", "tcp://127.0.0.1:1", "--quiet"]) == 2
    assert "cannot connect" in capsys.readouterr().err


def test_worker_killed_mid_run_blocks_recomputed_once(client, plans):
    """SIGKILL a worker process after it has finished some tasks and while it runs others:
    its results (held in its memory) and its running tasks are recomputed elsewhere, and the
    counts still equal one process. Catches: lost blocks, blocks counted twice (a retried
    task's result added beside the original), a result taken from the dead worker."""
    p, n = plans[1], 100 * 1024
    want = verify(p, n, seed=11)
    runner = _ClusterRunner(p, 11, "all", None, (n,), False, client=client,
                            text=plan_text(p), task_samples=1024, lookahead=0)  # fmt: skip
    futures = runner.pending[0]
    pids = client.run(os.getpid)
    victim = None
    deadline = time.monotonic() + 60
    while victim is None and time.monotonic() < deadline:
        holders = client.who_has(futures)
        busy = client.processing()
        for w in pids:
            done_here = sum(w in ws for ws in holders.values())
            if done_here >= 1 and busy.get(w):
                victim = w
                break
        time.sleep(0.005)
    assert victim is not None, "no worker both finished and running tasks"
    os.kill(pids[victim], signal.SIGKILL)
    runner.run_chunk()
    assert len(runner.tasks) == len(futures) == 100
    assert pids[victim] not in {t["pid"] for t in runner.tasks}
    counts = runner.counts
    assert counts is not None
    assert (int(counts.valid), int(counts.violations)) == (n, want.violations)
    assert (np.asarray(counts.per_step) / n).tolist() == want.per_step.tolist()


# The tests below compile new plan structures on the workers: they stay after the test of one
# compile per structure (which counts the structures a worker has compiled).


def test_splitmix64_counts_on_the_cluster_equal_one_process(client, plans):
    """`rng="splitmix64"` travels with the tasks. Catches: workers drawing threefry numbers
    (the option dropped from the task), a block range keyed by task instead of block."""
    p = plans[1]
    want = _numbers(verify(p, SAMPLES, seed=11, rng="splitmix64"))
    (got,) = verify_many([p], SAMPLES, 11, client=client, task_samples=3 * 1024, rng="splitmix64")
    assert _numbers(got) == want and want["rng"] == "splitmix64"
    assert want["violations"] != _numbers(verify(p, SAMPLES, seed=11))["violations"]


def test_check_many_draws_from_its_generator(client, plans):
    """`check_many(rng=...)` equals `check(rng=...)` in one process. Catches: the rng not
    passed to the cluster's runner (its workers would count threefry samples)."""
    p = plans[0]
    (got,) = check_many([p], 0.1, client=client, max_samples=30_000, seed=5, rng="splitmix64")
    want = check(p, 0.1, max_samples=30_000, seed=5, rng="splitmix64")
    strip = lambda r: {k: v for k, v in r.to_dict().items() if k != "wall_s"}  # noqa: E731
    assert strip(got) == strip(want) and want.rng == "splitmix64"
    assert want.violations != verify(p, want.samples, seed=5).violations


def test_cluster_rate_excludes_the_workers_compile(client, plans):
    """A run whose workers compile (a chunk size no earlier task used: a new structure on every
    worker): `rollouts_per_s` is samples over the wall time less the longest compile, so
    samples / rate + compile_s fits in the call's wall time. Catches: the compile counted as
    sampling time (then samples / rate alone is about the whole call, and the sum exceeds it
    by the compile, seconds)."""
    n = 20 * 1024
    t = time.perf_counter()
    (r,) = verify_many(plans[:1], n, 5, client=client, task_samples=2048, chunk_size=2048)
    wall = time.perf_counter() - t
    assert r.compile_s > 0.3  # the workers compiled inside their first task
    assert n / r.rollouts_per_s + r.compile_s <= wall
    assert n / r.rollouts_per_s < wall - 0.3
