"""The JSON report files of `sdlcs verify --json` and `sdlcs check --json`, byte for byte.

tests/golden/ holds both files as the CLI wrote them before their schema moved out of the CLI
(`sdlcs_jax._report._records`), for fixed seeds, with the fields that vary from run to run
(timings, device count, version) masked in both. One deliberate change since: each verify
record gained `mode_agreement_acting` and `mode_channels_left_out` (issue 19's mode-agreement
fix), inserted after `mode_agreement_per_channel`; and the noise-free replay's deviations
moved in their last digits (<= 1e-15 here) when the replay became the verifier's own JAX
rollout (issue 13) instead of the numpy reference simulator; and each verify record gained
`terminal_violations` after `violations` (the same pass's terminal-set count, which `Report`
had and its summary left out; the two values in the golden are forced by its other counts: the
dual plan violates its terminal row x1_N_upper in every sample, the box plan nothing). Every
other byte is as the old
CLI wrote it.
"""

import dataclasses
import json
import re
import shutil
from pathlib import Path

import pytest

from sdlcs_jax._cli import main
from sdlcs_jax._report import VerifyRecord, verify_document

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
PLANS = ("sliding_box_miqpcc_lcp_d0.1.json", "dual_manipulators_nominal.json")
CHECKS = """\
[[check]]
plan = "plans/sliding_box_miqpcc_lcp_d0.1.json"
max_samples = 3000
expect = "INCONCLUSIVE"
[[check]]
plan = "plans/dual_manipulators_nominal.json"
delta = 0.2
max_samples = 3000
seed = 3
expect = "PASS"
note = "n"
"""
VARYING = re.compile(
    r'^(\s*"(?:wall_s|compile_s|rollouts_per_s|devices|sdlcs_version)": ).*?(,?)$', re.M
)


def _masked(text: str) -> str:
    return VARYING.sub(r'\1"MASKED"\2', text)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    work = tmp_path_factory.mktemp("records")
    (work / "plans").mkdir()
    for name in PLANS:
        shutil.copy(ROOT / "verify" / "plans" / name, work / "plans" / name)
    (work / "checks.toml").write_text(CHECKS)
    mp = pytest.MonkeyPatch()
    mp.chdir(work)  # the files name the plans as given: relative paths, the same every run
    try:
        argv = ["verify", "plans", "--samples", "3000", "--seed", "7", "--quiet"]
        assert main([*argv, "--json", "verify.json"]) == 0
        assert main(["check", "checks.toml", "--quiet", "--json", "check.json"]) == 1
    finally:
        mp.undo()
    return work


@pytest.mark.parametrize("name, golden", [("verify", "verify_report"), ("check", "check_report")])
def test_report_files_byte_identical_to_golden(written, name, golden):
    """Catches: a field renamed, dropped, added or moved (the key order is the format), another
    indent or separator, a number written differently (repr vs rounding), the record's plan
    path resolved instead of as given."""
    got = (written / f"{name}.json").read_text()
    assert VARYING.search(got)  # the mask has something to mask: the regex matches the file
    assert _masked(got) == (GOLDEN / f"{golden}.json").read_text()


def test_verify_document_refuses_a_record_of_other_settings(written):
    """Catches: a document whose header (samples, seed) does not describe its records."""
    from sdlcs_jax import load_plan, verify

    plan = load_plan(written / "plans" / PLANS[0])
    report = verify(plan, 1000, 7, progress=False)
    rec = VerifyRecord("p.json", plan, report)
    doc = verify_document([rec], samples=1000, seed=7, confidence=0.95, events="all")
    assert doc["results"][0]["plan"] == "p.json" and doc["results"][0]["seed"] == 7
    json.dumps(doc, allow_nan=False)
    with pytest.raises(ValueError, match=r"results\[0\] \(p.json\).*samples"):
        verify_document([rec], samples=2000, seed=7, confidence=0.95, events="all")
    other = VerifyRecord("p.json", plan, dataclasses.replace(report, seed=8))
    with pytest.raises(ValueError, match="seed"):
        verify_document([other], samples=1000, seed=7, confidence=0.95, events="all")


def test_a_record_carries_the_terminal_count_of_the_same_pass():
    """A verify record's `terminal_violations` is the `violations` of events="terminal" on the
    same seed, and the analytic 5 % of its only terminal row, on a plan whose running row fails
    about half the samples (so it is not the all-constraints count); the other keys are those
    of the files written before it (`.get` reads both). Catches: the key missing, holding
    `violations`, or counted on the other events."""
    import numpy as np
    from helpers import SYSTEM, N, U, analytic_moments, task_with
    from scipy.stats import norm

    import sdlcs_jax as sj

    means, covs = analytic_moments()
    running = sj.upper(0, means[2, 0], 2, 0.1, "running", "x1_run")  # P(fail) = 1/2 at k = 2
    b = means[N, 0] + np.sqrt(covs[N, 0, 0]) * norm.ppf(0.95)  # P(fail) = 0.05 at k = N
    plan = sj.plan_from_inputs(
        SYSTEM, task_with([running, sj.upper(0, b, 2, 0.1, "terminal", "x1_N")]), U
    )
    n = 20_000
    full = sj.verify(plan, n, seed=1, progress=False)
    term = sj.verify(plan, n, seed=1, events="terminal", progress=False)
    doc = verify_document(
        [VerifyRecord("p.json", plan, full)], samples=n, seed=1, confidence=0.95, events="all"
    )
    rec = json.loads(json.dumps(doc, allow_nan=False))["results"][0]
    assert rec["terminal_violations"] == term.violations
    assert abs(term.violations / n - 0.05) < 4 * np.sqrt(0.05 * 0.95 / n)
    assert rec["violations"] > 0.4 * n > rec["terminal_violations"]
    old = json.loads((GOLDEN / "verify_report.json").read_text())["results"][0]
    assert [k for k in rec if k != "terminal_violations"] == [
        k for k in old if k != "terminal_violations"
    ]
