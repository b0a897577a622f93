"""Running a certificate's samples: `issue_certificate` verifies a plan once on the
certificate seed (`certify`'s last step), `recheck` re-runs a stored certificate's samples.
The guarantee each method gives is stated in `_certificate`'s docstring."""

from __future__ import annotations

from typing import Any

from ._certificate import Certificate, CertificateMethod
from ._plan import Plan
from ._probability import clopper_pearson


def issue_certificate(
    plan: Plan,
    method: CertificateMethod,
    samples: int,
    seed: int,
    confidence: float,
    calibration_seeds: list[int],
    calibration_samples: int,
    iterations: int,
    stop: str,
) -> Certificate:
    """Verify `plan` once on the certificate seed (the only use of those samples)."""
    from ._verify import check, verify

    common: dict[str, Any] = dict(
        seed=int(seed),
        confidence=float(confidence),
        delta=float(plan.task.delta),
        calibration_seeds=tuple(calibration_seeds),
        calibration_samples=int(calibration_samples),
        iterations=int(iterations),
        stop_reason=stop,
    )
    if method == "clopper_pearson":
        rep = verify(plan, samples, seed=seed, confidence=confidence)
        lo, hi = clopper_pearson(rep.violations, rep.samples, confidence)
        return Certificate(
            method=method,
            samples=rep.samples,
            violations=rep.violations,
            interval=(lo, hi),
            verdict="PASS" if hi <= plan.task.delta else "FAIL",
            **common,
        )
    res = check(plan, confidence=confidence, max_samples=samples, seed=seed)
    return Certificate(
        method=method,
        samples=res.samples,
        violations=res.violations,
        interval=res.ci,
        verdict=res.verdict,
        budget=samples,
        **common,
    )


def recheck(plan: Plan) -> tuple[bool, str]:
    """Re-run a certificate's own samples: `(same counts and verdict, message)`."""
    cert = plan.certificate
    if cert is None:
        return False, "the plan has no certificate"
    from ._verify import check, verify

    if cert.method == "clopper_pearson":
        rep = verify(plan, cert.samples, seed=cert.seed, confidence=cert.confidence)
        n, k = rep.samples, rep.violations
    else:
        res = check(
            plan,
            confidence=cert.confidence,
            max_samples=cert.budget or cert.samples,
            seed=cert.seed,
        )
        n, k = res.samples, res.violations
    same = n == cert.samples and k == cert.violations
    msg = (
        f"certificate re-checked: {k} violations in {n} samples (seed {cert.seed}), "
        f"{'as recorded' if same else f'recorded {cert.violations} in {cert.samples}: MISMATCH'}"
    )
    return same, msg
