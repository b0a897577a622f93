"""Feedback policies: gains in the plan and its file, the policy in the verifier (saturation
counted), the closed-loop covariance and the TV-LQR gains, against exact Gaussian answers."""

import json
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy import stats

import sdlcs_jax as sj
from sdlcs_jax._covariance import propagate_covariance_along_modes
from sdlcs_jax._errors import PlanFileError
from sdlcs_jax._feedback import (
    closed_loop_covariance,
    force_variances,
    lqr_gains,
    mode_dynamics,
    with_gains,
)
from sdlcs_jax._plan import plan_from_inputs
from sdlcs_jax._verify import trajectories, verify

STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"
DT, N = 0.1, 6


def linear_model(p):
    """Contact-free (q = 10 > 0: lambda = 0 always), no uncertain parameter: a linear
    Gaussian system, whose closed loop the propagation gives exactly."""
    return sj.lcs(
        A=[[1.0, DT], [0.0, 0.95]],
        B=[[0.0], [DT]],
        C=[[0.0], [0.0]],
        D=[[0.0, 0.0]],
        E=[[0.0]],
        F=[[1.0]],
        h=[10.0],
    )


SYSTEM = sj.SDLCS(linear_model, {}, {}, W=np.diag([1e-4, 4e-4]), name="linear_feedback")
U = np.array([[0.5], [0.5], [0.0], [-0.5], [0.2], [0.0]])


SIGMA0 = np.diag([1e-2, 2e-3])


def task_with(constraints=(), *, u_min=None, u_max=None):
    return sj.Task(
        horizon=N,
        dt=DT,
        x0=[0.2, 0.0],
        Sigma0=SIGMA0,
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        u_min=u_min,
        u_max=u_max,
        constraints=list(constraints),
        epsilon=0.01,
        big_m=100.0,
        lambda_u=[1.0],
        delta=0.2,
    )


def gains():
    """Strong TV-LQR gains of the linear system (no contact: z all False)."""
    task = task_with()
    return lqr_gains(SYSTEM, task, z=np.zeros((N, 1), bool), Q=np.diag([50.0, 1.0]), R=[[0.1]])


def test_closed_loop_covariance_equals_sampled():
    """The propagated closed-loop covariance against 20k sampled policy rollouts.

    Bound: each sample variance within 5 of its standard errors sqrt(2/S) var (Gaussian), each
    covariance entry within 5 sqrt((s_ii s_jj + s_ij^2)/S); the mean is the plan's x-bar.
    Catches: the propagation with A instead of A + B K, a sign error in K (x - x-bar) in the
    rollout, the rollout ignoring the gains.
    """
    K = gains()
    plan = with_gains(plan_from_inputs(SYSTEM, task_with(), U), K)
    S = 20_000
    X = trajectories(plan, S, seed=1)["x"]  # (S, N+1, nx)
    Sx = closed_loop_covariance(SYSTEM, plan.task, plan.z, K).Sigma_x
    open_loop = propagate_covariance_along_modes(SYSTEM, plan.task, plan.z)
    # the gains matter: the closed loop is much narrower than the open loop at the end
    assert Sx[N, 0, 0] < 0.3 * open_loop[N, 0, 0]
    for k in range(N + 1):
        emp = np.cov(X[:, k].T)
        d = np.diag(Sx[k])
        se = np.sqrt((np.outer(d, d) + Sx[k] ** 2) / S)
        assert np.all(np.abs(emp - Sx[k]) <= 5 * se), (k, emp, Sx[k])
        se_mean = np.sqrt(d / S)
        assert np.all(np.abs(X[:, k].mean(0) - np.asarray(plan.x)[k]) <= 5 * se_mean)


def test_verified_probability_equals_gaussian_answer():
    """x1_N <= b with b at the closed-loop 90 % quantile: P = 0.1 exactly (Gaussian, no
    saturation, no contact); the verified estimate within 4 standard errors of 0.1.
    Catches: the policy's input not applied (open-loop spread: P ~ 0.3), and the gains of
    the wrong step (K_{k+1} at step k)."""
    K = gains()
    base = plan_from_inputs(SYSTEM, task_with(), U)
    Sx = closed_loop_covariance(SYSTEM, base.task, base.z, K).Sigma_x
    b = float(np.asarray(base.x)[N, 0] + np.sqrt(Sx[N, 0, 0]) * stats.norm.isf(0.1))
    task = task_with([sj.upper(0, b, 2, 0.1, "terminal", "x1_N")])
    plan = with_gains(plan_from_inputs(SYSTEM, task, U), K)
    rep = verify(plan, 60_000, seed=2)
    assert abs(rep.probability - 0.1) < 4 * np.sqrt(0.09 / rep.samples)
    assert rep.ci[0] <= 0.1 <= rep.ci[1]
    np.testing.assert_array_equal(rep.saturation, np.zeros((N, 1)))  # unbounded inputs
    # open-loop, the same b is violated far more often (exact: the open-loop spread)
    S_open = propagate_covariance_along_modes(SYSTEM, task, plan.z)
    assert stats.norm.sf((b - np.asarray(plan.x)[N, 0]) / np.sqrt(S_open[N, 0, 0])) > 0.25


def test_saturation_is_applied_and_counted():
    """A gain at step 0 alone, inputs bounded to [-1, 1]: u_0 = clip(0.5 + k (x0_1 - 0.2)),
    so x_1 = A x_0 + B clip(.) per sample (exactly) and the saturation rate at step 0 is the
    Gaussian P(|0.5 + k d| > 1), 0 at every later step.
    Catches: no clip, the clip at the wrong bound, saturation counted at the wrong step or
    not restricted to the clipped samples."""
    task = task_with(u_min=[-1.0], u_max=[1.0])
    K = np.zeros((N, 1, 2))
    K[0, 0, 0] = 8.0
    plan = with_gains(plan_from_inputs(SYSTEM, task, U), K)
    X = trajectories(plan, 5_000, seed=3)["x"]
    u0 = np.clip(0.5 + 8.0 * (X[:, 0, 0] - 0.2), -1.0, 1.0)
    A = np.array([[1.0, DT], [0.0, 0.95]])
    B = np.array([0.0, DT])
    w_free = X[:, 1] - (X[:, 0] @ A.T + np.outer(u0, B))  # what is left is the noise w_0
    assert np.abs(w_free.mean(0)).max() < 5 * np.sqrt(4e-4 / 5_000)
    np.testing.assert_allclose(np.std(w_free, axis=0), [1e-2, 2e-2], rtol=0.05)
    # exactly the clipped ones among the same 5,000 samples (not a whole number of blocks:
    # the lanes past the last sample are not counted)
    raw0 = 0.5 + 8.0 * (X[:, 0, 0] - 0.2)
    exact = verify(plan, 5_000, seed=3).saturation * 5_000
    assert exact[0, 0] == np.count_nonzero(np.abs(raw0) > 1.0) > 0
    rep = verify(plan, 50_000, seed=3)
    sd = np.sqrt(1e-2) * 8.0
    p = stats.norm.sf(0.5 / sd) + stats.norm.cdf(-1.5 / sd)
    assert abs(rep.saturation[0, 0] - p) < 4 * np.sqrt(p * (1 - p) / rep.samples)
    np.testing.assert_array_equal(rep.saturation[1:], 0.0)
    assert json.loads(json.dumps(rep.to_dict()))["saturation"][0][0] == rep.saturation[0, 0]


def test_nan_input_fails_the_sample_and_is_no_saturation():
    """A model that is NaN at its sampled parameters (A_00 = sqrt(a), a ~ N(1, 1): about
    16 % of the samples have a < 0) makes those samples' states NaN from step 1, and their
    policy inputs NaN from then on. Those samples fail (their LCPs get a NaN q: exactly the
    NaN samples are lcp_failures and violations, no constraint needed, at steps 1..5) and are
    not counted as saturated: the saturation count is exactly the finite clipped inputs of the
    same samples.
    Catches: a NaN input counted as clipped (NaN != NaN: steps 2..5 would read ~16 %
    saturated and step 1 too many), a NaN sample not failed (0 failures, 0 violations)."""

    def nan_model(p):  # linear_model with A_00 = sqrt(a) (1 at the nominal a)
        lcs = linear_model(p)
        return eqx.tree_at(lambda m: m.A, lcs, lcs.A.at[0, 0].set(jnp.sqrt(p["a"])))

    system = sj.SDLCS(nan_model, {"a": 1.0}, {"a": 1.0}, W=np.diag([1e-4, 4e-4]), name="nan")
    K = np.zeros((N, 1, 2))
    K[1, 0, 0] = 8.0
    plan = with_gains(plan_from_inputs(system, task_with(u_min=[-1.0], u_max=[1.0]), U), K)
    S = 5_000
    X = trajectories(plan, S, seed=4)["x"]
    nan = np.isnan(X[:, 1, 0])
    assert np.all(np.isnan(X[nan, -1])) and not np.any(np.isnan(X[~nan]))
    assert 0.13 * S < nan.sum() < 0.19 * S  # P(a < 0) = 0.159
    raw1 = U[1, 0] + 8.0 * (X[~nan, 1, 0] - np.asarray(plan.x)[1, 0])
    rep = verify(plan, S, seed=4)
    assert rep.lcp_failures == rep.violations == nan.sum()
    assert rep.failed_solves == 5 * nan.sum()  # steps 1..5 of each NaN sample
    saturated = np.rint(rep.saturation * S).astype(int)
    assert saturated[1, 0] == np.count_nonzero(np.abs(raw1) > 1.0) > 0
    np.testing.assert_array_equal(saturated[[0, 2, 3, 4, 5]], 0)


def test_zero_gains_reproduce_open_loop_bit_for_bit(tmp_path):
    """K = 0 is the open-loop plan: the same file bytes (sdlcs-plan/1), the same counts,
    the same report summary without a saturation entry (the stored plans' golden counts:
    tests/test_check.py). Catches: the gains always in the sample key, a /2 file for zero
    gains, a saturation entry in an open-loop report."""
    stored = STORED / "sliding_box_miqpcc_d0.1.json"
    loaded = sj.load_plan(stored)
    sj.save_plan(with_gains(loaded, np.zeros((20, 1, 2))), tmp_path / "zero.json")
    assert (tmp_path / "zero.json").read_bytes() == stored.read_bytes()
    task = task_with([sj.upper(0, 0.3, 2, 0.1, "terminal", "x1_N")], u_min=[-1], u_max=[1])
    plan = plan_from_inputs(SYSTEM, task, U)
    zero = with_gains(plan, np.zeros((N, 1, 2)))
    assert not zero.has_feedback and not plan.has_feedback
    a, b = verify(plan, 5_000, seed=4), verify(zero, 5_000, seed=4)
    timing = ("wall_s", "compile_s", "rollouts_per_s")
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        for t in timing:
            d.pop(t)
    assert da == db and "saturation" not in da and a.saturation is None


def test_gains_in_the_plan_file(tmp_path):
    """Non-zero gains: written as sdlcs-plan/2 with arrays.K, read back exactly, re-saved
    byte-identically; strict validation names the field."""
    K = gains()
    plan = with_gains(plan_from_inputs(SYSTEM, task_with(), U), K)
    f = tmp_path / "fb.json"
    sj.save_plan(plan, f)
    data = json.loads(f.read_text())
    assert data["format"] == "sdlcs-plan/2" and list(data)[0] == "format"
    back = sj.load_plan(f)
    np.testing.assert_array_equal(np.asarray(back.K), K)
    sj.save_plan(back, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == f.read_bytes()

    def fails(mutate, match):
        d = json.loads(f.read_text())
        mutate(d)
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(d).replace('"NAN"', "NaN"))
        with pytest.raises(PlanFileError, match=match):
            sj.load_plan(bad)

    fails(lambda d: d["arrays"].update(K=d["arrays"]["K"][:-1]), r"arrays\.K: expected shape")
    fails(
        lambda d: d["arrays"]["K"][2][0].__setitem__(1, "NAN"),
        r"arrays\.K\[2\]\[0\]\[1\]: expected a finite",
    )
    fails(
        lambda d: d["arrays"]["K"][0][0].__setitem__(0, "x"),
        r"arrays\.K\[0\]\[0\]\[0\]: expected a number",
    )
    fails(lambda d: d.update(format="sdlcs-plan/1"), r"arrays: unknown field\(s\) K")
    fails(lambda d: d.update(format="sdlcs-plan/3"), r"format: unsupported format")
    # a /2 file without K is an open-loop plan
    d = json.loads(f.read_text())
    del d["arrays"]["K"]
    (tmp_path / "nok.json").write_text(json.dumps(d))
    assert not sj.load_plan(tmp_path / "nok.json").has_feedback
    with pytest.raises(ValueError, match=r"Plan\.K: expected shape"):
        with_gains(plan, np.zeros((N, 2, 1)))
    with pytest.raises(ValueError, match=r"Plan\.K: entries must be finite"):
        with_gains(plan, np.full((N, 1, 2), np.inf))


def test_version_1_files_read_as_open_loop():
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_lcp_d0.02.json")
    assert not plan.has_feedback
    np.testing.assert_array_equal(np.asarray(plan.K), np.zeros((20, 1, 4)))


def test_zero_gain_closed_loop_is_the_modes_propagation():
    """With K = 0 the closed-loop covariance is `propagate_covariance_along_modes` on a plan
    with contact (its contact response term), to rounding.
    Catches: the contact response (C F_aa^-1 D) or its noise term left out."""
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_lcp_d0.02.json")
    assert np.asarray(plan.z).any()
    K0 = np.zeros((20, 1, 4))
    got = closed_loop_covariance(plan.system, plan.task, plan.z, K0)
    want = propagate_covariance_along_modes(plan.system, plan.task, plan.z)
    np.testing.assert_allclose(got.Sigma_x, want, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(got.Sigma_u, 0.0)


def test_lqr_gains_tend_to_the_riccati_solution():
    """On a long horizon of a time-invariant system the first gain is the infinite-horizon
    LQR gain from scipy's DARE (an independent solver).
    Catches: a transposed B' P A, P updated with the open-loop A, a wrong sign of K."""
    task = sj.Task(
        horizon=150,
        dt=DT,
        x0=[0.0, 0.0],
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        constraints=[],
        epsilon=0.01,
        big_m=100.0,
        lambda_u=[1.0],
        delta=0.2,
    )
    Q, R = np.diag([3.0, 0.5]), np.array([[0.2]])
    K = lqr_gains(SYSTEM, task, z=np.zeros((150, 1), bool), Q=Q, R=R)
    A = np.array([[1.0, DT], [0.0, 0.95]])
    B = np.array([[0.0], [DT]])
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_inf = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K[0], K_inf, rtol=1e-8)
    with pytest.raises(ValueError, match="R: expected a positive definite"):
        lqr_gains(SYSTEM, task, z=np.zeros((150, 1), bool), R=[[0.0]])


def test_uncontrollable_modes_are_reported():
    """The dual manipulators out of contact: the arms cannot move the box (box position and
    velocity: 2 uncontrollable dimensions at every step); the gains stay finite."""
    plan = sj.load_plan(STORED / "dual_manipulators_miqpcc_lcp_d0.2.json")
    free = np.zeros_like(np.asarray(plan.z))
    dyn = mode_dynamics(plan.system, plan.task, free)
    assert dyn.uncontrollable == [(k, 2) for k in range(20)]
    K = lqr_gains(plan.system, plan.task, z=free)
    assert np.all(np.isfinite(K))
    np.testing.assert_allclose(K[:, :, :2], 0.0, atol=1e-12)  # nothing to do with the box


@pytest.fixture(scope="module")
def planned_policy():
    from sdlcs_jax.paper._tables import LCP_VARIANT_TASK
    from sdlcs_jax.planners import plan_miqpcc

    name = "cartpole_softwalls"
    system, task = sj.systems.get(name, 0.5, **LCP_VARIANT_TASK[name])
    return plan_miqpcc(system, task, contact="lcp", feedback="lqr", time_limit=20)


def test_planned_with_feedback_is_its_own_fixed_point(planned_policy):
    """feedback="lqr": the stored gains are the LQR gains of the plan's modes, its Sigma_x
    the closed-loop covariance of those gains and modes, and the inputs keep the back-off
    Phi^-1(1 - r) sd(u) from both bounds.
    Catches: gains of the previous modes, the open-loop Sigma_x stored, the input back-off
    not applied (the plan's u reaches the bound of 6 at some step without it)."""
    from scipy.stats import norm

    plan = planned_policy
    s = plan.settings
    assert plan.has_feedback and s["feedback"] == "lqr"
    assert s["feedback_stopped"] == "modes repeated" and 1 <= s["feedback_iterations"] <= 5
    np.testing.assert_allclose(plan.K, lqr_gains(plan.system, plan.task, plan), rtol=1e-12)
    cl = closed_loop_covariance(plan.system, plan.task, plan.z, plan.K)
    np.testing.assert_allclose(plan.Sigma_x, cl.Sigma_x, rtol=1e-9, atol=1e-15)
    sd_u = np.sqrt(cl.Sigma_u[:, 0, 0])
    r = s["feedback_input_risk"]
    assert r == pytest.approx(0.5 / (2 * 20 * 1))
    margin = 6.0 - np.abs(np.asarray(plan.u)[:, 0])
    assert np.all(margin >= norm.isf(r) * sd_u - 1e-6)
    assert np.any(sd_u > 1e-3)  # the back-off is not vacuous


def test_planned_policy_file_and_verification(planned_policy, tmp_path):
    """The planned policy saves as sdlcs-plan/2, loads back with its gains, and verifies
    with the saturation its input chance constraints allow (union bound: P(any) <= Delta)."""
    f = tmp_path / "policy.json"
    sj.save_plan(planned_policy, f)
    assert json.loads(f.read_text())["format"] == "sdlcs-plan/2"
    back = sj.load_plan(f)
    np.testing.assert_array_equal(np.asarray(back.K), np.asarray(planned_policy.K))
    rep = verify(back, 20_000, seed=5)
    assert rep.ci[1] <= 0.5 and rep.saturation is not None
    assert rep.saturation.sum() <= 0.5  # the union bound of the input chance constraints


def test_feedback_option_is_validated():
    from sdlcs_jax.planners import MIQPCC, make_plan

    with pytest.raises(ValueError, match="feedback: expected one of"):
        MIQPCC(feedback="pid")
    with pytest.raises(ValueError, match="feedback_iterations: expected a positive integer"):
        MIQPCC(feedback="lqr", feedback_iterations=0)
    system, task = sj.systems.get("sliding_box", 0.1)
    with pytest.raises(ValueError, match="feedback: only the miqpcc"):
        make_plan(system, task, "nominal", feedback="lqr")


def test_cli_plans_a_policy(planned_policy, tmp_path):
    """`sdlcs plan --feedback lqr` writes the same policy as `plan_miqpcc(feedback="lqr")`
    (format sdlcs-plan/2, the same gains and inputs)."""
    from sdlcs_jax._cli import main

    out = tmp_path / "cli.json"
    args = ["plan", "cartpole_softwalls", "--delta", "0.5", "--contact", "lcp"]
    args += ["--u-bound", "6", "--feedback", "lqr", "--time-limit", "20", "--quiet"]
    assert main(args + ["-o", str(out)]) == 0
    assert json.loads(out.read_text())["format"] == "sdlcs-plan/2"
    plan = sj.load_plan(out)
    assert plan.settings["feedback"] == "lqr"
    np.testing.assert_allclose(np.asarray(plan.u), np.asarray(planned_policy.u), atol=1e-6)
    np.testing.assert_allclose(np.asarray(plan.K), np.asarray(planned_policy.K), rtol=1e-9)


def test_simulate_policy_is_the_verifiers_replay():
    """The numpy reference rollout of a policy (`simulate_policy`) against the verifier's own
    noise-free replay (JAX) of the same policy plan, on a contact plan where the policy moves
    the state: equal deviations from the plan; with K = 0 it is `simulate` of the inputs, bit
    for bit. Catches: the policy not applied (or applied at x_{k+1}), the clip dropped, the
    inputs of the open-loop route changed."""
    stored = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_lcp_d0.02.json")
    policy = with_gains(stored, lqr_gains(stored.system, stored.task, stored))
    ref = sj.simulate_policy(policy)
    report = verify(policy, 1024, seed=0, progress=False)
    dev = np.max(np.abs(ref.x - np.asarray(policy.x)), axis=0)
    np.testing.assert_allclose(dev, report.replay_dev, rtol=1e-9, atol=1e-12)
    # away from the plan's start the policy acts: a start off x-bar gives another rollout
    # than the open-loop inputs from that start
    x0 = np.asarray(stored.task.x0) + 0.05
    moved = sj.simulate_policy(policy, x0=x0)
    open_loop = sj.simulate(stored.system, x0, stored.u, epsilon=stored.task.epsilon)
    assert np.max(np.abs(moved.x - open_loop.x)) > 1e-3
    zero = sj.simulate_policy(policy, x0=x0, K=np.zeros_like(np.asarray(policy.K)))
    assert zero.x.tobytes() == open_loop.x.tobytes()
    assert zero.lam.tobytes() == open_loop.lam.tobytes()


def test_cli_verify_table_shows_saturation(tmp_path, capsys):
    """`sdlcs verify` gives a feedback plan a "saturated" cell: its worst saturation rate,
    the step and the input, as `Report.saturation` has them for the same samples; an
    open-loop plan beside it shows "-", and a table of open-loop plans alone has no such
    column (and no note). Catches: the column on open-loop tables, the rate of another step
    or the mean over steps, the step index misread (the only clipping is at step 2)."""
    from sdlcs_jax._cli import main

    task = task_with(u_min=[-1.0], u_max=[1.0])
    K = np.zeros((N, 1, 2))
    K[2, 0, 0] = 8.0  # U[2] = 0: u_2 = clip(8 (x_2,1 - xbar_2,1)) saturates in ~ 1/4
    open_loop = plan_from_inputs(SYSTEM, task, U)
    sj.save_plan(open_loop, tmp_path / "open.json")
    sj.save_plan(with_gains(open_loop, K), tmp_path / "policy.json")
    argv = ["--samples", "3000", "--seed", "7", "--quiet"]
    main(["verify", str(tmp_path / "open.json"), str(tmp_path / "policy.json"), *argv])
    out = capsys.readouterr().out
    rows = {line.split()[0]: line for line in out.splitlines() if line.split()}
    assert rows["plan"].split()[-1] == "saturated"
    assert rows["open"].split()[-1] == "-"
    sat = verify(sj.load_plan(tmp_path / "policy.json"), 3000, seed=7).saturation
    assert np.count_nonzero(sat) == 1 and 0.05 < sat[2, 0] < 0.5
    assert rows["policy"].split()[-3:] == [f"{sat[2, 0]:.4f}", "k=2", SYSTEM.input_names[0]]
    assert "saturated: for a feedback policy" in out
    main(["verify", str(tmp_path / "open.json"), *argv])
    alone = capsys.readouterr().out
    assert "saturated" not in alone and alone.splitlines()[0].split()[-1] == "rollouts/s"


DUAL_STEPS = (17, 18)  # the right arm pushes the box, sliding (lambda-bar 1.1-1.8, lambda_u 5)


def test_closed_loop_spread_at_the_planned_forces_matches_the_samples():
    """The dual manipulators' stored lcp plan (Delta 0.2) with its LQR gains: where the arm
    pushes the box (steps 16-18) the box's velocity spread comes from the contact's
    uncertain compliance, F's 1/k times the force. At the plan's own forces
    (`forces=plan.lam`) the model's box-velocity std equals the sampled one within 4
    standard errors (std / sqrt(2 S)) at those steps, and the terminal box position std
    within +-15 %; the paper's worst case lambda_u = 5 over-predicts it 2x.
    Catches: the forces ignored (lambda_u: 0.064 against 0.041 at step 17), the parametric
    F term dropped (0.039), the forces of the wrong step (k+1)."""
    plan = sj.load_plan(STORED / "dual_manipulators_miqpcc_lcp_d0.2.json")
    s, t = plan.system, plan.task
    K = lqr_gains(s, t, plan)
    S = 10_240  # ten blocks
    X = trajectories(with_gains(plan, K), S, seed=11)["x"]
    at_plan = closed_loop_covariance(s, t, plan.z, K, forces=np.asarray(plan.lam)).Sigma_x
    worst = closed_loop_covariance(s, t, plan.z, K).Sigma_x
    for k in DUAL_STEPS:
        emp = X[:, k, 1].std()
        assert abs(np.sqrt(at_plan[k, 1, 1]) - emp) < 4 * emp / np.sqrt(2 * S), k
        assert np.sqrt(worst[k, 1, 1]) > 1.3 * emp
    emp_N = X[:, -1, 0].std()
    assert 0.85 < np.sqrt(at_plan[-1, 0, 0]) / emp_N < 1.15
    assert np.sqrt(worst[-1, 0, 0]) / emp_N > 2.0


def test_forces_lambda_u_is_the_default_and_forces_are_validated():
    """forces = lambda_u at every step gives the default (the paper's worst case, equal where
    the sensitivities share a sign, as here); zero forces leave W alone; bad forces name
    the argument. Catches: the default moved off lambda_u, the forces' C part dropped."""
    plan = sj.load_plan(STORED / "dual_manipulators_miqpcc_lcp_d0.2.json")
    s, t = plan.system, plan.task
    K = lqr_gains(s, t, plan)
    lam_u = np.broadcast_to(np.asarray(t.lambda_u), (t.horizon, s.nc))
    a = closed_loop_covariance(s, t, plan.z, K).Sigma_x
    b = closed_loop_covariance(s, t, plan.z, K, forces=lam_u).Sigma_x
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-20)
    c_var, f_var = force_variances(s, lam_u)
    np.testing.assert_allclose(f_var[0], [2.5e-7, 2.5e-7, 0, 0, 0], rtol=1e-12)  # (1e-4 * 5)^2
    assert not np.any(c_var)  # C carries no uncertain parameter here
    for bad in (lam_u[:-1], -lam_u, np.full_like(lam_u, np.nan)):
        with pytest.raises(ValueError, match="forces: expected finite non-negative"):
            closed_loop_covariance(s, t, plan.z, K, forces=bad)
    with pytest.raises(ValueError, match="feedback_forces"):
        from sdlcs_jax.planners import MIQPCC

        MIQPCC(feedback="lqr", feedback_forces="mean")
