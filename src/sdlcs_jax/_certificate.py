r"""`Certificate`: a plan's Monte Carlo bound on its violation probability, as data.

A certificate says: the plan was verified on `samples` exact-LCP rollouts drawn with `seed`
(never used while the plan was made: the calibration seeds are listed and disjoint from it),
`violations` of them violated a counted constraint, and the one-sided upper confidence bound
`interval[1]` at `confidence` is at most `delta`: verdict PASS (certified).

**Guarantee (method "clopper_pearson").** The plan is a function of the calibration samples
only; the certificate's samples are independent of them (an independent seed), so given the
plan they are i.i.d. Bernoulli($p$) with $p$ the plan's true violation probability. The
Clopper-Pearson interval $[L, U]$ at level $c$ (`sdlcs_jax.clopper_pearson`) then has
$\Pr(p \le U) \ge 1 - (1 - c)/2$ for every $p$ (it inverts an exact one-sided binomial test):
a PASS ($U \le \Delta$) is wrong with probability at most $(1 - c)/2$, whatever the plan.
Selecting among several plans on the certificate's samples, or re-drawing the certificate
seed until a PASS appears, voids this; `certify` does neither.

**Method "sequential".** The sequential check (`sdlcs_jax.check`, `SequentialTest`) on the
certificate seed; a PASS is wrong with probability at most $1 - c$ at any stopping time.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, get_args

from ._probability import clopper_pearson

__all__ = ["CERTIFICATE_METHODS", "Certificate", "CertificateMethod"]

CertificateMethod = Literal["clopper_pearson", "sequential"]
CERTIFICATE_METHODS: tuple[CertificateMethod, ...] = get_args(CertificateMethod)
VERDICTS = ("PASS", "FAIL", "INCONCLUSIVE")

# the interval stored is the one recomputed from the counts (shortest repr round-trips)
_INTERVAL_RTOL = 1e-9


@dataclasses.dataclass(frozen=True)
class Certificate:
    r"""A Monte Carlo certificate of $P(\text{violation}) \le \Delta$ (see the module docstring).

    Arguments:
        method: "clopper_pearson" (a fixed sample count) or "sequential" (`check`).
        samples: rollouts drawn with `seed` (for "sequential": the samples it used).
        seed: the certificate seed (`verify(plan, samples, seed)` replays the same samples).
        violations: samples that violated a counted constraint.
        interval: `(lower, upper)`: the two-sided Clopper-Pearson interval at `confidence`
            ("clopper_pearson") or the confidence sequence at the stopping time ("sequential").
        confidence: the interval's level.
        delta: the bound certified (the task's Delta).
        verdict: "PASS" (certified: upper <= delta), "FAIL" or "INCONCLUSIVE".
        calibration_seeds: the seeds of every sample used to make the plan (disjoint from
            `seed`).
        calibration_samples: samples per calibration seed.
        iterations: the loop's steps: every calibrated plan (the uniform one included) and
            every re-plan that found no plan (`CertifyResult.history`).
        stop_reason: why the loop stopped ("converged", "iteration_limit", ...).
        budget: the sequential check's sample budget (None for "clopper_pearson").
    """

    method: CertificateMethod
    samples: int
    seed: int
    violations: int
    interval: tuple[float, float]
    confidence: float
    delta: float
    verdict: str
    calibration_seeds: tuple[int, ...]
    calibration_samples: int
    iterations: int
    stop_reason: str
    budget: int | None = None

    def __post_init__(self):
        object.__setattr__(self, "interval", tuple(float(v) for v in self.interval))
        object.__setattr__(self, "calibration_seeds", tuple(int(s) for s in self.calibration_seeds))

    @property
    def certified(self) -> bool:
        return self.verdict == "PASS"

    @property
    def probability(self) -> float:
        return self.violations / self.samples

    def check(self, delta: float, owner: str = "certificate") -> None:
        """Raise `ValueError` naming `<owner>.<field>` unless the certificate is consistent:
        its counts, its interval (recomputed for "clopper_pearson"), its verdict, its delta
        (= the task's) and a seed outside the calibration seeds."""
        if self.method not in CERTIFICATE_METHODS:
            raise ValueError(
                f"{owner}.method: expected one of {CERTIFICATE_METHODS}, got {self.method!r}"
            )
        for name in ("samples", "seed", "violations", "calibration_samples", "iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{owner}.{name}: expected a non-negative integer, got {v!r}")
        if self.samples < 1:
            raise ValueError(f"{owner}.samples: expected a positive integer, got {self.samples}")
        if self.violations > self.samples:
            raise ValueError(
                f"{owner}.violations: expected at most samples = {self.samples}, "
                f"got {self.violations}"
            )
        if not 0 < self.confidence < 1:
            raise ValueError(
                f"{owner}.confidence: expected a number in (0, 1), got {self.confidence!r}"
            )
        if not math.isclose(self.delta, delta, rel_tol=1e-12):
            raise ValueError(
                f"{owner}.delta: expected the task's Delta = {delta!r}, got {self.delta!r}"
            )
        if self.seed in self.calibration_seeds:
            raise ValueError(
                f"{owner}.seed: the certificate seed {self.seed} is one of the calibration seeds "
                f"{list(self.calibration_seeds)} (selection and certificate must not share samples)"
            )
        lo, hi = self.interval
        if not 0 <= lo <= hi <= 1:
            raise ValueError(
                f"{owner}.interval: expected 0 <= lower <= upper <= 1, got {self.interval}"
            )
        if self.method == "clopper_pearson":
            ref = clopper_pearson(self.violations, self.samples, self.confidence)
            if not all(
                math.isclose(a, b, rel_tol=_INTERVAL_RTOL, abs_tol=1e-15)
                for a, b in zip(ref, self.interval, strict=True)
            ):
                raise ValueError(
                    f"{owner}.interval: expected the Clopper-Pearson interval of "
                    f"{self.violations} in {self.samples} at {self.confidence:g}, {ref}, "
                    f"got {self.interval}"
                )
            expected = "PASS" if hi <= self.delta else "FAIL"
            if self.verdict != expected:
                raise ValueError(
                    f"{owner}.verdict: expected {expected!r} (upper bound {hi:.6g} vs Delta "
                    f"{self.delta:g}), got {self.verdict!r}"
                )
        else:
            if self.verdict not in VERDICTS:
                raise ValueError(
                    f"{owner}.verdict: expected one of {VERDICTS}, got {self.verdict!r}"
                )
            if self.verdict == "PASS" and hi > self.delta:
                raise ValueError(
                    f"{owner}.verdict: PASS with upper bound {hi:.6g} > Delta {self.delta:g}"
                )
            if self.budget is None or self.budget < self.samples:
                raise ValueError(
                    f"{owner}.budget: expected the sequential budget "
                    f"(>= samples = {self.samples}), "
                    f"got {self.budget!r}"
                )

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["interval"] = list(self.interval)
        out["calibration_seeds"] = list(self.calibration_seeds)
        return out


#: The certificate's fields in a plan file, in order.
CERTIFICATE_FIELDS = (
    "method",
    "samples",
    "seed",
    "violations",
    "interval",
    "confidence",
    "delta",
    "verdict",
    "calibration_seeds",
    "calibration_samples",
    "iterations",
    "stop_reason",
    "budget",
)
