"""The Monte Carlo verifier against closed-form Gaussian probabilities and independent
references."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    DT,
    SYSTEM,
    N,
    U,
    analytic_moments,
    rollout_draws,
    task_with,
    terminal_plan,
)
from scipy import stats

import sdlcs_jax as sj
from sdlcs_jax import check, clopper_pearson, plan_from_inputs, systems, trajectories, verify
from sdlcs_jax._rollout import BLOCK  # the rollouts' block of random numbers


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
    """Clopper-Pearson coverage over 2000 repetitions of 100 verifier samples, p = 0.1 known
    exactly: within 4 standard errors, from both sides, of the exact coverage at
    (n, p) = (100, 0.1) (the binomial pmf summed over the k whose interval covers p), which is
    0.9557 (the same with tests/test_intervals.py's bisection reference intervals).

    Catches: an interval that always covers ([0, 1]) or the 90 % interval returned for 95 %;
    verifier samples whose P is not 0.1 (the rollout's state noise scaled by 1.3).
    """
    plan = terminal_plan(0.1)
    reps, n = 2000, 100
    flags = trajectories(plan, reps * n, seed=6)["violated"].reshape(reps, n)
    covered = [lo <= 0.1 <= hi for lo, hi in (clopper_pearson(int(f.sum()), n) for f in flags)]
    k = np.arange(n + 1)
    inside = [lo <= 0.1 <= hi for lo, hi in (clopper_pearson(int(j), n) for j in k)]
    exact = float(np.sum(stats.binom.pmf(k, n, 0.1)[inside]))
    assert exact == pytest.approx(0.9557, abs=1e-4)
    assert abs(np.mean(covered) - exact) < 4 * np.sqrt(exact * (1 - exact) / reps)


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
import helpers as tv
from sdlcs_jax import verify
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


# --- closed forms with contact ------------------------------------------------------------
#
# Two independent floors: y_i = x_i + h_i + lambda_i + v_i (F = I), x' = x + lambda + w (C = I),
# so lambda_i = max(0, -q_i) and x'_i = max(x_i, -(h_i + v_i)) + w_i: a sample whose state
# starts below the floor is pushed up to it. The floor h_1 is uncertain and channel 1 noisy.
FLOOR_H = (0.1, 0.0)
FLOOR_STD = 0.01  # std of h_1
FLOOR_V = 1e-4  # variance of v_1
FLOOR_W = 1e-4  # variance of w_i
FLOOR_X0 = (-0.12, 0.02)
FLOOR_SIGMA0 = (4e-4, 1e-4)
FLOOR_EPS = 0.01


def floor_model(p):
    return sj.lcs(
        A=np.eye(2),
        B=np.zeros((2, 1)),
        C=np.eye(2),
        D=np.eye(2),
        E=np.zeros((2, 1)),
        F=np.eye(2),
        h=jnp.stack([p["h1"], p["h2"]]),
    )


FLOORS = sj.SDLCS(
    floor_model,
    {"h1": FLOOR_H[0], "h2": FLOOR_H[1]},
    {"h1": FLOOR_STD},
    W=FLOOR_W * np.eye(2),
    V=np.diag([FLOOR_V, 0.0]),
    name="floors_test",
    contact_names=("floor1", "floor2"),
)


def floor_plan(b1, lo2=0.005, horizon=1):
    """Terminal x1_N <= b1 and x2_N >= lo2; zero inputs."""
    task = sj.Task(
        horizon=horizon,
        dt=DT,
        x0=FLOOR_X0,
        Sigma0=np.diag(FLOOR_SIGMA0),
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        constraints=[
            sj.upper(0, b1, 2, 0.1, "terminal", "x1_N"),
            sj.lower(1, lo2, 2, 0.1, "terminal", "x2_N"),
        ],
        epsilon=FLOOR_EPS,
        big_m=100.0,
        lambda_u=[1.0, 1.0],
        delta=0.2,
    )
    return plan_from_inputs(FLOORS, task, np.zeros((horizon, 1)))


def floor_one_step_truth(b1, lo2):
    """Exact one-step probabilities by quadrature over w (scipy.integrate, no sampling)."""
    from scipy import integrate

    sw = np.sqrt(FLOOR_W)
    s0 = np.sqrt(FLOOR_SIGMA0)
    s_floor = np.sqrt(FLOOR_STD**2 + FLOOR_V)  # std of -(h_1 + v_1)

    def below(c, t):  # P(max(x0_1, floor_1) <= c - t)
        return stats.norm.cdf((c - t - FLOOR_X0[0]) / s0[0]) * stats.norm.cdf(
            (c - t + FLOOR_H[0]) / s_floor
        )

    p1 = 1 - integrate.quad(lambda t: stats.norm.pdf(t, 0, sw) * below(b1, t), -1, 1)[0]

    def under(t):  # P(max(x0_2, -h_2) < lo2 - t)
        c = lo2 - t
        return stats.norm.cdf((c - FLOOR_X0[1]) / s0[1]) if c > -FLOOR_H[1] else 0.0

    p2 = integrate.quad(
        lambda t: stats.norm.pdf(t, 0, sw) * under(t), -1, 1, points=[lo2 + FLOOR_H[1]]
    )[0]
    # contact: y_i = max(q_i, 0) <= epsilon, i.e. q_i <= epsilon
    sq1 = np.sqrt(FLOOR_SIGMA0[0] + FLOOR_STD**2 + FLOOR_V)
    c1 = stats.norm.cdf((FLOOR_EPS - FLOOR_X0[0] - FLOOR_H[0]) / sq1)
    c2 = stats.norm.cdf((FLOOR_EPS - FLOOR_X0[1] - FLOOR_H[1]) / s0[1])
    return p1, p2, c1, c2


def slack_floor_model(p):
    """The floors with floor 2's force acting on no state (C's second column zero): a slack.
    Its row is not zero (floor 1 pushes both states), so a row-wise test would keep it."""
    m = floor_model(p)
    return sj.lcs(A=m.A, B=m.B, C=np.array([[1.0, 0.0], [1.0, 0.0]]), D=m.D, E=m.E, F=m.F, h=m.h)


def test_mode_agreement_leaves_out_only_the_slack():
    """`mode_agreement_acting` is the joint agreement over the channels whose force enters
    the dynamics: here floor 1 alone, whose exact agreement is c1 (the modes of the one step
    do not depend on C); `mode_agreement` keeps both (c1 (1 - c2)). Bounds: 4 standard errors.

    Catches: the acting channels taken from C's rows (floor 2 kept), from F, or inverted (floor
    1 left out); the acting figure counted over all channels; the left-out names swapped.
    """
    _, _, c1, c2 = floor_one_step_truth(-0.09, 0.005)
    plan = floor_plan(-0.09)
    slack = sj.SDLCS(
        slack_floor_model,
        dict(FLOORS.params),
        dict(FLOORS.param_std),
        W=FLOORS.W,
        V=FLOORS.V,
        name="floors_slack_test",
        contact_names=FLOORS.contact_names,
    )
    plan = plan_from_inputs(slack, plan.task, np.zeros((1, 1)))
    np.testing.assert_array_equal(np.asarray(plan.z), [[True, False]])
    n = 100_000
    report = verify(plan, n, seed=5)

    def close(got, p):
        assert abs(got - p) < 4 * np.sqrt(p * (1 - p) / n) + 1e-12, (got, p)

    assert report.mode_channels_left_out == ("floor2",)
    close(report.mode_agreement_acting, c1)
    close(report.mode_agreement, c1 * (1 - c2))
    assert report.to_dict()["mode_channels_left_out"] == ["floor2"]
    # with both forces acting, nothing is left out and the two figures are one count
    both = verify(floor_plan(-0.09), 20_000, seed=5)
    assert both.mode_channels_left_out == () and both.mode_agreement_acting == both.mode_agreement


@pytest.mark.parametrize("b1, replay_violates", [(-0.09, False), (-0.11, True)])
def test_contact_closed_form(b1, replay_violates):
    """One step on the two floors, every reported rate against its exact value (quadrature
    over w; the modes from the Gaussian q): P(violation) and per constraint, the modes'
    agreement with the plan per channel and jointly, the noise-free replay's verdict
    (b1 = -0.11 lies below the floor at -0.1, so even the replay violates), and both
    intervals against independent references. Bounds: 4 binomial standard errors.

    Catches: the contact force dropped from the rollout's C lambda; the contact mode taken
    as y <= 0 instead of y <= epsilon; the channels of mode_agreement_per_channel swapped;
    the terminal step left out of replay_violates; the Wilson interval at another level.
    """
    from helpers import clopper_pearson_reference, wilson_reference

    lo2 = 0.005
    p1, p2, c1, c2 = floor_one_step_truth(b1, lo2)
    plan = floor_plan(b1, lo2)
    # the plan's modes are the nominal replay's: floor 1 in contact (q = -0.02), floor 2 not
    np.testing.assert_array_equal(np.asarray(plan.z), [[True, False]])
    n = 200_000
    report = verify(plan, n, seed=8)

    def close(got, p):
        assert abs(got - p) < 4 * np.sqrt(p * (1 - p) / n) + 1e-12, (got, p)

    joint = 1 - (1 - p1) * (1 - p2)  # independent coordinates
    close(report.probability, joint)
    close(report.per_constraint["x1_N"], p1)
    close(report.per_constraint["x2_N"], p2)
    assert report.per_step[0] == 0.0 and report.per_step[1] == report.probability
    agree1, agree2 = c1, 1 - c2  # plan z = (contact, no contact)
    close(report.mode_agreement_per_channel["floor1"], agree1)
    close(report.mode_agreement_per_channel["floor2"], agree2)
    close(report.mode_agreement, agree1 * agree2)
    assert report.replay_violates is replay_violates
    assert report.lcp_failures == 0 and report.failed_solves == 0
    k = report.violations
    assert report.ci == pytest.approx(clopper_pearson_reference(k, n, 0.95), rel=1e-9)
    assert report.wilson == pytest.approx(wilson_reference(k, n, 0.95), rel=1e-9)


class FailsInContact(sj.lcp.AbstractLCPSolver):
    """The exact (diagonal) solution, reported as failed wherever floor 1 is in contact."""

    def init(self, F):
        return sj.lcp.Diagonal().init(F)

    def compute(self, state, q):
        from sdlcs_jax.lcp._solution import RESULTS, code, results_from_codes

        sol = sj.lcp.Diagonal().compute(state, q)
        codes = jnp.where(q[0] < 0, code(RESULTS.max_steps_reached), code(RESULTS.successful))
        return sj.lcp.Solution(sol.lam, sol.y, results_from_codes(codes), sol.stats)


def test_failed_lcps_are_violations_never_dropped():
    """Two steps on the floors with a solver that fails whenever floor 1 is pushed
    (q_1 < 0, i.e. lambda_1 > 0 since F = I): every count against the samples' own records.
    A failed sample is a violation even where its constraints hold; failed_solves counts the
    failed LCPs (a sample can fail at both steps), lcp_failures the samples.

    Catches: failures left out of the violation count; failed_solves counted per sample;
    failed samples dropped from the sample count.
    """
    plan = floor_plan(-0.07, horizon=2)
    n, seed = 20_000, 9
    solver = FailsInContact()
    report = verify(plan, n, seed=seed, solver=solver)
    rec = trajectories(plan, n, seed=seed, solver=solver)
    failed = rec["lam"][:, :, 0] > 0  # (S, N)
    bad = (rec["x"][:, 2, 0] > -0.07) | (rec["x"][:, 2, 1] < 0.005)
    assert report.samples == n
    assert report.failed_solves == int(failed.sum())
    assert report.lcp_failures == int(failed.any(axis=1).sum())
    assert report.violations == int((bad | failed.any(axis=1)).sum())
    np.testing.assert_array_equal(rec["violated"], bad | failed.any(axis=1))
    # the case that matters is present: failed samples whose constraints hold, and samples
    # that fail at both steps
    assert np.sum(failed.any(axis=1) & ~bad) > 1000
    assert np.sum(failed.all(axis=1)) > 1000
    assert report.failed_solves > report.lcp_failures
    # both constraints are terminal: the terminal-set count is the count, failures included
    assert report.terminal_violations == report.violations


def test_replay_deviation_reported():
    plan = terminal_plan(0.1)
    assert verify(plan, 1000).replay_max_dev < 1e-12
    shifted = plan.replace(x=np.asarray(plan.x) + np.array([0.0, 0.25]))
    report = verify(shifted, 1000)
    assert report.replay_max_dev == pytest.approx(0.25)
    np.testing.assert_allclose(report.replay_dev, [0.0, 0.25], atol=1e-12)


def test_terminal_events_ignore_running_constraints():
    """Catches: events="terminal" counting the running constraints; the same pass's
    `terminal_violations` counting them, or not being the events="terminal" count."""
    means, covs = analytic_moments()
    running = sj.upper(0, means[2, 0], 2, 0.1, "running", "x1_run")  # violated ~half the time
    b = means[N, 0] + np.sqrt(covs[N, 0, 0]) * stats.norm.ppf(0.95)
    task = task_with([running, sj.upper(0, b, 2, 0.1, "terminal", "x1_N")])
    plan = plan_from_inputs(SYSTEM, task, U)
    full = verify(plan, 20_000, seed=1)
    term = verify(plan, 20_000, seed=1, events="terminal")
    assert full.probability > 0.4
    assert abs(term.probability - 0.05) < 4 * np.sqrt(0.05 * 0.95 / 20_000)
    # the terminal-set count of the all-constraints pass is the events="terminal" count
    assert full.terminal_violations == term.violations == term.terminal_violations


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
    """Plans that differ only in their traced arrays (bounds, inputs, Delta) share one
    compile: the second `verify` compiles nothing (`Report.compile_s` is 0.0, documented).
    Catches: the bounds or the plan's inputs in the compile key."""
    verify(terminal_plan(0.1), 1000)
    assert verify(terminal_plan(0.2, delta=0.3), 1000).compile_s == 0.0


def test_equal_plans_from_two_files_share_one_compile(tmp_path):
    """Two loads of one plan file rebuild two `AffineModel` objects of equal value: the second
    `verify` compiles nothing and gives the first's numbers. Catches: the compile cache keyed
    on the model object (every loaded plan recompiles, about 3 s)."""
    path = tmp_path / "p.json"
    sj.save_plan(terminal_plan(0.15), path)
    a, b = sj.load_plan(path), sj.load_plan(path)
    assert a.system.model is not b.system.model
    first, second = verify(a, BLOCK, seed=3), verify(b, BLOCK, seed=3)
    assert second.compile_s == 0.0
    assert second.violations == first.violations
    np.testing.assert_array_equal(second.per_step, first.per_step)


def test_plans_of_different_models_never_share_a_compile(tmp_path):
    """A plan file whose model differs from another's in one entry of A (a constant captured
    by its `AffineModel`, invisible in the jaxpr's text) compiles its own runner and replays
    its own dynamics: the planned x was made with the other A, so its replay leaves it.

    Catches: a model fingerprint of the jaxpr's text or shapes alone, or none in the key (the
    second plan would run on the first's compiled model: compile_s 0, replay on the plan).
    """
    path, edited = tmp_path / "p.json", tmp_path / "edited.json"
    sj.save_plan(terminal_plan(0.12), path)
    data = json.loads(path.read_text())
    data["system"]["matrices"]["A"][1][1] = 0.95  # 0.9 in the model that made the plan
    edited.write_text(json.dumps(data))
    assert verify(sj.load_plan(path), BLOCK).replay_max_dev < 1e-12
    other = verify(sj.load_plan(edited), BLOCK)
    assert other.compile_s > 0.0
    assert other.replay_max_dev > 1e-3


STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"
# One stored contact="lcp" plan per benchmark whose P(violation) is well inside (0, 1): the
# cartpole's and the dual manipulators' MIQPCC plans (0.07 to 0.15); the sliding box's
# MIQPCC plans sit below 0.01, so its nominal lcp plan (0.50) stands in.
CROSS_CHECK_PLANS = {
    "cartpole_softwalls": "cartpole_softwalls_miqpcc_lcp_d0.1.json",
    "sliding_box": "sliding_box_nominal_lcp.json",
    "dual_manipulators": "dual_manipulators_miqpcc_lcp_d0.2.json",
}
CROSS_CHECK_SAMPLES = BLOCK


@pytest.mark.parametrize("name", systems.names())
def test_benchmark_agrees_with_numpy_reference_sample_by_sample(name):
    """The JAX rollouts against a numpy loop (numpy Lemke, one sample and step at a time)
    replaying the verifier's own draws: every state of every sample, and every sample's
    verdict (the constraints evaluated here), on a stored plan with P well inside (0, 1).

    With the same draws a verifier whose P differs by 0.01 must flip 1 % of the samples; all
    1024 agree, which such a verifier does with probability below 0.99^1024 = 3e-5.

    Catches (each on all three systems): the JAX rollout's contact forces 1 % too large in
    C lambda, its state noise w scaled by 0.9, or its terminal-step violations dropped.
    """
    from sdlcs_jax.lcp import numpy_lemke

    plan = sj.load_plan(STORED / CROSS_CHECK_PLANS[name])
    assert plan.settings["contact"] == "lcp"
    n, seed = CROSS_CHECK_SAMPLES, 5
    fast = trajectories(plan, n, seed)
    params, x0, w, v = rollout_draws(plan, n, seed)
    # every sample's matrices from the model (the physics, by design shared), then numpy alone
    mats = jax.jit(jax.vmap(plan.system.matrices))(params).as_dict()  # field -> (S, ...)
    u = np.asarray(plan.u)
    G, b, _, active = plan.task.constraint_arrays()
    ref_x = np.empty_like(fast["x"])
    ref_violated = np.empty(n, dtype=bool)
    for s in range(n):
        A, B, C, g, D, E, F, h = (mats[f][s] for f in ("A", "B", "C", "g", "D", "E", "F", "h"))
        x = ref_x[s]
        x[0] = x0[s]
        for k in range(plan.task.horizon):
            lam, _, status, _ = numpy_lemke(F, D @ x[k] + E @ u[k] + h + v[s, k])
            assert status == "success", (s, k)
            x[k + 1] = A @ x[k] + B @ u[k] + C @ lam + g + w[s, k]
        ref_violated[s] = np.any((x @ G.T > b).T & active)
    np.testing.assert_allclose(fast["x"], ref_x, rtol=0, atol=1e-9)
    assert np.array_equal(fast["violated"], ref_violated)  # (the verifier counts these flags:
    # test_trajectories_are_the_verified_samples)
    p = ref_violated.mean()
    assert 0.05 < p < 0.95, p  # well inside (0, 1): the comparison sees both verdicts


# Per benchmark, a paper-form MIQPCC plan (whose replay leaves the plan and violates) and a
# contact="lcp" one (whose replay follows it and keeps every constraint).
REPLAY_PLANS = {
    "cartpole_softwalls": (
        "cartpole_softwalls_miqpcc_d0.1.json",
        CROSS_CHECK_PLANS["cartpole_softwalls"],
    ),
    "sliding_box": ("sliding_box_nominal.json", "sliding_box_miqpcc_lcp_d0.5.json"),
    "dual_manipulators": (
        "dual_manipulators_miqpcc_d0.3.json",
        CROSS_CHECK_PLANS["dual_manipulators"],
    ),
}


@pytest.mark.parametrize("name", systems.names())
def test_replay_is_the_reference_simulators(name):
    """`verify`'s noise-free replay (its own JAX rollout at the nominal parameters) against
    the numpy reference simulator (`simulate`: numpy Lemke, one step at a time): the
    per-state deviation from the plan to 1e-9 and the replay's verdict, on plans whose
    replays violate and plans whose replays do not.

    Catches: a replay with the parameter spread or any noise left in, a replay from x0 = 0
    or with its terminal step's violations dropped.
    """
    verdicts = []
    for file in REPLAY_PLANS[name]:
        plan = sj.load_plan(STORED / file)
        report = verify(plan, BLOCK)
        ref = sj.simulate(plan.system, plan.task.x0, plan.u)
        dev = np.abs(ref.x - np.asarray(plan.x)).max(axis=0)
        np.testing.assert_allclose(report.replay_dev, dev, rtol=0, atol=1e-9)
        G, b, _, active = plan.task.constraint_arrays()
        assert ref.ok
        verdicts.append(bool(np.any((ref.x @ G.T > b).T & active)))
        assert report.replay_violates is verdicts[-1]
    assert verdicts == [True, False]


def test_numpy_verifier_matches_closed_form():
    """`verify_numpy` (its own random numbers, the speed baseline) on the contact-free plan of
    known P = 0.1: |p-hat - 0.1| < 4 sigma at 2000 samples.

    Catches: verify_numpy drawing x0 without Sigma0, or skipping the terminal step.
    """
    from sdlcs_jax._reference import verify_numpy

    ref = verify_numpy(terminal_plan(0.1), 2000, seed=0)
    assert ref["lcp_failures"] == 0 and ref["samples"] == 2000
    assert abs(ref["violations"] / 2000 - 0.1) < 4 * np.sqrt(0.1 * 0.9 / 2000)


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
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", err)  # rich's colours and cursor codes
    assert "verify linear_test" in text and text.endswith("\n")  # the bar keeps its line
    assert "3,000/3,000" in text.rstrip("\n").rsplit("\r", 1)[-1]  # and ends complete
    verify(plan, 3000, seed=0, progress=False)
    check(plan, delta=0.2, max_samples=4096, progress=False)
    assert capsys.readouterr().err == ""
    # the default is off when stderr is not a terminal (as under pytest)
    verify(plan, 3000, seed=0)
    assert capsys.readouterr().err == ""


def test_chunks_in_flight_do_not_change_the_counts():
    from sdlcs_jax._runner import Runner as _Runner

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

    from sdlcs_jax import NO_DELTA, planned_delta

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
