"""`sdlcs_jax.testing.assert_violation_probability`: the pytest helper for users' own CI."""

import re
import tomllib
from pathlib import Path

import pytest

from sdlcs_jax import check, load_plan
from sdlcs_jax.testing import assert_violation_probability

VERIFY = Path(__file__).parents[1] / "verify"
CHECKS = {c["plan"]: c for c in tomllib.loads((VERIFY / "checks.toml").read_text())["check"]}
PASSING = "plans/sliding_box_miqpcc_d0.5.json"  # measured P ~ 0.03 against Delta = 0.5


def _noted_interval(entry) -> tuple[float, float]:
    """The interval that checks.toml's note quotes (the check's own, at 3 significant digits)."""
    m = re.search(r"P in \[([0-9.e-]+), ([0-9.e-]+)\]", entry["note"])
    return float(m.group(1)), float(m.group(2))


@pytest.fixture(scope="module")
def plan():
    assert CHECKS[PASSING]["expect"] == "PASS" and "delta" not in CHECKS[PASSING]
    return load_plan(VERIFY / PASSING)


def test_pass_returns_the_result(plan):
    result = assert_violation_probability(plan, max_samples=50_000)
    assert result.verdict == "PASS" and result.delta == plan.task.delta == 0.5
    assert result.samples <= 50_000 and result.probability == result.violations / result.samples
    # the same samples and interval as when checks.toml was written (it decided at the first
    # look then too, within the larger budget of the file)
    assert result.ci == pytest.approx(_noted_interval(CHECKS[PASSING]), rel=5e-3)
    assert result.ci[0] <= result.probability <= result.ci[1] < result.delta
    # a thin wrapper: the same decision as the sequential check it is built on
    ref = check(plan, max_samples=50_000, progress=False)
    assert (ref.verdict, ref.samples, ref.violations) == (
        result.verdict,
        result.samples,
        result.violations,
    )


def test_fail_raises_with_a_helpful_message(plan):
    # P ~ 0.03 is far above 0.001: the test decides FAIL within the first chunk
    with pytest.raises(AssertionError) as exc:
        assert_violation_probability(plan, delta=0.001, max_samples=50_000)
    message = str(exc.value)
    ref = check(plan, 0.001, max_samples=50_000, progress=False)
    assert ref.verdict == "FAIL"
    assert message.startswith(
        "sliding_box (miqpcc): P(violation) <= 0.001 not shown at 95% confidence: verdict FAIL "
        f"after {ref.samples:,} samples and {ref.looks} looks ({ref.violations:,} violations; "
        f"P in [{ref.ci[0]:.4g}, {ref.ci[1]:.4g}]"
    )
    assert ref.ci[0] > 0.001


def test_inconclusive_raises_unless_allowed(plan):
    # Delta = 0.03 is within the sampling error of P ~ 0.03 at 2000 samples: no decision
    with pytest.raises(AssertionError, match=r"verdict INCONCLUSIVE after 2,000 samples"):
        assert_violation_probability(plan, delta=0.03, max_samples=2000)
    result = assert_violation_probability(
        plan, delta=0.03, max_samples=2000, allow_inconclusive=True
    )
    assert result.verdict == "INCONCLUSIVE" and result.samples == result.budget == 2000
    # allow_inconclusive does not turn a FAIL into a pass
    with pytest.raises(AssertionError, match="verdict FAIL"):
        assert_violation_probability(plan, delta=0.001, max_samples=2000, allow_inconclusive=True)


def test_confidence_and_seed_reach_the_check(plan):
    a = assert_violation_probability(plan, confidence=0.99, seed=3, max_samples=50_000)
    b = check(plan, confidence=0.99, seed=3, max_samples=50_000, progress=False)
    assert a.confidence == 0.99 and (a.samples, a.violations) == (b.samples, b.violations)
    c = assert_violation_probability(plan, confidence=0.99, seed=4, max_samples=50_000)
    assert c.violations != a.violations  # another seed, other samples
