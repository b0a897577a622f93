"""Helpers for users' own test suites: gate CI on a plan's violation probability.

>>> from sdlcs_jax.testing import assert_violation_probability
>>> assert_violation_probability(plan, delta=0.1)          # doctest: +SKIP
"""

from __future__ import annotations

from ._plan import Plan
from ._verify import CheckResult, check


def assert_violation_probability(
    plan: Plan,
    delta: float | None = None,
    confidence: float = 0.95,
    *,
    max_samples: int = 1_000_000,
    seed: int = 0,
    events: str = "all",
    allow_inconclusive: bool = False,
) -> CheckResult:
    r"""Assert $P(\text{violation}) \le \Delta$ by the sequential test of `sdlcs_jax.check`.

    Passes when the test decides PASS; raises `AssertionError` on FAIL, and on INCONCLUSIVE
    unless `allow_inconclusive`. A PASS is wrong with probability at most `1 - confidence`.

    Arguments:
        plan: the plan under test.
        delta: the bound (default: the plan's own Delta).
        confidence: 1 - the error probability of the decision.
        max_samples: sample budget of the sequential test.
        seed: Monte Carlo seed (fixed: the test is deterministic).
        events: "all" or "terminal".
        allow_inconclusive: accept a budget spent without a decision.

    Returns:
        The `CheckResult`.
    """
    result = check(
        plan,
        delta,
        confidence=confidence,
        max_samples=max_samples,
        seed=seed,
        events=events,
        progress=False,
    )
    if result.verdict == "PASS" or (allow_inconclusive and result.verdict == "INCONCLUSIVE"):
        return result
    raise AssertionError(
        f"{plan.system.name} ({plan.method}): P(violation) <= {result.delta:g} not shown at "
        f"{confidence:.0%} confidence: verdict {result.verdict} after {result.samples:,} samples "
        f"and {result.looks} looks ({result.violations:,} violations; P in "
        f"[{result.ci[0]:.4g}, {result.ci[1]:.4g}], the confidence sequence at the stop)"
    )
