"""The Monte Carlo verifier against closed-form Gaussian probabilities and independent
references."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax._plan import plan_from_inputs
from sdlcs_jax._probability import clopper_pearson
from sdlcs_jax._verify import check, trajectories, verify

DT = 0.1
N = 6


def linear_model(p):
    """Contact-free: q = 10 > 0 always, so lambda = 0; an uncertain constant drift in g."""
    return sj.lcs(
        A=[[1.0, DT], [0.0, 0.9]],
        B=[[0.0], [DT]],
        C=[[0.0], [0.0]],
        D=[[0.0, 0.0]],
        E=[[0.0]],
        F=[[1.0]],
        h=[10.0],
        g=sj._lcs.jnp.stack([p["drift"] * DT, 0.0 * p["drift"]]),
    )


SYSTEM = sj.SDLCS(
    linear_model,
    {"drift": 0.0},
    {"drift": 0.05},
    W=np.diag([1e-4, 4e-4]),
    name="linear_test",
)
U = np.array([[1.0], [0.5], [0.0], [-0.5], [0.2], [0.0]])
SIGMA0 = np.diag([1e-3, 2e-4])


def analytic_moments():
    """Exact mean and covariance of x_k, with the drift as a constant augmented state."""
    A = np.array([[1.0, DT, DT], [0.0, 0.9, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([0.0, DT, 0.0])
    m = np.array([0.2, 0.0, 0.0])
    S = np.zeros((3, 3))
    S[:2, :2] = SIGMA0
    S[2, 2] = 0.05**2
    W = np.zeros((3, 3))
    W[:2, :2] = np.diag([1e-4, 4e-4])
    means, covs = [m[:2]], [S[:2, :2]]
    for k in range(N):
        m = A @ m + B * U[k, 0]
        S = A @ S @ A.T + W
        means.append(m[:2])
        covs.append(S[:2, :2])
    return np.array(means), np.array(covs)


def task_with(constraints, delta=0.2):
    return sj.Task(
        horizon=N,
        dt=DT,
        x0=[0.2, 0.0],
        Sigma0=SIGMA0,
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        constraints=constraints,
        epsilon=0.01,
        big_m=100.0,
        lambda_u=[1.0],
        delta=delta,
    )


def terminal_plan(p_true, delta=0.2):
    """A plan whose only constraint, x1_N <= b, fails with probability exactly p_true."""
    means, covs = analytic_moments()
    b = means[N, 0] + np.sqrt(covs[N, 0, 0]) * stats.norm.ppf(1 - p_true)
    task = task_with([sj.upper(0, b, 2, 0.1, "terminal", "x1_N")], delta)
    return plan_from_inputs(SYSTEM, task, U)


def test_probability_matches_closed_form():
    plan = terminal_plan(0.1)
    report = verify(plan, 200_000, seed=3)
    sd = np.sqrt(0.1 * 0.9 / report.samples)
    assert abs(report.probability - 0.1) < 4 * sd
    assert report.ci[0] <= 0.1 <= report.ci[1]
    assert report.lcp_failures == 0 and report.failed_solves == 0
    assert report.mode_agreement == 1.0  # never in contact, as planned
    assert report.per_constraint == {"x1_N": report.probability}
    np.testing.assert_allclose(report.per_step[:N], 0.0)
    assert report.per_step[N] == report.probability


def test_two_sided_terminal_set_closed_form():
    means, covs = analytic_moments()
    mu, sd = means[N, 1], np.sqrt(covs[N, 1, 1])
    lo, hi = mu - 1.0 * sd, mu + 2.0 * sd
    p = stats.norm.cdf(-1.0) + stats.norm.sf(2.0)
    plan = plan_from_inputs(SYSTEM, task_with(sj.two_sided(1, lo, hi, 2, 0.2, "terminal", "v")), U)
    report = verify(plan, 100_000, seed=4)
    assert abs(report.probability - p) < 4 * np.sqrt(p * (1 - p) / report.samples)
    low_rate = report.per_constraint["v_lower"]
    assert abs(low_rate - stats.norm.cdf(-1.0)) < 4 * np.sqrt(0.16 * 0.84 / report.samples)


def test_moments_match_analytic_propagation():
    plan = terminal_plan(0.1)
    traj = trajectories(plan, 20_000, seed=5)["x"]  # (S, N+1, nx)
    means, covs = analytic_moments()
    S = traj.shape[0]
    for k in range(N + 1):
        emp_mean = traj[:, k].mean(axis=0)
        sd = np.sqrt(np.diag(covs[k]) / S)
        assert np.all(np.abs(emp_mean - means[k]) < 4.5 * sd + 1e-15), k
        emp_cov = np.cov(traj[:, k].T)
        # sampling sd of a covariance entry: sqrt((s_ii s_jj + s_ij^2) / S)
        var = np.outer(np.diag(covs[k]), np.diag(covs[k])) + covs[k] ** 2
        assert np.all(np.abs(emp_cov - covs[k]) < 4.5 * np.sqrt(var / S) + 1e-15), k


def test_interval_coverage_over_repetitions():
    """Clopper-Pearson coverage over 400 repetitions of 100 samples, p = 0.1 known exactly."""
    plan = terminal_plan(0.1)
    flags = trajectories(plan, 40_000, seed=6)["violated"].reshape(400, 100)
    covered = [lo <= 0.1 <= hi for lo, hi in (clopper_pearson(int(f.sum()), 100) for f in flags)]
    # nominal 0.95 minus a slack of 3 binomial standard errors of the coverage estimate
    slack = 3 * np.sqrt(0.95 * 0.05 / 400)
    assert np.mean(covered) >= 0.95 - slack


def test_trajectories_are_the_verified_samples():
    plan = terminal_plan(0.1)
    flags = trajectories(plan, 3000, seed=7)["violated"]
    assert verify(plan, 3000, seed=7).violations == int(flags.sum())


def test_same_seed_same_numbers_any_chunk_size():
    plan = terminal_plan(0.3)
    a = verify(plan, 50_000, seed=11, chunk_size=1024)
    b = verify(plan, 50_000, seed=11, chunk_size=20_000)
    c = verify(plan, 50_000, seed=11)
    assert a.violations == b.violations == c.violations
    np.testing.assert_array_equal(a.per_constraint_step, b.per_constraint_step)
    assert verify(plan, 50_000, seed=12).violations != a.violations


def test_prefix_property():
    """The first n samples are the same whatever the total: counts grow monotonically."""
    plan = terminal_plan(0.3)
    small = verify(plan, 1500, seed=2, chunk_size=1024)
    big = verify(plan, 4000, seed=2, chunk_size=1024)
    flags = trajectories(plan, 4000, seed=2)["violated"]
    assert small.violations == int(flags[:1500].sum())
    assert big.violations == int(flags.sum())


_DEVICE_SCRIPT = """
import json, sys
import jax
sys.path.insert(0, {tests!r})
import test_verify as tv
from sdlcs_jax._verify import verify
r = verify(tv.terminal_plan(0.3), 40_000, seed=21, chunk_size=4096)
print(json.dumps({{"devices": len(jax.devices()), "violations": r.violations,
                   "per_step": r.per_step.tolist()}}))
"""


@pytest.mark.parametrize("devices", [1, 2])
def test_device_invariance(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    env["JAX_PLATFORMS"] = "cpu"
    script = _DEVICE_SCRIPT.format(tests=os.path.dirname(__file__))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == devices
    here = verify(terminal_plan(0.3), 40_000, seed=21, chunk_size=4096)
    assert got["violations"] == here.violations
    assert got["per_step"] == here.per_step.tolist()


def test_sequential_check_decides_far_from_delta():
    assert check(terminal_plan(0.01), 0.1, max_samples=200_000, seed=1).verdict == "PASS"
    assert check(terminal_plan(0.3), 0.1, max_samples=200_000, seed=1).verdict == "FAIL"


def test_sequential_check_inconclusive_near_delta():
    result = check(terminal_plan(0.1), 0.1, max_samples=20_000, seed=1)
    assert result.verdict == "INCONCLUSIVE"
    assert result.samples == 20_000


def test_check_stops_early():
    result = check(terminal_plan(0.001), 0.2, max_samples=1_000_000, seed=1, chunk_size=1024)
    assert result.verdict == "PASS" and result.samples < 50_000


def test_replay_deviation_reported():
    plan = terminal_plan(0.1)
    assert verify(plan, 1000).replay_max_dev < 1e-12
    shifted = plan.replace(x=np.asarray(plan.x) + np.array([0.0, 0.25]))
    report = verify(shifted, 1000)
    assert report.replay_max_dev == pytest.approx(0.25)
    np.testing.assert_allclose(report.replay_dev, [0.0, 0.25], atol=1e-12)


def test_terminal_events_ignore_running_constraints():
    means, covs = analytic_moments()
    running = sj.upper(0, means[2, 0], 2, 0.1, "running", "x1_run")  # violated ~half the time
    b = means[N, 0] + np.sqrt(covs[N, 0, 0]) * stats.norm.ppf(0.95)
    task = task_with([running, sj.upper(0, b, 2, 0.1, "terminal", "x1_N")])
    plan = plan_from_inputs(SYSTEM, task, U)
    full = verify(plan, 20_000, seed=1)
    term = verify(plan, 20_000, seed=1, events="terminal")
    assert full.probability > 0.4
    assert abs(term.probability - 0.05) < 4 * np.sqrt(0.05 * 0.95 / 20_000)


def test_bad_arguments_raise_clear_errors():
    plan = terminal_plan(0.1)
    with pytest.raises(ValueError, match="samples: expected a positive integer, got 0"):
        verify(plan, 0)
    with pytest.raises(
        ValueError, match=r"events: expected one of \('all', 'terminal'\), got 'some'"
    ):
        verify(plan, 10, events="some")
    with pytest.raises(ValueError, match=r"confidence: expected a number in \(0, 1\)"):
        verify(plan, 10, confidence=1.5)


def test_plans_of_one_system_share_a_compilation():
    from sdlcs_jax import _verify

    verify(terminal_plan(0.1), 1000)
    before = len(_verify._COMPILED)
    verify(terminal_plan(0.2, delta=0.3), 1000)
    assert len(_verify._COMPILED) == before


@pytest.mark.parametrize("name", systems.names())
def test_benchmark_agrees_with_numpy_reference(name):
    """Verifier vs an independent numpy loop (its own random numbers, Python Lemke)."""
    from sdlcs_jax._reference import verify_numpy

    plan = _benchmark_plan(name)
    n_ref = 400
    ref = verify_numpy(plan, n_ref, seed=0)
    fast = verify(plan, 20_000, seed=0)
    p = (ref["violations"] + fast.violations) / (n_ref + fast.samples)
    se = np.sqrt(max(p * (1 - p), 1e-4) * (1 / n_ref + 1 / fast.samples))
    assert abs(ref["violations"] / n_ref - fast.probability) < 4 * se
    assert fast.lcp_failures == 0


def _benchmark_plan(name):
    """A fixed open-loop input sequence for each benchmark (not a planner output)."""
    system, task = systems.get(name)
    N = task.horizon
    if name == "cartpole_softwalls":
        u = np.zeros((N, 1))
        u[:3], u[3:10] = -3.0, 3.0
    elif name == "sliding_box":
        u = np.full((N, 1), 0.5)
        u[:4] = 4.0
    else:
        u = np.zeros((N, 2))
        u[:5, 0], u[:5, 1] = 2.0, -3.0
    return plan_from_inputs(system, task, u)


@pytest.mark.parametrize("push, expected", [(0.0, "all"), (3.0, "none")])
def test_multiple_solution_count_on_the_box(push, expected):
    """Sticking friction LCPs have many solutions (lambda+ = lambda- = t); sliding ones one."""
    system, task = systems.get("sliding_box")
    plan = plan_from_inputs(system, task, np.full((task.horizon, 1), push))
    report = verify(plan, 2000, count_solutions=True)
    total = report.samples * task.horizon
    assert report.multiple_solution_lcps == (total if expected == "all" else 0)
    assert verify(plan, 2000).multiple_solution_lcps is None  # not counted by default


def test_diagonal_lcps_are_unique():
    report = verify(_benchmark_plan("cartpole_softwalls"), 2000)
    assert report.solver == "Diagonal" and report.multiple_solution_lcps == 0


def test_kept_trajectories_and_bands():
    """`keep` returns the first samples' states (the same as `trajectories`), and the bands
    hold their stated share of them at every step."""
    plan = terminal_plan(0.2)
    report = verify(plan, 5000, seed=3, keep=2000, band_levels=(0.9, 0.99))
    X = report.trajectories
    assert X.shape == (2000, N + 1, 2)
    np.testing.assert_allclose(X, trajectories(plan, 2000, seed=3)["x"], rtol=0, atol=1e-12)
    # the initial states are x0 ~ N(x0, Sigma0)
    np.testing.assert_allclose(X[:, 0].mean(axis=0), [0.2, 0.0], atol=4 * np.sqrt(1e-3 / 2000))
    for level, (lo, hi) in report.bands.items():
        assert lo.shape == hi.shape == (N + 1, 2) and np.all(lo <= hi)
        inside = np.mean((X >= lo) & (X <= hi), axis=0)
        assert np.all(np.abs(inside - level) <= 2 / 2000)
    # the kept states have the analytic spread at the final step
    _, covs = analytic_moments()
    sd = np.std(X[:, N, 0])
    assert abs(sd / np.sqrt(covs[N, 0, 0]) - 1) < 4 / np.sqrt(2 * 2000)
    assert verify(plan, 5000, seed=3).trajectories is None


def test_progress_bar_only_when_asked(capsys):
    plan = terminal_plan(0.2)
    verify(plan, 3000, seed=0, chunk_size=1024, progress=True)
    err = capsys.readouterr().err
    assert "verify linear_test" in err and "3,000/3,000" in err and err.endswith("\n")
    verify(plan, 3000, seed=0, progress=False)
    check(plan, delta=0.2, max_samples=4096, progress=False)
    assert capsys.readouterr().err == ""
    # the default is off when stderr is not a terminal (as under pytest)
    verify(plan, 3000, seed=0)
    assert capsys.readouterr().err == ""


def test_chunks_in_flight_do_not_change_the_counts():
    from sdlcs_jax._verify import _Runner

    plan = terminal_plan(0.3)
    counts = []
    for lookahead in (0, 1, 3):
        runner = _Runner(plan, 5, "all", None, 2048, (3072, 5120, 9000), lookahead=lookahead)
        seen = []
        while runner.done < 9000:
            runner.run_chunk()
            seen.append(runner.done)
        assert {3072, 5120} <= set(seen)  # no chunk runs past a stop
        assert len(runner.pending) == 0 and runner.done == 9000
        counts.append(runner.counts)
    for c in counts[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(c, counts[0], strict=True))
    assert int(counts[0].violations) == verify(plan, 9000, seed=5).violations


def test_unpromised_plans_have_no_planned_delta():
    from pathlib import Path

    from sdlcs_jax._verify import NO_DELTA, planned_delta

    stored = Path(__file__).resolve().parents[1] / "verify" / "plans"
    erm = sj.load_plan(stored / "sliding_box_erm_b1000.json")
    miqpcc = sj.load_plan(stored / "sliding_box_miqpcc_d0.1.json")
    assert planned_delta(erm) is None and planned_delta(miqpcc) == 0.1
    report = verify(erm, 2000, seed=0)
    assert report.planned_delta is None and report.verdict == NO_DELTA
    assert report.to_dict()["delta"] is None
    with pytest.raises(ValueError, match="a 'erm' plan promises no violation probability"):
        check(erm, max_samples=2000)
    assert check(erm, 0.2, max_samples=100_000, events="terminal").verdict == "FAIL"
    assert verify(miqpcc, 2000, seed=0).verdict == "PASS"
