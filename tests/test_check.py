"""`check`: the same samples, counts and verdict on any device count; its interval, looks and
seeds; checks files, family-wise control and exit statuses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import SequentialTest, look_schedule, sample_key
from sdlcs_jax._checks import (
    ChecksFileError,
    corrected_confidence,
    family_error_bound,
    read_checks,
    run_checks,
)
from sdlcs_jax._cli import EXIT_FAIL, EXIT_OK, EXIT_UNDECIDED, EXIT_USAGE, main

sys.path.insert(0, os.path.dirname(__file__))
from helpers import rollout_draws, terminal_plan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STORED = ROOT / "verify" / "plans"

# p = 0.03 against delta = 0.035: the test needs several looks before it decides
NEAR = dict(p=0.03, delta=0.035, budget=60_000, seed=5)

_DEVICE_SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
import sdlcs_jax as sj
sj.use_host_devices({devices})
import jax
import helpers as tv
r = sj.check(tv.terminal_plan({p}), {delta}, max_samples={budget}, seed={seed})
print(json.dumps({{"devices": len(jax.devices()), "samples": r.samples,
                   "violations": r.violations, "looks": r.looks, "verdict": r.verdict,
                   "ci": list(r.ci)}}))
"""


def _check_near(**kw):
    return sj.check(
        terminal_plan(NEAR["p"]),
        NEAR["delta"],
        max_samples=NEAR["budget"],
        seed=NEAR["seed"],
        **kw,
    )


@pytest.fixture(scope="module")
def near_result():
    return _check_near()


def test_near_case_takes_several_looks(near_result):
    """The case below is not trivial: decided after several looks, not at the first."""
    assert near_result.looks >= 5
    assert near_result.samples == look_schedule(NEAR["budget"])[near_result.looks - 1]


@pytest.mark.parametrize("devices", [1, 2])
def test_check_is_device_independent(devices, near_result):
    """Default chunking on 1 and 2 host devices (subprocesses). Catches: looks tied to chunks
    (the previous check looked after every 32 x 1024 x devices samples), key derivation that
    depends on object identity or process."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    script = _DEVICE_SCRIPT.format(tests=os.path.dirname(__file__), devices=devices, **NEAR)
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == devices
    mine = near_result
    assert (got["samples"], got["violations"], got["looks"], got["verdict"]) == (
        mine.samples,
        mine.violations,
        mine.looks,
        mine.verdict,
    )
    assert got["ci"] == list(mine.ci)


@pytest.mark.parametrize("chunk_size", [1024, 3000, 16 * 32 * 1024])
def test_check_is_chunk_independent(chunk_size, near_result):
    """A chunk of 16 x 32 blocks is what a 16-device machine runs by default (simulated)."""
    r = _check_near(chunk_size=chunk_size)
    assert (r.samples, r.violations, r.looks, r.verdict, r.ci) == (
        near_result.samples,
        near_result.violations,
        near_result.looks,
        near_result.verdict,
        near_result.ci,
    )


def test_check_samples_are_verifys_first_samples(near_result):
    """The same seed gives the check the first samples of `verify`. Catches: a check that
    counts samples past a look, or a key of its own."""
    rep = sj.verify(terminal_plan(NEAR["p"]), near_result.samples, seed=NEAR["seed"])
    assert rep.violations == near_result.violations


def test_check_result_reports_the_interval_at_the_stopping_time(near_result):
    r = near_result
    test = SequentialTest(NEAR["delta"], 0.95)
    assert r.ci == test.interval(r.violations, r.samples)
    assert r.ci[1] < NEAR["delta"] if r.verdict == "PASS" else r.ci[0] > NEAR["delta"]
    d = r.to_dict()
    assert d["ci"] == list(r.ci) and d["looks"] == r.looks and d["samples"] == r.samples
    json.dumps(d)  # JSON-compatible


def test_sample_key_is_per_plan_and_stable(tmp_path):
    """Catches: every plan sharing seed 0's numbers, and a key that changes through a file."""
    a, b = terminal_plan(0.1), terminal_plan(0.2)
    ka, kb = (jax_key_data(sample_key(p, 0)) for p in (a, b))
    assert ka != kb
    sj.save_plan(a, tmp_path / "a.json")
    assert jax_key_data(sample_key(sj.load_plan(tmp_path / "a.json"), 0)) == ka
    assert jax_key_data(sample_key(a, 1)) != ka
    # and the draws really differ: two plans with the same seed are not the same experiment
    ta = sj.trajectories(a, 64, seed=0)["x"]
    tb = sj.trajectories(b, 64, seed=0)["x"]
    assert not np.allclose(ta, tb)


def jax_key_data(key):
    import jax

    return tuple(np.asarray(jax.random.key_data(key)).ravel().tolist())


# Same seed, same numbers: measured with jax 0.10.2 and checked with 0.7.0 (the ends of
# pyproject.toml's range; the dual entry was checked at both when it was added). A change of
# the random numbers (a JAX default, the normal transform, the key derivation) changes these
# counts.
GOLDEN = {
    "cartpole_softwalls_miqpcc_lcp_d0.02.json": (20_000, (878, (0, 0, 9, 0, 0, 869))),
    "sliding_box_miqpcc_d0.1.json": (20_000, (150, (0, 0, 150, 0, 0))),
    # P = 0.114 against a planned 0.2; its first samples are replayed in numpy below
    "dual_manipulators_miqpcc_lcp_d0.2.json": (20_000, (2284, (0, 0, 2284))),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_same_seed_same_numbers(name):
    samples, expected = GOLDEN[name]
    rep = sj.verify(sj.load_plan(STORED / name), samples, seed=0)
    per = tuple(int(round(v * samples)) for v in rep.per_constraint.values())
    assert (rep.violations, per) == expected


def test_dual_golden_first_samples_against_a_numpy_loop():
    """The first 256 samples of the dual manipulators' GOLDEN run (seed 0) replayed by a numpy
    loop (numpy Lemke, one sample and step at a time) on the verifier's own draws: the same
    violating samples, constraint by constraint, as `verify`'s counts of those samples. The
    GOLDEN counts are the verifier's (regression numbers); this ties their seed's samples to an
    independent rollout. Catches: a change of the dual's draws or rollout that keeps the
    counts' order of magnitude (a sample flipped here is a count changed there)."""
    from sdlcs_jax.lcp import numpy_lemke

    plan = sj.load_plan(STORED / "dual_manipulators_miqpcc_lcp_d0.2.json")
    n = 256
    params, x0, w, v = rollout_draws(plan, n, 0)
    mats = jax.jit(jax.vmap(plan.system.matrices))(params).as_dict()  # field -> (S, ...)
    u = np.asarray(plan.u)
    G, b, _, active = plan.task.constraint_arrays()
    per = np.zeros((n, G.shape[0]), dtype=bool)  # sample s violates row l at some step
    for s in range(n):
        A, B, C, g, D, E, F, h = (mats[f][s] for f in ("A", "B", "C", "g", "D", "E", "F", "h"))
        x = np.empty((plan.task.horizon + 1, plan.system.nx))
        x[0] = x0[s]
        for k in range(plan.task.horizon):
            lam, _, status, _ = numpy_lemke(F, D @ x[k] + E @ u[k] + h + v[s, k])
            assert status == "success", (s, k)
            x[k + 1] = A @ x[k] + B @ u[k] + C @ lam + g + w[s, k]
        per[s] = np.any((x @ G.T > b).T & active, axis=1)
    rep = sj.verify(plan, n, seed=0, progress=False)
    assert rep.lcp_failures == 0
    assert rep.violations == int(per.any(axis=1).sum())
    assert [round(r * n) for r in rep.per_constraint.values()] == per.sum(axis=0).tolist()
    assert 10 < rep.violations < n - 10  # both verdicts occur among these samples


# --- checks files, family-wise control, exit statuses -----------------------------------


def _plans(tmp_path: Path) -> Path:
    d = tmp_path / "plans"
    d.mkdir()
    sj.save_plan(terminal_plan(0.005), d / "good.json")  # P = 0.005 against 0.05: PASS
    sj.save_plan(terminal_plan(0.2), d / "bad.json")  # P = 0.2 against 0.05: FAIL
    sj.save_plan(terminal_plan(0.05), d / "edge.json")  # at the bound: undecided
    return d


def _checks(tmp_path: Path, entries: list[tuple[str, str, int]]) -> Path:
    body = "".join(
        f'[[check]]\nplan = "plans/{p}.json"\ndelta = 0.05\nmax_samples = {n}\n'
        f'expect = "{e}"\nnote = "{p}"\n\n'
        for p, e, n in entries
    )
    f = tmp_path / "checks.toml"
    f.write_text(body)
    return f


def test_check_exit_statuses(tmp_path, capsys):
    """0 as expected, 1 a decided verdict contradicts, 3 undecided where a decision was
    expected (and nothing contradicts). Catches: INCONCLUSIVE folded into 0 or 1."""
    _plans(tmp_path)
    ok = _checks(tmp_path, [("good", "PASS", 50_000), ("bad", "FAIL", 50_000)])
    assert main(["check", str(ok), "--quiet"]) == EXIT_OK
    wrong = _checks(tmp_path, [("good", "FAIL", 50_000), ("edge", "PASS", 4096)])
    assert main(["check", str(wrong), "--quiet"]) == EXIT_FAIL
    undecided = _checks(tmp_path, [("good", "PASS", 50_000), ("edge", "PASS", 4096)])
    assert main(["check", str(undecided), "--quiet"]) == EXIT_UNDECIDED
    out = capsys.readouterr().out
    assert "UNDECIDED" in out and "1 undecided (raise max_samples, same seed)" in out
    expected_undecided = _checks(tmp_path, [("edge", "INCONCLUSIVE", 4096)])
    assert main(["check", str(expected_undecided), "--quiet"]) == EXIT_OK


def test_check_json_has_interval_looks_and_samples(tmp_path):
    _plans(tmp_path)
    f = _checks(tmp_path, [("good", "PASS", 50_000), ("bad", "FAIL", 50_000)])
    out = tmp_path / "check.json"
    assert main(["check", str(f), "--quiet", "--json", str(out)]) == EXIT_OK
    data = json.loads(out.read_text())
    assert data["format"] == "sdlcs-check/1" and data["familywise"] == "none"
    for rec, name in zip(data["results"], ("good", "bad"), strict=True):
        r = sj.check(sj.load_plan(tmp_path / "plans" / f"{name}.json"), 0.05, max_samples=50_000)
        assert rec["ci"] == list(r.ci) and rec["looks"] == r.looks
        assert rec["samples"] == r.samples and rec["verdict"] == r.verdict
        assert rec["note"] == name and rec["as_expected"] is True
    assert data["family_error_bound"] == pytest.approx(0.10)


def test_bonferroni_tests_each_entry_at_alpha_over_m(tmp_path):
    """Catches: a correction not applied (or applied twice), a family bound that is not the
    union bound."""
    d = _plans(tmp_path)
    specs = read_checks(
        _checks(
            tmp_path,
            [("good", "PASS", 20_000), ("bad", "FAIL", 20_000), ("edge", "INCONCLUSIVE", 2048)],
        )
    )
    plans = [sj.load_plan(d / f"{n}.json") for n in ("good", "bad", "edge")]
    out = run_checks(specs, plans, familywise="bonferroni", progress=False)
    assert [o.confidence_used for o in out] == pytest.approx([1 - 0.05 / 3] * 3)
    assert all(o.result.confidence == pytest.approx(1 - 0.05 / 3) for o in out)
    assert family_error_bound(out) == pytest.approx(0.05)
    plain = run_checks(specs, plans, progress=False)
    assert family_error_bound(plain) == pytest.approx(0.15)
    # the stricter level needs at least as many samples to decide
    assert all(b.result.samples >= a.result.samples for a, b in zip(plain, out, strict=True))
    assert corrected_confidence(0.9, 10, "bonferroni") == pytest.approx(0.99)
    with pytest.raises(ValueError, match="familywise"):
        corrected_confidence(0.9, 10, "holm")


@pytest.mark.parametrize(
    "body, message",
    [
        ('[[check]]\nplan = "p.json"\nexpect = "PASS"\nseed = -1\n', r"check\[0\]\.seed"),
        ('[[check]]\nplan = "p.json"\nexpect = "PASS"\ndelta = 1.5\n', r"check\[0\]\.delta"),
        ('[[check]]\nplan = "p.json"\nexpect = "PASS"\nnote = 3\n', r"check\[0\]\.note"),
        ('[[check]]\nplan = 7\nexpect = "PASS"\n', r"check\[0\]\.plan"),
        ('[[check]]\nplan = "p.json"\nexpect = "PASS"\nevents = "some"\n', r"\.events"),
    ],
)
def test_read_checks_names_the_field(tmp_path, body, message):
    f = tmp_path / "c.toml"
    f.write_text(body)
    with pytest.raises(ChecksFileError, match=message):
        read_checks(f)


@pytest.mark.parametrize(
    "entry, message",
    [
        ("max_samples = 0", "max_samples: expected an integer in [1, 1_000_000_000_000], got 0"),
        ("max_samples = 1e5", "max_samples: expected an integer in [1, 1_000_000_000_000], got "),
        ("seed = true", "seed: expected an integer in [0, 9_223_372_036_854_775_807], got true"),
        ("seed = '3'", 'seed: expected an integer in [0, 9_223_372_036_854_775_807], got "3"'),
        ("delta = 1.5", "delta: expected a number in (0, 1), got 1.5"),
        ("confidence = 0", "confidence: expected a number in (0, 1), got 0"),
        ("events = 'some'", "events: expected one of ('all', 'terminal'), got \"some\""),
        ("rng = 'philox'", "rng: expected one of ('threefry', 'splitmix64', 'threefry_fast'), "),
        ("note = 3", "note: expected a string, got 3"),
        ("note = { a = 1 }", "note: expected a string, got a table"),
    ],
)
def test_read_checks_names_the_value_given(tmp_path, entry, message):
    """Each field's error names the file, the entry, the field, the expected form and the
    value given, as TOML writes it (a string quoted, true). Catches: a message without the
    value ("expected an integer in [1, 1e12]" for max_samples = 0: which entry holds what?),
    a bound that is not the one enforced, or a string shown unquoted (seed "3" read as 3)."""
    f = tmp_path / "c.toml"
    f.write_text(
        f'[[check]]\nplan = "p.json"\nexpect = "PASS"\n\n[[check]]\nplan = "p.json"\n'
        f'expect = "PASS"\n{entry}\n'
    )
    with pytest.raises(ChecksFileError) as info:
        read_checks(f)
    assert str(info.value).startswith(f"{f}: check[1].{message}"), str(info.value)
    if "1e5" in entry:
        assert str(info.value).endswith("got 100000.0")
    for plan, expect, shown in [("7", '"PASS"', "got 7"), ('"p.json"', '"MAYBE"', 'got "MAYBE"')]:
        f.write_text(f"[[check]]\nplan = {plan}\nexpect = {expect}\n")
        with pytest.raises(ChecksFileError, match=shown):
            read_checks(f)


def test_a_missing_checks_file_is_named(tmp_path, capsys):
    """Catches: the OS's "[Errno 2] No such file or directory: ..." passed on (the path twice,
    the errno), and a directory given as the checks file reported as a crash."""
    missing = tmp_path / "nope.toml"
    with pytest.raises(ChecksFileError) as info:
        read_checks(missing)
    assert str(info.value) == f"{missing}: no such file"
    assert main(["check", str(missing)]) == 2
    assert capsys.readouterr().err == f"sdlcs check: error: {missing}: no such file\n"
    with pytest.raises(ChecksFileError) as info:
        read_checks(tmp_path)
    assert str(info.value).startswith(f"{tmp_path}: cannot read: ")
    assert "Errno" not in str(info.value)


def test_verify_exit_status_for_inconclusive(tmp_path, capsys):
    """`sdlcs verify`: 3 when a plan is INCONCLUSIVE and none FAILs; FAIL dominates."""
    d = _plans(tmp_path)
    sj.save_plan(terminal_plan(0.05, delta=0.05), d / "edge.json")  # promises its own P
    sj.save_plan(terminal_plan(0.2, delta=0.05), d / "bad.json")
    assert main(["verify", str(d / "edge.json"), "--samples", "2000", "--quiet"]) == (
        EXIT_UNDECIDED
    )
    assert main(["verify", str(d), "--samples", "2000", "--quiet"]) == EXIT_FAIL
    assert main(["verify", str(d / "nope.json")]) == EXIT_USAGE
    capsys.readouterr()


def test_terminal_events_count_the_same_constraints_everywhere():
    """With events="terminal", per_constraint and per_constraint_step list the terminal set
    alone, as per_step and the joint count do. Catches: running constraints still reported
    under "terminal" (the previous behaviour: 3 of the cartpole's 6 rows)."""
    plan = sj.load_plan(STORED / "cartpole_softwalls_miqpcc_lcp_d0.02.json")
    full = sj.verify(plan, 4096, seed=0)
    term = sj.verify(plan, 4096, seed=0, events="terminal")
    terminal_names = [
        n for n, t in zip(plan.task.constraint_names, plan.task.terminal_mask(), strict=True) if t
    ]
    assert list(term.per_constraint) == terminal_names
    assert len(full.per_constraint) == len(plan.task.constraint_names) > len(terminal_names)
    assert term.per_constraint_step.shape == (len(terminal_names), plan.task.horizon + 1)
    np.testing.assert_allclose(
        term.per_constraint_step.max(axis=1), list(term.per_constraint.values())
    )
    assert np.all(term.per_step[:-1] == 0) and term.per_step[-1] == term.probability
    for name in terminal_names:  # the same samples: the terminal rows agree
        assert term.per_constraint[name] == full.per_constraint[name]
