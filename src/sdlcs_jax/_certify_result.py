"""What `certify` returns: `CertifyResult`, with one `Iteration` per planner run."""

from __future__ import annotations

import dataclasses
from typing import Any

from ._certificate import Certificate
from ._plan import Plan


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One planner run of the loop and its calibration (`probability` on `seed`)."""

    scale: float
    seed: int
    objective: float | None  # None: the planner found no plan at this scale
    probability: float | None
    accepted: bool
    modes_changed: int | None
    status: str
    seconds: float
    how: str = "uniform"  # "uniform", "modes", "miqp from modes", "miqp", "same plan"
    predicted_scale: float | None = None  # the prediction that proposed this scale

    def record(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class CertifyResult:
    """What `certify` returns.

    Arguments:
        plan: the plan kept (with its certificate where certified, else without one).
        certificate: the certificate of `plan` (PASS or not).
        uniform: the paper's plan (uniform split) the loop started from.
        history: every planner run with its calibration.
        stop_reason: "converged", "repeat" or "iteration_limit".
        wall_s: seconds in all (planner runs, calibration and certificate).
    """

    plan: Plan
    certificate: Certificate
    uniform: Plan
    history: tuple[Iteration, ...]
    stop_reason: str
    wall_s: float

    @property
    def certified(self) -> bool:
        return self.certificate.certified
