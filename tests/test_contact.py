"""Contact models of the verifier (`sdlcs_jax.contact`): each against an independent numpy
reference, and the zero parameters against the exact model bit for bit."""

import itertools
import json
from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import rollout_draws

import sdlcs_jax as sj
from sdlcs_jax import contact, lcp
from sdlcs_jax._verify import trajectories, verify

STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"


def brute_force(F, q, m, cfm):
    r"""The unique solution of $0 \le \lambda \perp q + (F + \mathrm{cfm} I)\lambda - m \ge 0$
    by trying every complementary basis (F a P-matrix), straight from the definition; returns
    lambda and the physical gap q + F lambda."""
    n = len(q)
    Fm = F + cfm * np.eye(n)
    found = []
    for active in itertools.product((False, True), repeat=n):
        S = np.flatnonzero(active)
        lam = np.zeros(n)
        if len(S):
            lam[S] = np.linalg.solve(Fm[np.ix_(S, S)], -(q[S] - m[S]))
        w = q + Fm @ lam - m
        if np.all(lam >= -1e-12) and np.all(w >= -1e-10):
            found.append(lam)
    assert found, "a P-matrix LCP has a solution"
    lam = found[0]
    return np.maximum(lam, 0.0), q + F @ lam


def random_p_matrix(rng, n, diagonal):
    if diagonal:
        return np.diag(rng.uniform(0.2, 3.0, n))
    M = rng.normal(size=(n, n))
    return M @ M.T + 0.3 * np.eye(n) + 0.5 * (M - M.T)  # positive definite, not symmetric


CASES = [(1, True, 0), (2, False, 1), (3, True, 1), (4, False, 0)]


@pytest.mark.parametrize("n, diagonal, seed", CASES)
def test_models_match_brute_force_on_random_lcps(n, diagonal, seed):
    """Margin (a random margin per channel) and Regularised (a random cfm) solved by the
    solver the verifier picks (Diagonal, or Enumeration/Lemke for a dense F) against the
    brute-force numpy solution of their definitions, on 128 random q: lambda and the
    physical gap q + F lambda to 1e-9.

    Catches: the margin added to q instead of subtracted; the gap returned as the solver's
    y (without + m, or without - cfm lambda); cfm added to every entry of F, or to F but not
    in the gap; one margin used for every channel.
    """
    rng = np.random.default_rng(100 * n + 10 * diagonal + seed)
    F = random_p_matrix(rng, n, diagonal)
    Q = rng.normal(scale=0.5, size=(n, 128))
    margins = tuple(float(v) for v in rng.uniform(0.0, 0.4, n))
    cfm = float(rng.uniform(0.05, 1.0))
    # even seeds: one margin per channel; odd seeds: one margin for every channel
    margin = contact.Margin(margins if seed % 2 == 0 else margins[0])
    m_ref = np.array(margins) if seed % 2 == 0 else np.full(n, margins[0])
    for model, m, c in ((margin, m_ref, 0.0), (contact.Regularised(cfm), np.zeros(n), cfm)):
        solver = lcp.Auto().select(np.asarray(model.matrix(F)))
        sol = jax.jit(
            lambda F, Q, model=model, solver=solver: model.compute(
                solver, model.init(solver, F[..., None]), Q
            )
        )(F, Q)
        assert bool(np.all(np.asarray(sol.result._value) == 0))
        for s in range(Q.shape[1]):
            lam, gap = brute_force(F, Q[:, s], m, c)
            np.testing.assert_allclose(np.asarray(sol.lam)[:, s], lam, atol=1e-9, rtol=0)
            np.testing.assert_allclose(np.asarray(sol.y)[:, s], gap, atol=1e-9, rtol=0)
        # the reference simulator (numpy Lemke) resolves contact the same way
        for s in range(4):
            traj_lam, _, _, _ = lcp.numpy_lemke(np.asarray(model.matrix(F)), model.shift(Q[:, s]))
            np.testing.assert_allclose(traj_lam, brute_force(F, Q[:, s], m, c)[0], atol=1e-9)


@pytest.mark.parametrize(
    "name, model",
    [
        ("cartpole_softwalls_miqpcc_d0.1.json", "regularised:0.5"),
        ("dual_manipulators_miqpcc_d0.3.json", "margin:0.01,0.02,0,0,0"),
    ],
)
def test_rollouts_match_numpy_reference_sample_by_sample(name, model):
    """The JAX rollouts under a non-exact model against a numpy loop that implements the
    model from its definition (numpy Lemke on q - m or F + cfm I; gap q + F lambda) on the
    verifier's own draws of 256 samples: every state, every gap, every sample's verdict; and
    the model must act (margin: forces at a positive gap; cfm: penetration).

    Catches: the contact model dropped in the rollout (exact LCP used), the margin applied
    to the wrong channel, the gap of the regularised model reported without - cfm lambda.
    """
    from sdlcs_jax.lcp import numpy_lemke

    plan = sj.load_plan(STORED / name)
    spec = contact.parse(model)
    n, seed = 256, 3
    fast = trajectories(plan, n, seed, contact_model=spec)
    params, x0, w, v = rollout_draws(plan, n, seed)
    mats = jax.jit(jax.vmap(plan.system.matrices))(params).as_dict()
    nc = plan.system.nc
    m = np.zeros(nc)
    cfm = 0.0
    if isinstance(spec, contact.Margin):
        m[:] = spec.m if len(spec.m) == nc else spec.m * nc
    else:
        cfm = spec.cfm
    u = np.asarray(plan.u)
    G, b, _, active = plan.task.constraint_arrays()
    ref_x = np.empty_like(fast["x"])
    ref_y = np.empty_like(fast["y"])
    ref_violated = np.empty(n, dtype=bool)
    for s in range(n):
        A, B, C, g, D, E, F, h = (mats[f][s] for f in ("A", "B", "C", "g", "D", "E", "F", "h"))
        x = ref_x[s]
        x[0] = x0[s]
        for k in range(plan.task.horizon):
            q = D @ x[k] + E @ u[k] + h + v[s, k]
            lam, _, status, _ = numpy_lemke(F + cfm * np.eye(nc), q - m)
            assert status == "success", (s, k)
            ref_y[s, k] = q + F @ lam
            x[k + 1] = A @ x[k] + B @ u[k] + C @ lam + g + w[s, k]
        ref_violated[s] = np.any((x @ G.T > b).T & active)
    np.testing.assert_allclose(fast["x"], ref_x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast["y"], ref_y, rtol=0, atol=1e-8)
    assert np.array_equal(fast["violated"], ref_violated)
    pushing = fast["lam"] > 1e-6  # (S, N, nc)
    if cfm:  # penetration cfm * lambda where the walls push
        assert np.any(ref_y[pushing] < -1e-4)
    else:  # a pushing channel sits at its own margin: forces at a distance where m > 0
        assert np.any(pushing[..., m > 0])
        for i in range(nc):
            np.testing.assert_allclose(ref_y[..., i][pushing[..., i]], m[i], atol=1e-8)


def test_zero_parameters_are_exact_bit_for_bit():
    """regularised(0) gives the exact model's counts and trajectories bit for bit on the
    sliding box (a dense friction F: one block's counts, x, lambda and y byte-equal), and
    margin(0) on the cartpole through `verify` (every Report field but the model's name and
    the timings). Both zero models are exact by construction (a zero parameter leaves its
    channel untouched); this checks the path through spec, solver choice and sample key.

    Catches: a zero margin still shifting q or the gap by a rounding (-0.0 + 0.0 = +0.0), the
    regularised matrix changing the solver the verifier picks, a model changing the samples'
    key.
    """
    from sdlcs_jax import _rollout
    from sdlcs_jax._verify import sample_key

    plan = sj.load_plan(STORED / "sliding_box_miqpcc_lcp_d0.1.json")
    key = sample_key(plan, 7)
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)

    def block(model):
        spec = _rollout.make_spec(plan.system, plan.task, "all", contact=model)
        counts, rec = _rollout.record_block(spec, key, 0, dyn)
        return spec.solver, jax.tree.map(np.asarray, counts), [np.asarray(r) for r in rec]

    solver, counts, rec = block(None)
    s, c, r = block(contact.Regularised(0.0))
    assert s == solver
    assert all(np.array_equal(a, b) for a, b in zip(c, counts, strict=True))
    assert all(a.tobytes() == b.tobytes() for a, b in zip(r, rec, strict=True))
    cart = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_d0.1.json")
    base = verify(cart, 2000, 7, progress=False)
    r = verify(cart, 2000, 7, progress=False, contact_model="margin:0")
    timing = {"wall_s", "compile_s", "rollouts_per_s", "contact_model"}
    a, b = r.to_dict(), base.to_dict()
    assert {k: a[k] for k in a if k not in timing} == {k: b[k] for k in b if k not in timing}
    # the model is named where it is not the exact one (an exact report's JSON is as before)
    assert a["contact_model"] == "margin:0" and "contact_model" not in b
    assert (r.contact_model, base.contact_model) == ("margin:0", "exact")


def test_margin_leaves_a_channel_without_margin_bit_for_bit():
    """A per-channel margin with a zero entry: that channel's q and gap are returned bit for
    bit (signed zeros, NaN, ordinary values), in numpy and JAX; the others shift by m.

    Catches: the zero channel's gap computed as y + 0.0 (turns -0.0 into +0.0), the margin
    column broadcast along the wrong axis (the batch instead of the channels)."""
    import jax.numpy as jnp

    model = contact.Margin((0.25, 0.0, 0.5))
    row = [-0.0, 0.0, 1.5, np.nan, -3.0]
    arr = np.array([row, row, row])  # (3 channels, 5 samples)
    for xp in (np, jnp):
        q, y = model.shift(xp.asarray(arr)), model.gap(xp.asarray(arr), None)
        for out, sign in ((q, -1.0), (y, 1.0)):
            out = np.asarray(out)
            assert out.shape == arr.shape
            np.testing.assert_array_equal(np.signbit(out[1]), np.signbit(arr[1]))
            np.testing.assert_array_equal(out[1], arr[1])  # NaN == NaN here
            np.testing.assert_array_equal(out[0], arr[0] + sign * 0.25)
            np.testing.assert_array_equal(out[2], arr[2] + sign * 0.5)


def test_margin_lowers_the_cartpole_violations_monotonically():
    """On the stored cartpole paper-form plan at Delta = 0.1 (P = 1 on the exact LCP): a
    margin lets the walls push within m of the surface, and P falls with m; regularisation
    at 1.5 mm it is near the paper's 0.085 (the same draws)."""
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_d0.1.json")
    p = [verify(plan, 2048, 1, contact_model=f"margin:{m}").probability for m in (0, 0.0015)]
    assert p[0] == 1.0 and p[1] < 0.2, p  # (the numpy prototype: 0.073 at 1.5 mm)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("margin", "expected one of"),
        ("margin:", "expected one of"),
        ("margin:abc", "expected numbers after 'margin:'"),
        ("margin:-1", "finite number >= 0"),
        ("regularised:1,2", "takes one cfm value"),
        ("regularised:nan", "finite number >= 0"),
        ("exact:1", "expected one of"),
        ("lcp", "expected one of"),
        (3, "expected one of"),
    ],
)
def test_parse_errors_name_the_forms(spec, message):
    with pytest.raises(ValueError, match=message):
        contact.parse(spec)


def test_parse_and_names_round_trip():
    for spec in ("exact", "margin:0.0015", "margin:0.001,0,0.002", "regularised:0.0001"):
        assert contact.parse(contact.parse(spec).name) == contact.parse(spec)
    assert contact.parse(None) == contact.Exact() and contact.parse("Regularized:1e-4").cfm == 1e-4
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_d0.1.json")  # nc = 2
    with pytest.raises(ValueError, match=r"one value or one per contact channel \(2\), got 3"):
        verify(plan, 100, contact_model="margin:1,2,3")


def test_cli_verify_names_the_model(tmp_path, capsys):
    """`sdlcs verify --contact-model` puts the model in the table, the footer and the JSON;
    bad spellings, a margin per channel of the wrong length and --report with a non-exact
    model are usage errors (exit 2) that say what is expected."""
    from sdlcs_jax._cli import main

    plan = str(STORED / "cartpole_softwalls_miqpcc_d0.1.json")
    out = tmp_path / "r.json"
    cmd = ["verify", plan, "--samples", "2048", "--seed", "1", "--quiet"]
    status = main([*cmd, "--contact-model", "margin:0.0015", "--json", str(out)])
    text = capsys.readouterr().out
    assert status == 0  # P about 0.07 at Delta = 0.1: a PASS on this model (FAIL on exact)
    assert text.splitlines()[0].split()[-1] == "contact"
    assert text.splitlines()[2].split()[-1] == "margin:0.0015"  # the plan's row
    assert "not the exact LCP" in text
    data = json.loads(out.read_text())
    assert data["contact_model"] == "margin:0.0015"
    assert data["results"][0]["contact_model"] == "margin:0.0015"
    for bad, message in (
        (["--contact-model", "margin:x"], "expected numbers after 'margin:'"),
        (["--contact-model", "friction"], "margin:M"),
        (["--contact-model", "margin:1,2,3"], "one per contact channel (2), got 3"),
        (["--contact-model", "margin:1", "--report", str(tmp_path / "r")], "exact contact"),
    ):
        assert main([*cmd, *bad]) == 2
        assert message in capsys.readouterr().err


def test_compare_table_names_a_non_exact_model():
    """`compare`'s Markdown title says when the table is not on the exact LCP (the exact
    model's title is unchanged)."""
    from sdlcs_jax.paper._compare import _markdown

    data = {"system": "cartpole_softwalls", "samples": 10, "seed": 0, "rows": []}
    assert "contact model" not in _markdown(data)
    titled = _markdown({**data, "contact_model": "margin:0.0015"}).splitlines()[0]
    assert titled.endswith("; contact model margin:0.0015, not the exact LCP)")
