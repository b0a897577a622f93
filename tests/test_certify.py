"""Risk allocation as data, certified plans and their certificates (issue 14).

The exact reference: a double integrator whose one contact channel never closes (y = 10,
lambda = 0) under Gaussian noise, with two terminal rows on the position. Its state is exactly
Gaussian with the covariance propagated below in numpy, so the joint violation probability of
any plan is a sum of two normal tails (the rows exclude each other).
"""

from __future__ import annotations

import dataclasses
import json

import equinox as eqx
import numpy as np
import pytest
from scipy.stats import norm

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax._certify import recheck
from sdlcs_jax.planners.miqp import coefficients

N, DELTA, LO, HI = 6, 0.1, 0.3, 1.0
W = np.diag([1e-4, 4e-4])
SIGMA0 = np.diag([1e-4, 1e-4])


def _model(p):
    A, B, C, g = sj.euler(
        np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.zeros((2, 1)), 0.1
    )
    h = sj._lcs.jnp.stack([p["h"]])
    return sj.lcs(A, B, C, np.zeros((1, 2)), np.zeros((1, 1)), np.ones((1, 1)), h, g)


SYSTEM = sj.SDLCS(_model, {"h": 10.0}, {}, W=W, V=[[0.0]], name="far_double_integrator")
TASK = sj.Task(
    horizon=N,
    dt=0.1,
    x0=[0.0, 0.0],
    Sigma0=SIGMA0,
    Q=np.zeros((2, 2)),
    R=[[1.0]],
    constraints=[
        sj.lower(0, LO, 2, DELTA / 4, "terminal", "pos_N_lower"),
        sj.upper(0, HI, 2, DELTA / 4, "terminal", "pos_N_upper"),
    ],
    epsilon=0.01,
    big_m=100.0,
    lambda_u=[1.0],
    delta=DELTA,
)
SETTINGS = dict(
    contact="lcp",
    time_limit=20.0,
    calibration_samples=20_000,
    certificate_samples=50_000,
    calibration_seed=11,
    certificate_seed=977,
    warm_start=False,  # no clock-cut first solve: the loop is then deterministic
)


def exact_probability(plan) -> float:
    """P(pos_N < LO or pos_N > HI): the position's exact Gaussian law (numpy covariance)."""
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    S = SIGMA0
    for _ in range(N):
        S = A @ S @ A.T + W
    m, s = float(plan.x[N, 0]), float(np.sqrt(S[0, 0]))
    return float(norm.cdf((LO - m) / s) + norm.sf((HI - m) / s))


@pytest.fixture(scope="module")
def result():
    return sj.certify(SYSTEM, TASK, **SETTINGS)


def test_certified_plan_uses_its_budget_and_costs_less(result):
    """The exact P of the certified plan sits just below Delta (the uniform plan's is Delta/4)
    and its cost is below the uniform plan's; the certificate covers the exact P.
    Mutants caught: back-offs not applied (P stays 0.025), no scale search, a certificate that
    passes above Delta, a cost comparison that keeps the dearer plan."""
    assert result.certified and result.plan.certificate == result.certificate
    p_uniform, p = exact_probability(result.uniform), exact_probability(result.plan)
    assert p_uniform == pytest.approx(DELTA / 4, rel=1e-6)
    assert 0.8 * DELTA <= p <= DELTA
    assert result.plan.objective < result.uniform.objective * 0.95
    lo, hi = result.certificate.interval
    assert hi <= DELTA and lo <= p <= hi
    assert result.plan.risk_allocation is not None
    assert result.plan.risk_allocation.backoffs is not None


def test_certificate_seed_is_disjoint_and_checked(result):
    c = result.certificate
    assert c.seed == SETTINGS["certificate_seed"]
    assert c.seed not in c.calibration_seeds
    assert list(c.calibration_seeds) == [h.seed for h in result.history]
    with pytest.raises(ValueError, match="certificate_seed"):
        sj.certify(SYSTEM, TASK, **{**SETTINGS, "certificate_seed": 12})
    with pytest.raises(ValueError, match="certificate.seed"):
        dataclasses.replace(c, seed=c.calibration_seeds[0]).check(DELTA)


def test_race_is_refused_before_any_work():
    """`certify(race=...)` is a clear ValueError at once: its re-plans start from a Plan
    (warm_start), which `MIQPSettings` refuses with a race. Catches: the refusal coming
    only after the first calibration (found in review: an uncaught ValueError from the
    second MIQP), or race silently dropped."""
    with pytest.raises(ValueError, match="race: certify's re-plans"):
        sj.certify(SYSTEM, TASK, **SETTINGS, race=("erm", "nominal"))


def test_same_seeds_same_plan(result):
    again = sj.certify(SYSTEM, TASK, **SETTINGS)
    np.testing.assert_array_equal(np.asarray(again.plan.u), np.asarray(result.plan.u))
    assert again.certificate == result.certificate
    assert again.plan.risk_allocation == result.plan.risk_allocation


def test_certificate_round_trip_tamper_and_recheck(result, tmp_path):
    path = tmp_path / "certified.json"
    sj.save_plan(result.plan, path)
    data = json.loads(path.read_text())
    assert data["format"] == "sdlcs-plan/2"
    loaded = sj.load_plan(path)
    assert loaded.certificate == result.certificate
    assert loaded.risk_allocation == result.plan.risk_allocation
    same, _ = recheck(loaded)
    assert same
    # a tampered count: the stored interval no longer matches -> the file is rejected
    bad = json.loads(path.read_text())
    bad["certificate"]["violations"] -= 100
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(sj.PlanFileError, match="certificate.interval"):
        sj.load_plan(tmp_path / "bad.json")
    # a consistent forgery (count, interval and verdict edited together) loads, but the
    # re-check of its own samples finds the difference
    c = result.certificate
    k = c.violations - 100
    forged = dataclasses.replace(
        c, violations=k, interval=sj.clopper_pearson(k, c.samples, c.confidence)
    )
    same, message = recheck(result.plan.replace(certificate=forged))
    assert not same and "MISMATCH" in message
    # a PASS above Delta is rejected
    bad = json.loads(path.read_text())
    bad["certificate"]["delta"] = 0.05
    (tmp_path / "bad2.json").write_text(json.dumps(bad))
    with pytest.raises(sj.PlanFileError, match="certificate.delta"):
        sj.load_plan(tmp_path / "bad2.json")


@pytest.mark.parametrize(
    ("name", "contact"),
    [("cartpole_softwalls", "lcp"), ("sliding_box", "paper")],
)
def test_uniform_allocation_builds_the_same_constants(name, contact):
    """The explicit uniform allocation gives the default problem, bit for bit."""
    system, task = systems.get(name, 0.1)
    default = coefficients(system, task, contact=contact)
    given = coefficients(
        system, task, contact=contact, allocation=sj.RiskAllocation.uniform(task, system.nc)
    )
    for f in dataclasses.fields(default):
        a, b = getattr(default, f.name), getattr(given, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f.name


def test_allocation_sets_each_constraint():
    """Per-(row, step) risks and back-offs reach the constants (numpy reference), per-(k, i)
    complementarity risks reach the no-contact band. Mutant caught: an allocation ignored
    or read with rows and steps swapped."""
    system, task = systems.get("sliding_box", 0.1)
    G, b, risk, active = task.constraint_arrays()
    u = sj.RiskAllocation.uniform(task, system.nc)
    state = u.state * 0.9
    state[0, 5] *= 0.3
    comp = u.comp * 0.9
    comp[3, 1] *= 0.3
    coef = coefficients(system, task, contact="lcp", allocation=sj.RiskAllocation(state, comp))
    expected = b[:, None] - norm.isf(np.where(active, state, 0.5)) * coef.kappa
    np.testing.assert_allclose(coef.state_rhs[active], expected[active], rtol=1e-14)
    np.testing.assert_allclose(
        coef.free_lo, task.epsilon + norm.isf(comp) * coef.psi, rtol=1e-14, atol=0
    )
    backoffs = np.where(active, 0.01, 0.0)
    coef = coefficients(system, task, allocation=u.with_backoffs(backoffs))
    rhs = np.broadcast_to(b[:, None], active.shape)
    np.testing.assert_array_equal(coef.state_rhs[active], rhs[active] - 0.01)


def test_allocation_validation_names_the_field():
    system, task = systems.get("sliding_box", 0.1)
    u = sj.RiskAllocation.uniform(task, system.nc)
    with pytest.raises(ValueError, match=r"a\.state: expected shape"):
        sj.RiskAllocation(u.state[:, :-1], u.comp).check(task, system.nc, "a")
    with pytest.raises(ValueError, match=r"a: the risks sum to"):
        sj.RiskAllocation(u.state * 1.5, u.comp).check(task, system.nc, "a")
    with pytest.raises(ValueError, match=r"a\.state\[0\]\[3\]: expected a risk"):
        s = u.state.copy()
        s[0, 3] = 0.0
        sj.RiskAllocation(s, u.comp).check(task, system.nc, "a")
    with pytest.raises(ValueError, match=r"a\.state\[1\]\[0\]: row 'x1_N_lower' does not apply"):
        s = u.state * 0.5
        s[1, 0] = 1e-3
        sj.RiskAllocation(s, u.comp * 0.5).check(task, system.nc, "a")
    with pytest.raises(ValueError, match=r"a\.comp\[0\]\[0\]"):
        c = u.comp.copy()
        c[0, 0] = 0.7
        sj.RiskAllocation(u.state, c).check(task, system.nc, "a")


def test_plan_file_allocation_validated(result, tmp_path):
    path = tmp_path / "p.json"
    sj.save_plan(result.plan, path)
    data = json.loads(path.read_text())
    data["risk_allocation"]["state"][0] = data["risk_allocation"]["state"][0][:-1]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(sj.PlanFileError, match="risk_allocation.state"):
        sj.load_plan(tmp_path / "bad.json")
    # version 1 files know no such field
    data = json.loads(path.read_text())
    data["format"] = "sdlcs-plan/1"
    (tmp_path / "v1.json").write_text(json.dumps(data))
    with pytest.raises(sj.PlanFileError, match="unknown field"):
        sj.load_plan(tmp_path / "v1.json")
    # an uncertified, default plan is still written as version 1
    plain = result.uniform
    sj.save_plan(plain, tmp_path / "plain.json")
    assert json.loads((tmp_path / "plain.json").read_text())["format"] == "sdlcs-plan/1"


def test_cli_verify_shows_and_rechecks_the_certificate(result, tmp_path, capsys):
    """`sdlcs verify` prints the certificate; --recheck-certificate re-runs its samples and
    exits 1 on a forged count (consistent interval, so the file itself loads)."""
    from sdlcs_jax._cli import main

    path = tmp_path / "certified.json"
    sj.save_plan(result.plan, path)
    argv = ["verify", str(path), "--samples", "50000", "--recheck-certificate"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "certificate certified: PASS (clopper_pearson)" in out and "as recorded" in out
    data = json.loads(path.read_text())
    c = data["certificate"]
    c["violations"] -= 50
    lo, hi = sj.clopper_pearson(c["violations"], c["samples"], c["confidence"])
    c["interval"] = [lo, hi]
    path.write_text(json.dumps(data))
    assert main(argv) == 1
    assert "MISMATCH" in capsys.readouterr().out


def test_cli_plan_certify_writes_only_a_certified_plan(result, tmp_path, monkeypatch, capsys):
    """`sdlcs plan --certify`: a usage error for a method it cannot certify; exit 1 and no
    file for a plan that fails its certificate; the certified plan written otherwise (the
    loop itself is the library's, stubbed here with the fixture's result)."""
    import sdlcs_jax._certify as certify_module
    from sdlcs_jax._cli import main

    out = tmp_path / "p.json"
    base = ["plan", "sliding_box", "--delta", "0.1", "--certify", "-o", str(out)]
    assert main([*base, "--method", "erm"]) == 2 and not out.exists()
    failed = dataclasses.replace(
        result, certificate=dataclasses.replace(result.certificate, verdict="FAIL")
    )
    monkeypatch.setattr(certify_module, "certify", lambda *a, **k: failed)
    assert main(base) == 1 and not out.exists()
    assert "not certified, no plan written" in capsys.readouterr().err
    seen: dict = {}
    monkeypatch.setattr(certify_module, "certify", lambda *a, **k: seen.update(k) or result)
    assert main(base) == 0
    assert sj.load_plan(out).certificate == result.certificate
    loop = ("replan", "first_point", "feedback", "threads")
    assert tuple(seen[k] for k in loop) == ("modes", "solver", "none", 1)
    # the loop's options reach certify (--feedback, --first-point and --threads were once
    # ignored under --certify)
    options = ["--feedback", "lqr", "--replan", "miqp", "--first-point", "erm", "--threads", "2"]
    assert main([*base, *options]) == 0
    assert tuple(seen[k] for k in loop) == ("miqp", "erm", "lqr", 2)


FEEDBACK_Q = np.diag([1e3, 10.0])  # the closed loop's terminal std 0.019 (open loop 0.031)


def exact_closed_loop_probability(plan) -> float:
    """The same two tails under the plan's policy u = ubar + K (x - xbar): exactly Gaussian
    (no input bounds, no contact), covariance (A + B K_k) S (A + B K_k)^T + W in numpy."""
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    S, K = SIGMA0, np.asarray(plan.K)
    for k in range(N):
        Acl = A + B @ K[k]
        S = Acl @ S @ Acl.T + W
    m, s = float(plan.x[N, 0]), float(np.sqrt(S[0, 0]))
    return float(norm.cdf((LO - m) / s) + norm.sf((HI - m) / s))


@pytest.fixture(scope="module")
def feedback_result(result):
    return sj.certify(
        SYSTEM, TASK, **SETTINGS, feedback="lqr", feedback_Q=FEEDBACK_Q, uniform=result.uniform
    )


def test_feedback_certified_on_closed_loop_samples(result, feedback_result):
    """certify(feedback="lqr"): the plan carries TV-LQR gains of its own modes, its exact
    closed-loop P sits in [0.8, 1] Delta, its cost is below the open-loop certified plan's
    (the closed loop's spread is smaller, so its back-offs are), and the certificate covers
    the exact P. Mutants caught: calibration on open-loop samples (the back-offs stay the
    open loop's: cost equal to it, P far below Delta), gains dropped (P computed with K = 0
    exceeds the bound or the plan has no K), the uniform plan re-planned (`uniform=` ignored:
    a different history start)."""
    from sdlcs_jax import lqr_gains

    r = feedback_result
    assert r.certified and r.plan.has_feedback
    K = lqr_gains(SYSTEM, TASK, z=r.plan.z, Q=FEEDBACK_Q)
    np.testing.assert_allclose(np.asarray(r.plan.K), K)
    p = exact_closed_loop_probability(r.plan)
    assert 0.8 * DELTA <= p <= DELTA
    lo, hi = r.certificate.interval
    assert hi <= DELTA and lo <= p <= hi
    assert r.plan.objective < result.plan.objective * 0.95
    # the uniform plan is the one given (not planned again), now with its gains
    np.testing.assert_array_equal(np.asarray(r.uniform.u), np.asarray(result.uniform.u))
    assert r.uniform.has_feedback
    # the same plan without its gains breaks the promise the closed loop keeps
    open_p = exact_probability(r.plan)
    assert open_p > DELTA


def test_feedback_calibration_reads_the_closed_loop(feedback_result):
    """The calibration margins of a plan with gains are those of the closed loop: their
    sample std at the terminal step matches the exact closed-loop std, not the open loop's.
    Mutant caught: margins drawn without the policy."""
    from sdlcs_jax._calibration import margins

    plan = feedback_result.plan
    d, _ = margins(plan, 20_000, 5)
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    S_cl, S_ol, K = SIGMA0, SIGMA0, np.asarray(plan.K)
    for k in range(N):
        S_cl = (A + B @ K[k]) @ S_cl @ (A + B @ K[k]).T + W
        S_ol = A @ S_ol @ A.T + W
    sd = float(np.std(d[:, 1, N]))  # row pos_N_upper: a = e_0
    assert sd == pytest.approx(np.sqrt(S_cl[0, 0]), rel=0.03)
    assert np.sqrt(S_ol[0, 0]) > 1.2 * sd


def test_mode_fixed_replan_matches_the_miqp(result):
    """replan="modes" (the default: each re-plan the convex QP of a candidate's modes) and
    replan="miqp" (a time-limited MIQP from there) give the same re-plan where the modes cannot
    change (the channel never closes): the MIQP's optimum is its modes' QP. Mutant caught: the
    mode-fixed QP built without the new back-offs (its plan would cost the uniform plan's) or
    with the Gaussian ones."""
    assert {h.how for h in result.history[1:]} == {"modes"}
    r = sj.certify(SYSTEM, TASK, **SETTINGS, replan="miqp", uniform=result.uniform)
    assert r.certified
    assert {h.how for h in r.history[1:]} <= {"miqp from modes", "modes"}
    # the first re-plan (same uniform plan, same calibration samples, same back-offs): the
    # QP and the MIQP agree to the solvers' accuracy; later ones draw samples keyed by the
    # plans' last digits, so only the outcome is compared
    assert r.history[1].scale == result.history[1].scale
    assert r.history[1].objective == pytest.approx(result.history[1].objective, rel=1e-6)
    assert result.history[1].objective < result.uniform.objective * 0.95
    assert 0.8 * DELTA <= exact_probability(r.plan) <= DELTA
    with pytest.raises(ValueError, match="uniform: expected the paper's MIQPCC plan"):
        sj.certify(SYSTEM, TASK, **SETTINGS, uniform=result.plan)
    # a paper's plan of another problem (the same system, delta and horizon; another start or
    # initial spread) is refused too: the calibration would sample it, the re-plans another task
    for other in (
        eqx.tree_at(lambda t: t.x0, TASK, TASK.x0 + 0.01),
        eqx.tree_at(lambda t: t.Sigma0, TASK, TASK.Sigma0 * 1.5),
    ):
        with pytest.raises(ValueError, match="uniform: expected the paper's MIQPCC plan"):
            sj.certify(SYSTEM, other, **SETTINGS, uniform=result.uniform)
    with pytest.raises(ValueError, match="replan: expected one of"):
        sj.certify(SYSTEM, TASK, **SETTINGS, replan="qp")
