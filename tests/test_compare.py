"""The paper's comparison (`sdlcs_jax.compare`) and the stored plans it reads: every method's
row, intervals against an independent Clopper-Pearson, a loadable and reproducible JSON, an
atomic Markdown write; and the stored N = 20 plans of verify/plans against their own
constraints, re-derived here in numpy, and their noise-free replays against the README."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import check_plan_by_hand, independent_replay
from scipy import stats

from sdlcs_jax import compare, load_plan, simulate, systems, verify
from sdlcs_jax._atomic import write_text_atomic
from sdlcs_jax.paper import LCP_VARIANT_TASK, paper_settings, plan_filename
from sdlcs_jax.planners import residuals

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"
SYSTEM = "cartpole_softwalls"  # the fastest to verify
SAMPLES = 300
# The cartpole's rows, written out by hand: (method label, setting cell).
CARTPOLE_ROWS = (
    [("miqpcc", f"Delta = {d:g}") for d in (0.5, 0.2, 0.1, 0.02)]
    + [("miqpcc (contact=lcp)", f"Delta = {d:g}") for d in (0.5, 0.2, 0.1, 0.02)]
    + [("nominal", "-"), ("nominal (contact=lcp)", "-")]
    + [("erm", f"beta = {b:g}") for b in (1e3, 1e4, 1e5)]
    + [("ccc", "Delta_z = 0.5")]
)
ROW_KEYS = {
    "method",
    "setting",
    "value",
    "plan_status",
    "objective",
    "all",
    "terminal",
    "lcp_failures",
    "mode_agreement",
    "mode_agreement_acting",
    "mode_channels_left_out",
    "mode_agreement_per_channel",
    "replay_max_dev",
    "paper",
}


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    md, data = compare(SYSTEM, samples=SAMPLES, seed=3, plans_dir=PLANS, out_dir=out)
    return out, md, data


def test_every_method_has_a_row_in_markdown_and_json(compared):
    out, md, data = compared
    table = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line]
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in table[1:]]
    assert [(c[0], c[1]) for c in cells] == CARTPOLE_ROWS
    assert [(r["method"], r["setting"]) for r in data["rows"]][8:10] == [
        ("nominal", None),
        ("nominal (contact=lcp)", None),
    ]
    assert (out / f"{SYSTEM}.md").read_text() == md + "\n"
    assert sorted(p.name for p in out.iterdir()) == [f"{SYSTEM}.json", f"{SYSTEM}.md"]


# The paper's Table I (cartpole with soft walls, 1000 samples), copied from the paper's text:
# "Obtained Delta & 0.190 & 0.147 & 0.085 & 0.020" and "0.75 & 1.0 & 1.0 & 0.91".
PAPER_TABLE_I = {
    ("miqpcc", 0.5): 0.190,
    ("miqpcc", 0.2): 0.147,
    ("miqpcc", 0.1): 0.085,
    ("miqpcc", 0.02): 0.020,
    ("erm", 1e3): 0.75,
    ("erm", 1e4): 1.0,
    ("erm", 1e5): 1.0,
    ("ccc", 0.5): 0.91,
}


def test_rows_use_the_stored_plans_and_the_papers_numbers(compared):
    """Catches: a paper number mistyped in PAPER_RESULTS, or given to the contact="lcp" or
    nominal rows (which the paper does not have)."""
    _, _, data = compared
    settings = paper_settings(SYSTEM)
    assert len(settings) == len(data["rows"]) == len(CARTPOLE_ROWS)
    for (method, value, contact), row in zip(settings, data["rows"], strict=True):
        stored = load_plan(PLANS / plan_filename(SYSTEM, method, value, contact))
        assert stored.method == method
        assert row["objective"] == stored.objective and row["plan_status"] == stored.status
        expected = (
            PAPER_TABLE_I[method, value] if contact == "paper" and method != "nominal" else None
        )
        assert row["paper"] == expected


def test_terminal_column_is_verify_on_the_terminal_set(compared):
    """The terminal-set column, counted in the all-constraints column's Monte Carlo pass,
    equals a separate `verify(..., events="terminal")` with the same seed, row by row.

    Catches: the column wired to another count or interval, or another seed's draws (the
    cartpole's running constraints never fail alone: `Report.terminal_violations` itself is
    tested in tests/test_verify.py, where they do).
    """
    _, _, data = compared
    for (method, value, contact), row in zip(paper_settings(SYSTEM), data["rows"], strict=True):
        plan = load_plan(PLANS / plan_filename(SYSTEM, method, value, contact))
        ref = verify(plan, SAMPLES, 3, events="terminal")
        assert row["terminal"] == {"p": ref.probability, "ci": list(ref.ci)}


def test_intervals_are_clopper_pearson_and_contain_the_estimates(compared):
    _, _, data = compared
    n = data["samples"]
    assert n == SAMPLES and data["seed"] == 3
    for row in data["rows"]:
        for key in ("all", "terminal"):
            p, (lo, hi) = row[key]["p"], row[key]["ci"]
            k = round(p * n)
            assert p == k / n
            assert lo <= p <= hi
            ref_lo = 0.0 if k == 0 else stats.beta.ppf(0.025, k, n - k + 1)
            ref_hi = 1.0 if k == n else stats.beta.ppf(0.975, k + 1, n - k)
            assert (lo, hi) == pytest.approx((ref_lo, ref_hi), rel=1e-9, abs=1e-12)
        # same draws: a terminal violation is a violation of all constraints
        assert row["terminal"]["p"] <= row["all"]["p"]


def test_json_is_loadable_with_the_expected_keys(compared):
    out, _, data = compared
    loaded = json.loads((out / f"{SYSTEM}.json").read_text())
    assert set(loaded) == {"system", "samples", "seed", "rows"}
    assert loaded["system"] == SYSTEM
    for row in loaded["rows"]:
        assert set(row) == ROW_KEYS
        assert set(row["all"]) == set(row["terminal"]) == {"p", "ci"}
    assert loaded == json.loads(json.dumps(data))


def test_deterministic_for_a_fixed_seed(compared, tmp_path):
    _, md, data = compared
    md2, data2 = compare(SYSTEM, samples=SAMPLES, seed=3, plans_dir=PLANS, out_dir=tmp_path)
    assert md2 == md and data2 == data
    _, other = compare(SYSTEM, samples=SAMPLES, seed=4, plans_dir=PLANS)
    # a row strictly inside (0, 1) is an estimate that moves with the draws
    inner = [i for i, r in enumerate(data["rows"]) if 0 < r["all"]["p"] < 1]
    assert inner and any(other["rows"][i]["all"] != data["rows"][i]["all"] for i in inner)


def test_text_is_written_atomically(tmp_path, monkeypatch):
    path = tmp_path / "table.md"
    write_text_atomic(path, "old\n")
    path.chmod(0o640)
    write_text_atomic(path, "new\n")
    assert path.read_text() == "new\n" and path.stat().st_mode & 0o777 == 0o640

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_text_atomic(path, "lost\n")
    assert path.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"]  # no temporary file left


# --- the stored plans of verify/plans ------------------------------------------------------


def test_every_comparison_entry_is_stored():
    names = {p.name for p in PLANS.glob("*.json")}
    for system in systems.names():
        for method, value, contact in paper_settings(system):
            assert plan_filename(system, method, value, contact) in names
    assert plan_filename(SYSTEM, "nominal") == f"{SYSTEM}_nominal.json"
    assert plan_filename(SYSTEM, "nominal", 0.3, "lcp") == f"{SYSTEM}_nominal_lcp.json"


BASELINE_FILES = sorted(p.name for p in PLANS.glob("*_erm_b*.json")) + sorted(
    p.name for p in PLANS.glob("*_ccc_z*.json")
)
NOMINAL_FILES = sorted(p.name for p in PLANS.glob("*_nominal*.json"))
MIQPCC_FILES = sorted(p.name for p in PLANS.glob("*_miqpcc_*.json"))


def test_the_stored_files_are_the_ones_expected():
    assert len(BASELINE_FILES) == 12 and len(NOMINAL_FILES) == 6 and len(MIQPCC_FILES) == 24


@pytest.mark.parametrize("name", MIQPCC_FILES)
def test_stored_miqpcc_plan_satisfies_its_own_constraints(name):
    """Every constraint of the MIQPCC re-derived from the file (tests/test_plan.py's
    check_plan_by_hand: dynamics, bounds, modes in either contact form, the back-offs with
    Sigma_x and psi computed there, the cost), and the settings the file name states.

    Catches: a stored plan edited (an input moved by 0.01, or psi doubled).
    """
    plan = load_plan(PLANS / name)
    system, lcp, delta = re.fullmatch(r"(\w+?)_miqpcc(_lcp)?_d([\d.]+)\.json", name).groups()
    contact = "lcp" if lcp else "paper"
    assert plan.method == "miqpcc" and plan.system.name == system and plan.task.horizon == 20
    assert plan.settings["contact"] == contact and plan.task.delta == float(delta)
    if contact == "lcp" and system in LCP_VARIANT_TASK:
        assert np.asarray(plan.task.u_max).tolist() == [LCP_VARIANT_TASK[system]["u_bound"]]
    # proven optimal, except the sliding box (no proof within 60 s; docs/planner.md)
    if system == "sliding_box":
        assert plan.status == "time_limit" and plan.gap < 0.05
    else:
        assert plan.status == "optimal" and plan.gap <= plan.settings["mip_gap"]
    check_plan_by_hand(plan)


@pytest.mark.parametrize("name", BASELINE_FILES)
def test_stored_baseline_plan_meets_its_nlp_within_the_claimed_tolerance(name):
    plan = load_plan(PLANS / name)
    assert plan.method in ("erm", "ccc") and plan.task.horizon == 20
    assert plan.status in ("optimal", "acceptable")
    tol = plan.settings["tol"]  # IPOPT's tolerance, as the planner ran it
    assert all(v <= tol for v in residuals(plan).values()), residuals(plan)
    # the two things residuals() takes on trust from the file: x0 and the final relaxation
    np.testing.assert_array_equal(np.asarray(plan.x)[0], np.asarray(plan.task.x0))
    assert plan.settings["comp_tol"] == plan.settings["relaxation"][-1]


@pytest.mark.parametrize("name", NOMINAL_FILES)
def test_stored_nominal_plan_satisfies_its_own_constraints(name, tol=1e-6):
    """The MIQPCC with every uncertainty removed (psi = kappa = 0), re-derived here."""
    plan = load_plan(PLANS / name)
    system, task = plan.system, plan.task
    assert plan.method == "nominal" and task.horizon == 20
    contact = plan.settings["contact"]
    assert contact == ("lcp" if name.endswith("_lcp.json") else "paper")
    assert plan.status in ("optimal", "time_limit")
    m = system.nominal.as_dict()
    u, x, lam, z = (np.asarray(a) for a in (plan.u, plan.x, plan.lam, plan.z))
    assert not np.any(np.asarray(plan.psi)) and not np.any(np.asarray(plan.Sigma_x))
    np.testing.assert_allclose(x[0], np.asarray(task.x0), atol=tol)
    dyn = x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"]
    np.testing.assert_allclose(x[1:], dyn, atol=tol)
    assert np.all(u >= np.asarray(task.u_min) - tol) and np.all(u <= np.asarray(task.u_max) + tol)
    assert np.all(lam >= -tol) and np.all(lam <= np.asarray(task.lambda_u) + tol)
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    eps = task.epsilon
    band = eps if contact == "paper" else 0.0  # contact: 0 <= y <= eps, or y = 0 (lcp)
    assert np.all(y[z] >= -tol) and np.all(y[z] <= band + tol)
    assert np.all(lam[~z] <= tol) and np.all(y[~z] >= eps - tol)  # no contact
    G, b, _, active = task.constraint_arrays()
    for l, k in zip(*np.nonzero(active), strict=True):  # every row, no back-off
        assert G[l] @ x[k] <= b[l] + tol
    Q, R = np.asarray(task.Q), np.asarray(task.R)
    J = np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u)
    assert plan.objective == pytest.approx(J, rel=1e-6, abs=1e-9)


# The README's replay claims ("Results"), as measured on the stored plans. Paper form: the
# largest deviation, on which state, and its range over the four Deltas (the README quotes
# 0.24 rad/s and 0.46 m/s; the dual manipulators' Delta = 0.2 plan deviates 0.37 m/s). The
# sliding box deviates 2.5e-3 m/s and keeps every constraint. contact="lcp": the largest
# deviation per system (the README says "to 1e-7"; the dual manipulators' stiff arm contacts
# leave up to 1.5e-5 m/s, the MIQP's feasibility tolerance through lambda / k).
PAPER_FORM_REPLAY = {
    "cartpole_softwalls": ("pole_rate", 0.22, 0.25),  # [rad/s]
    "sliding_box": ("box_vel", 0.0, 3e-3),  # [m/s]
    "dual_manipulators": ("box_vel", 0.36, 0.47),  # [m/s]
}
LCP_FORM_REPLAY = {"cartpole_softwalls": 1e-6, "sliding_box": 1e-9, "dual_manipulators": 2e-5}


@pytest.mark.parametrize(
    "name", MIQPCC_FILES + [n for n in NOMINAL_FILES if n.endswith("_lcp.json")]
)
def test_stored_plans_replay_as_the_readme_says(name):
    """The noise-free replay on the exact LCP (computed here by basis enumeration, and
    `simulate`'s the same): the paper-form MIQPCC plans of the cartpole and the dual
    manipulators leave the plan by the README's deviation and miss their terminal set (so
    every sample violates); the sliding box's stay within 3e-3 and violate nothing; every
    contact="lcp" plan follows its plan (MIQPCC plans violate nothing; the nominal plan
    ends on its terminal boundary, within 1e-6).

    Catches: simulate's contact force 1 % off; a stored lcp plan edited (an input moved by
    0.01).
    """
    plan = load_plan(PLANS / name)
    system, task = plan.system, plan.task
    X = independent_replay(plan)
    np.testing.assert_allclose(simulate(system, task.x0, plan.u).x, X, rtol=0, atol=1e-7)
    dev = np.abs(X - np.asarray(plan.x)).max(axis=0)
    G, b, _, active = task.constraint_arrays()
    excess = np.where(active, (X @ G.T - b).T, -np.inf)  # (L, N+1): > 0 is a violation
    term = task.terminal_mask()
    if plan.settings["contact"] == "paper":
        state, lo, hi = PAPER_FORM_REPLAY[system.name]
        assert system.state_names[int(dev.argmax())] == state
        assert lo < dev.max() < hi, dev.max()
        misses = excess[term].max() > 0
        assert misses == (system.name != "sliding_box")
        assert excess.max() <= 0 or misses
    else:
        assert dev.max() < LCP_FORM_REPLAY[system.name], dev.max()
        if plan.method == "miqpcc":
            assert excess.max() <= 0
        else:
            assert abs(excess[term].max()) < 1e-6


def test_box_mode_agreement_is_over_the_acting_channels():
    """On the sliding box the friction slack gamma (a zero column of C) never realises the
    plan's mode, so the all-channel joint figure is 0; the row's acting-channel figure must
    equal the fraction of samples, counted here in numpy from the same draws
    (`sdlcs_jax.trajectories`), whose channels with a nonzero column of C agree with z at
    every step (realised contact: y <= epsilon + 1e-9), and the Markdown must show it.

    Catches: the acting figure taken over all channels again (0 here, against about 1), or
    from C's rows, or the slack kept; per-channel figures dropped or given to the wrong name.
    """
    from sdlcs_jax import trajectories

    system, n, seed = "sliding_box", 300, 4
    md, data = compare(system, samples=n, seed=seed, plans_dir=PLANS)
    table = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line]
    assert table[0].rstrip(" |").endswith("mode agreement (acting channels)")
    assert "gamma left out" in md
    settings = paper_settings(system)
    checked = 0
    for (method, value, contact), row, line in zip(settings, data["rows"], table[1:], strict=True):
        if method != "miqpcc":
            continue
        plan = load_plan(PLANS / plan_filename(system, method, value, contact))
        C = np.asarray(plan.system.nominal.C)
        acting = np.any(C != 0, axis=0)
        names = list(plan.system.contact_names)
        assert row["mode_channels_left_out"] == [
            c for c, a in zip(names, acting, strict=True) if not a
        ]
        assert row["mode_channels_left_out"] == ["gamma"]
        y = trajectories(plan, n, seed)["y"]  # (S, N, nc)
        agree = (y <= plan.task.epsilon + 1e-9) == np.asarray(plan.z, dtype=bool)[None]
        per_step = agree.all(axis=1)  # (S, nc)
        assert row["mode_agreement_acting"] == per_step[:, acting].all(axis=1).mean()
        assert row["mode_agreement"] == per_step.all(axis=1).mean() == 0.0
        assert row["mode_agreement_per_channel"] == dict(
            zip(names, per_step.mean(axis=0).tolist(), strict=True)
        )
        assert row["mode_agreement_acting"] > 0.5  # the figure the issue asked for
        assert line.rstrip(" |").endswith(f"{row['mode_agreement_acting']:.3f}")
        checked += 1
    assert checked == 8
