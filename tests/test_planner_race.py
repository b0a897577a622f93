"""`race=(...)` (planners/miqp/_race.py): SCIP runs in child processes, the first proof wins.

The workers are shared by the tests of this module (kept between races) and ended at its
end; the tests that kill workers come last, so that only they pay fresh processes.
"""

import math
import os
import signal

import numpy as np
import pytest

from sdlcs_jax import load_plan, systems
from sdlcs_jax._lcs import affine_copy
from sdlcs_jax._options import RACE_RUNS
from sdlcs_jax.planners import MIQPSettings, plan_miqpcc
from sdlcs_jax.planners.miqp import relative_gap
from sdlcs_jax.planners.miqp._problem_data import (
    system_data,
    system_from_data,
    task_data,
    task_from_data,
)
from sdlcs_jax.planners.miqp._race import (
    RACE_SETTINGS,
    _Child,
    _combined,
    _run_settings,
    race_processes,
    shutdown_race_workers,
)

STORED = "verify/plans/cartpole_softwalls_miqpcc_d0.5.json"  # proven optimal (gap <= 1e-5)
RUNS = ("erm", "nominal")


@pytest.fixture(scope="module", autouse=True)
def workers():
    yield
    shutdown_race_workers()
    assert race_processes() == {}


def _gone(pid: int) -> bool:
    """The process no longer exists (killed and reaped: not even a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _busy() -> dict:
    return {pid: run for pid, run in race_processes().items() if run is not None}


def test_problem_data_round_trip():
    """The plain data of a benchmark system (by name) and of a custom one (its affine
    copy, not a registry model), and of a task with infinite bounds and step lists, rebuild
    the same arrays exactly.

    Catches: a field dropped or reordered, an infinite bound lost in JSON, a custom model
    sent by name (it would not rebuild: the check of the nominal matrices fails).
    """
    import json

    system, task = systems.get("cartpole_softwalls", 0.1)
    task = task.replace(u_max=np.full(system.nu, np.inf))
    for s in (system, affine_copy(system)):
        data = json.loads(json.dumps(system_data(s)))
        assert data["kind"] == ("benchmark" if s is system else "affine")
        back = system_from_data(data)
        for name, m in s.nominal.as_dict().items():
            assert np.array_equal(np.asarray(back.nominal.as_dict()[name]), np.asarray(m))
        for p, d in s.sensitivities().items():
            for f, m in d.as_dict().items():
                assert np.array_equal(
                    np.asarray(back.sensitivities()[p].as_dict()[f]), np.asarray(m)
                )
        assert np.array_equal(np.asarray(back.W), np.asarray(s.W))
        assert back.param_std == s.param_std and back.contact_names == s.contact_names
    t = task_from_data(json.loads(json.dumps(task_data(task))))
    for f in ("x0", "Sigma0", "Q", "R", "u_min", "u_max", "lambda_u"):
        assert np.array_equal(np.asarray(getattr(t, f)), np.asarray(getattr(task, f))), f
    assert t.constraints == task.constraints
    assert (t.horizon, t.delta, t.epsilon, t.big_m, t.sigma_y) == (
        task.horizon,
        task.delta,
        task.epsilon,
        task.big_m,
        task.sigma_y,
    )


def test_reports_are_read_by_job_and_a_cut_line_is_skipped():
    """A worker's lines: those of an earlier job are dropped, a line split over two reads is
    joined, and a line cut by a kill is skipped.

    Catches: a late report of an earlier race taken for this one, a cut line that crashes
    the parent (a JSON error).
    """
    from sdlcs_jax.planners.miqp._race_pool import Worker

    w = Worker.__new__(Worker)  # its line reader only: no process
    w.buffer = b""
    assert w.messages(b'{"job": 1, "progress": [0, 1, 0]}\n{"job": 2, "prog', 2) == []
    got = w.messages(b'ress": [0, 2, 1]}\n{"job": 2, "res\n{"jo', 2)
    assert got == [{"job": 2, "progress": [0, 2, 1]}] and w.buffer == b'{"jo'


def test_race_settings_are_checked():
    assert set(RACE_SETTINGS) == set(RACE_RUNS)
    assert MIQPSettings().race is None
    assert MIQPSettings(race=["erm", "nominal"]).race == ("erm", "nominal")
    with pytest.raises(ValueError, match="race: expected two or more different runs"):
        MIQPSettings(race=("erm",))
    with pytest.raises(ValueError, match="race: expected two or more different runs"):
        MIQPSettings(race=("erm", "erm"))
    with pytest.raises(ValueError, match=r"race: expected one of \('solver'"):
        MIQPSettings(race=("erm", "fast"))
    with pytest.raises(ValueError, match="race: SCIP runs with threads=1"):
        MIQPSettings(race=RUNS, threads=2)


def test_race_is_refused_without_posix_signals(monkeypatch):
    """Where the platform lacks SIGKILL or pthread_sigmask (Windows) a race is refused when
    the settings are made, with a message naming what is missing; without race nothing
    changes. Catches: a race that starts and fails later (an AttributeError mid-race, or
    children that cannot be stopped)."""
    monkeypatch.delattr(signal, "pthread_sigmask", raising=False)
    with pytest.raises(
        ValueError, match=r"race: needs POSIX signals \(missing .*: signal.pthread_sigmask\)"
    ):
        MIQPSettings(race=RUNS)
    monkeypatch.delattr(signal, "SIGKILL", raising=False)
    with pytest.raises(ValueError, match="signal.SIGKILL and signal.pthread_sigmask"):
        MIQPSettings(race=RUNS)
    assert MIQPSettings().race is None


class _Alive:
    """A stand-in for a worker's process: alive, never started."""

    def __init__(self, pid: int):
        self.pid = pid

    def poll(self):
        return None


def test_the_pool_never_hands_out_a_worker_twice():
    """Idle workers are reserved (busy) by `workers` itself, under the pool's lock: two
    calls in a row, and four threads at once, get disjoint workers, each busy with its run.
    Stand-in workers (no process), so that nothing is started.

    Catches: an idle worker handed to two races (the old pool marked a worker busy only
    when its job was sent: two races from two threads could write to one worker), and a
    reservation left behind when a new worker fails to start.
    """
    import threading

    from sdlcs_jax.planners.miqp import _race_pool

    def fake(pid: int):
        w = _race_pool.Worker.__new__(_race_pool.Worker)
        w.proc, w.busy, w.verbose, w.buffer, w.log = _Alive(pid), None, False, b"", None
        return w

    fakes = {-(n + 1): fake(-(n + 1)) for n in range(8)}
    saved = dict(_race_pool._WORKERS)
    _race_pool._WORKERS.clear()
    _race_pool._WORKERS.update(fakes)
    try:
        a, b = _race_pool.workers(RUNS, False), _race_pool.workers(RUNS, False)
        assert not {id(w) for w in a} & {id(w) for w in b}
        assert [w.busy for w in a] == list(RUNS) == [w.busy for w in b]
        for w in a + b:
            w.busy = None
        got: list = []
        barrier = threading.Barrier(4)

        def race() -> None:
            barrier.wait()
            got.append(_race_pool.workers(RUNS, False))

        threads = [threading.Thread(target=race) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        handed = [id(w) for pair in got for w in pair]
        assert len(handed) == 8 == len(set(handed))
        # a worker that will not start: the idle one taken before it is free again
        for w in fakes.values():
            w.busy = "other race"
        fakes[-1].busy = None

        def fails(verbose):
            raise OSError("no process")

        real = _race_pool.Worker
        _race_pool.Worker = fails
        try:
            with pytest.raises(OSError, match="no process"):
                _race_pool.workers(RUNS, False)
        finally:
            _race_pool.Worker = real
        assert fakes[-1].busy is None
    finally:
        _race_pool._WORKERS.clear()
        _race_pool._WORKERS.update(saved)


def test_every_setting_reaches_the_child():
    """A run's child gets every `MIQPSettings` field the caller set, except those the race
    owns (`race`, `progress`, `threads`). Catches a new field (e.g. `formulation`,
    `mode_counts`) silently dropped: the child would solve the default formulation."""
    import dataclasses

    from sdlcs_jax.planners.miqp._race_child import _settings

    caller = MIQPSettings(
        race=RUNS, formulation="hull", mode_counts=True, conflict_cuts=True, time_limit=3.0
    )
    sent = _run_settings(caller, "nominal")
    owned = {"race", "progress", "threads"}
    names = {f.name for f in dataclasses.fields(MIQPSettings)} - owned
    assert set(sent) - {"threads"} == names
    child = _settings(sent, None)
    for name in names - {"first_point", "allocation"}:
        assert getattr(child, name) == getattr(caller, name), name
    assert child.first_point == "nominal" and child.threads == 1 and child.race is None


def _child(run: str, *, objective=None, status="time_limit", bound=-math.inf, final=None):
    c = _Child(run, worker=None, job=0, started=0.0, bound=bound)  # type: ignore[arg-type]
    c.ended = 1.0
    if objective is None:
        c.error, c.stopped = ("stopped", "stopped", ()), True
        return c
    system, task = systems.get("cartpole_softwalls", 0.5)
    plan = load_plan(STORED)
    c.result = {
        "u": np.asarray(plan.u).tolist(),
        "x": np.asarray(plan.x).tolist(),
        "lam": np.asarray(plan.lam).tolist(),
        "z": np.asarray(plan.z).tolist(),
        "Sigma_x": np.asarray(plan.Sigma_x).tolist(),
        "psi": np.asarray(plan.psi).tolist(),
        "objective": objective,
        "status": status,
        "gap": 0.5,
        "solve_time": 1.0,
        "solver": "SCIP",
        "settings": {"dual_bound": final, "planner_time": 1.0},
    }
    return c


@pytest.mark.parametrize(
    "other_bound, status", [(0.99995, "optimal"), (0.995, "time_limit"), (-math.inf, "time_limit")]
)
def test_combined_report_takes_the_best_bound_of_all_runs(other_bound, status):
    """The returned point is the cheapest; its bound is the largest of every run's bound
    (a stopped run's last reported one included); "optimal" exactly where that gap is at
    most mip_gap; the record names the returned run and each run's status.

    Catches: the returned run's own bound used (gap 1e-2: never optimal), the winner's
    status copied, the cheaper point not returned.
    """
    system, task = systems.get("cartpole_softwalls", 0.5)
    a = _child("erm", objective=1.0, final=0.99)
    b = _child("nominal", objective=1.02, final=0.98)
    c = _child("nominal_seed", bound=other_bound)  # stopped before its report
    plan = _combined([a, b, c], None, MIQPSettings(race=RUNS), 0.0, "miqpcc", system, task)
    bound = max(0.99, other_bound)
    assert plan.objective == 1.0 and plan.settings["dual_bound"] == bound
    assert plan.gap == pytest.approx(relative_gap(1.0, bound), rel=1e-12)
    assert plan.status == status
    record = plan.settings["race"]
    assert record["returned"] == "erm" and record["winner"] is None
    assert [r["status"] for r in record["results"]] == ["time_limit", "time_limit", "stopped"]


class _Scripted:
    """A stand-in for a worker's process: its stdout is a pipe this test writes to; at
    SIGINT it writes `on_sigint` (a JSON line or nothing) and closes the pipe (it ended)."""

    def __init__(self, pid: int, job: int, on_sigint: dict | None):
        import json

        read, self.write = os.pipe()
        self.stdout, self.pid, self.returncode = os.fdopen(read, "rb"), pid, None
        self.line = None if on_sigint is None else json.dumps({**on_sigint, "job": job})

    def send(self, message: dict, job: int) -> None:
        import json

        os.write(self.write, (json.dumps({**message, "job": job}) + "\n").encode())

    def poll(self):
        return self.returncode

    def send_signal(self, sig) -> None:
        if self.returncode is None:
            if self.line is not None:
                os.write(self.write, (self.line + "\n").encode())
            os.close(self.write)
            self.returncode = -int(sig)

    def wait(self, timeout=None):
        return self.returncode


def _scripted(run: str, job: int, on_sigint: dict | None = None) -> _Child:
    from sdlcs_jax.planners.miqp import _race_pool

    w = _race_pool.Worker.__new__(_race_pool.Worker)
    w.proc, w.busy, w.verbose, w.buffer, w.log = (
        _Scripted(-job, job, on_sigint),
        run,
        False,
        b"",
        None,
    )
    return _Child(run, worker=w, job=job, started=0.0)


def _close(children: list[_Child]) -> None:
    for c in children:
        c.worker.proc.send_signal(0)  # ended, if it had not
        c.worker.proc.stdout.close()


def _result(status: str, objective: float, final: float) -> dict:
    return {"result": {"status": status, "objective": objective, "settings": {"dual_bound": final}}}


@pytest.mark.parametrize("status, wins", [("optimal", True), ("gap_unverified", False)])
def test_only_a_proven_gap_wins_the_race(status, wins):
    """A run that ends "gap_unverified" (the solver said optimal, the gap read back is 1e-2,
    not within mip_gap) does not win: the other run goes on until the limit (here already
    reached: t0 long ago), and the race reports no winner and that it timed out; an
    "optimal" run wins at once. Stand-in processes (pipes), no solver.

    Catches: "gap_unverified" accepted as a win (the race stopped on a run that proved
    nothing; review #3), a timed-out race not told apart from a proven one.
    """
    import time

    from sdlcs_jax.planners.miqp._race import _wait

    a = _scripted("erm", 901)
    b = _scripted("nominal", 902, {"error": {"type": "KeyboardInterrupt", "message": "stopped"}})
    a.worker.proc.send(_result(status, 1.0, 0.99), a.job)
    a.worker.proc.send_signal(0)  # its job has ended: the pipe closes after its report
    limit = None if wins else 5.0
    settings = MIQPSettings(race=RUNS, time_limit=limit)
    t0 = time.perf_counter() - (0.0 if wins else 1000.0)
    try:
        winner, timed_out = _wait([a, b], settings, t0)
    finally:
        _close([a, b])
    assert (winner, timed_out) == (("erm", False) if wins else (None, True))
    assert b.error is not None and b.error[0] == "stopped"  # stopped by the race, both times


def test_a_race_stopped_at_its_limit_without_a_point_names_the_limit():
    """Every run stopped at the deadline before a point (each child's KeyboardInterrupt,
    "stopped"): `NoIncumbentError` naming the time limit, as one solve says (exit 1 with
    "raise time_limit"), not a bare "every run failed"; where the race was not stopped at
    its limit the same runs still read as a planning failure.

    Catches: a race out of time reading as "planning failed" (review #8).
    """
    import time

    from sdlcs_jax._errors import NoIncumbentError, PlanningError
    from sdlcs_jax.planners.miqp._race import _wait

    system, task = systems.get("cartpole_softwalls", 0.5)
    stop = {"error": {"type": "KeyboardInterrupt", "message": "stopped"}}
    children = [_scripted("erm", 903, stop), _scripted("nominal", 904, stop)]
    settings = MIQPSettings(race=RUNS, time_limit=5.0)
    try:
        winner, timed_out = _wait(children, settings, time.perf_counter() - 1000.0)
    finally:
        _close(children)
    assert winner is None and timed_out
    with pytest.raises(NoIncumbentError, match=r"time limit \(5.0 s\).*raise time_limit"):
        _combined(children, None, settings, 0.0, "miqpcc", system, task, timed_out=True)
    with pytest.raises(PlanningError) as caught:
        _combined(children, None, settings, 0.0, "miqpcc", system, task)
    assert not isinstance(caught.value, NoIncumbentError)


@pytest.mark.parametrize("seen_dead", [True, False])
def test_a_worker_dead_before_its_job_is_a_crash_with_its_log(seen_dead, tmp_path):
    """A worker process that ended before its job was written (here it exits at once,
    saying "boom" on stderr): `RuntimeError` naming its pid and its log's tail (a crash,
    `sdlcs`'s exit 4), whether it is seen dead before the write (`seen_dead`) or only by the
    write itself (its stdin's broken pipe).

    Catches: the `BrokenPipeError` of the worker's stdin escaping (`sdlcs` reads it as
    "stdout closed", exit 141, no message; review #1).
    """
    import subprocess
    import sys
    import tempfile

    from sdlcs_jax.planners.miqp import _race_pool

    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stderr.write('boom'); sys.exit(3)"],
        stdin=subprocess.PIPE,
        stderr=log,
    )
    proc.wait(timeout=30)
    w = _race_pool.Worker.__new__(_race_pool.Worker)
    w.busy, w.verbose, w.buffer, w.log = None, False, b"", log
    if seen_dead:
        w.proc = proc
    else:  # it looks alive: only the write finds it dead

        class _Lying:
            pid, stdin = proc.pid, proc.stdin

            def poll(self):
                return None

        w.proc = _Lying()  # type: ignore[assignment]
    job = {"payload": "x" * (1 << 17)}  # more than a pipe's buffer: the write itself fails
    message = rf"race worker {proc.pid} ended before its job" + (": boom" if seen_dead else "")
    with pytest.raises(RuntimeError, match=message):
        w.start(1, "erm", job)
    proc.stdin.close()
    log.close()


def test_race_proves_the_stored_optimum_and_stops_the_other_run():
    """Both runs race on the cartpole: the plan is the stored proven optimum (1e-6), its gap
    is recomputed from the recorded bound, the record names the winner and both runs'
    times, and afterwards no worker is busy (the other run was stopped, or had ended).

    Catches: a child solving another problem (another optimum), a bound or status copied
    from the wrong run, a loser left running after the proof.
    """
    system, task = systems.get("cartpole_softwalls", 0.5)
    calls: list = []
    plan = plan_miqpcc(system, task, time_limit=30, race=RUNS, progress=calls.append)
    optimum = load_plan(STORED).objective
    assert plan.status == "optimal" and abs(plan.objective - optimum) <= 1e-6 * optimum
    # every progress call, the first included, carries an incumbent (no (inf, -inf) report)
    assert calls and all(math.isfinite(p.incumbent) for p in calls)
    bound = plan.settings["dual_bound"]
    assert plan.gap == relative_gap(plan.objective, max(min(bound, plan.objective), 0.0))
    assert plan.gap <= 1e-4
    record = plan.settings["race"]
    assert list(record["runs"]) == list(RUNS) and record["winner"] in RUNS
    assert [r["run"] for r in record["results"]] == list(RUNS)
    assert all(r["wall_time"] is not None for r in record["results"])
    assert bound == max(r["bound"] for r in record["results"] if r["bound"] is not None)
    assert _busy() == {}


def test_time_limit_ends_both_runs_with_an_honest_gap():
    """The sliding box is not proven in 2 s: both runs end at the limit, the status is not
    "optimal", the bound is the larger of the two runs' and the gap is computed from it.

    Catches: "optimal" reported from one run's own check, the race waiting past the limit.
    """
    system, task = systems.get("sliding_box", 0.5)
    plan = plan_miqpcc(system, task, time_limit=2.0, race=RUNS)
    assert plan.status == "time_limit" and plan.gap > 1e-4
    results = plan.settings["race"]["results"]
    assert all(r["status"] == "time_limit" for r in results)
    bounds = [r["bound"] for r in results if r["bound"] is not None]
    assert plan.settings["dual_bound"] == max(bounds)
    assert plan.gap == pytest.approx(relative_gap(plan.objective, max(bounds)), rel=1e-12)
    assert plan.settings["race"]["time"] < 2.0 + 30
    assert _busy() == {}


def test_keyboard_interrupt_leaves_no_child_running():
    """A KeyboardInterrupt in the parent (raised by its progress callback) propagates, and
    the workers that were solving are killed and reaped.

    Catches: children left running (orphans) after an exception in the parent.
    """
    system, task = systems.get("cartpole_softwalls", 0.2)
    seen: list[int] = []

    def interrupt(_progress) -> None:
        seen.extend(_busy())
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        plan_miqpcc(system, task, time_limit=30, race=RUNS, progress=interrupt)
    assert len(seen) == 2 and all(_gone(pid) for pid in seen)
    assert _busy() == {}


def test_a_crashed_child_does_not_lose_the_other_result():
    """One child is killed (SIGKILL) at the race's first progress report: the other run's
    result is returned (the stored optimum), the record says the killed run crashed, and
    the dead worker is reaped and not reused.

    Catches: a crash that raises or hangs, a dead worker kept in the pool.
    """
    system, task = systems.get("cartpole_softwalls", 0.5)
    killed: list[int] = []

    def kill_erm(_progress) -> None:
        if not killed:
            pid = next(p for p, run in _busy().items() if run == "erm")
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    plan = plan_miqpcc(system, task, time_limit=30, race=RUNS, progress=kill_erm)
    optimum = load_plan(STORED).objective
    assert abs(plan.objective - optimum) <= 1e-6 * optimum and plan.status == "optimal"
    results = {r["run"]: r for r in plan.settings["race"]["results"]}
    assert results["erm"]["status"] == "crashed" and "status -9" in results["erm"]["message"]
    assert plan.settings["race"]["returned"] == "nominal"
    assert _gone(killed[0]) and killed[0] not in race_processes()


def test_every_child_crashing_is_a_clear_error():
    """Both children killed: a crash (RuntimeError, `sdlcs plan`'s crash status, not a
    planning failure's) that names each run and what happened.

    Catches: a race that returns nothing, hangs, hides which runs failed, or reports lost
    processes as a planning outcome.
    """
    system, task = systems.get("cartpole_softwalls", 0.5)

    def kill_all(_progress) -> None:
        for pid in _busy():
            os.kill(pid, signal.SIGKILL)

    with pytest.raises(
        RuntimeError,
        match=r"race: every run failed, not by a planning outcome \(erm: crashed: .*nominal",
    ):
        plan_miqpcc(system, task, time_limit=30, race=RUNS, progress=kill_all)
    assert _busy() == {}
