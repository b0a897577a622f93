"""The JSON report files of `sdlcs verify --json` and `sdlcs check --json`: their schema.

Format ``"sdlcs-report/1"`` (verify): the run's settings and one record per plan, the
`Report.to_dict` summary followed by where the plan came from (``plan``, ``system``,
``method``, ``plan_status``, ``seed``). A record's ``terminal_violations`` (the samples that
violate a terminal-set constraint or fail an LCP, counted in the same pass: the
``violations`` of ``events="terminal"``) came later; files written before lack it, so a reader
of both takes it with ``record.get("terminal_violations")``. Format ``"sdlcs-check/1"``
(check): the checks file, the family-wise rule and bound, and one `CheckOutcome.to_dict` per
entry. The key order is part of the format: a file is written the same, byte for byte, for
the same results.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .._atomic import write_json_atomic
from .._options import EVENTS, FAMILYWISE, check_choice

if TYPE_CHECKING:
    from .._checks import CheckOutcome
    from .._plan import Plan
    from .._verify import Report

REPORT_FORMAT = "sdlcs-report/1"
CHECK_FORMAT = "sdlcs-check/1"


@dataclasses.dataclass(frozen=True)
class VerifyRecord:
    """One plan's line of a verify report file: the verification and its plan's provenance."""

    plan_file: str  # as given on the command line
    plan: Plan
    report: Report

    def to_dict(self) -> dict[str, Any]:
        rec = self.report.to_dict()
        rec.update(
            {
                "plan": self.plan_file,
                "system": self.plan.system.name,
                "method": self.plan.method,
                "plan_status": self.plan.status,
                "seed": self.report.seed,
            }
        )
        return rec


def verify_document(
    records: Sequence[VerifyRecord],
    *,
    samples: int,
    seed: int,
    confidence: float,
    events: str,
    contact_model: str = "exact",
) -> dict[str, Any]:
    """The ``sdlcs-report/1`` document of `records`, verified at these settings (a
    ``contact_model`` key only for a non-exact contact model: `sdlcs_jax.contact`).

    Raises:
        ValueError: a record verified at other settings than the document states.
    """
    from .. import __version__

    check_choice("events", events, EVENTS)
    for i, r in enumerate(records):
        got = (r.report.samples, r.report.seed, r.report.confidence, r.report.events)
        if got != (samples, seed, confidence, events):
            raise ValueError(
                f"results[{i}] ({r.plan_file}): verified at (samples, seed, confidence, "
                f"events) = {got}, not the report's {(samples, seed, confidence, events)}"
            )
    return {
        "format": REPORT_FORMAT,
        "sdlcs_version": __version__,
        "samples": samples,
        "seed": seed,
        "confidence": confidence,
        "events": events,
        **({} if contact_model == "exact" else {"contact_model": contact_model}),
        "results": [r.to_dict() for r in records],
    }


def check_document(
    checks_file: str | os.PathLike,
    outcomes: Sequence[CheckOutcome],
    *,
    familywise: str,
    family_error_bound: float,
) -> dict[str, Any]:
    """The ``sdlcs-check/1`` document of a checks file's outcomes."""
    from .. import __version__

    check_choice("familywise", familywise, FAMILYWISE)
    if not 0 <= family_error_bound <= 1:
        raise ValueError(
            f"family_error_bound: expected a number in [0, 1], got {family_error_bound}"
        )
    return {
        "format": CHECK_FORMAT,
        "sdlcs_version": __version__,
        "checks": str(checks_file),
        "familywise": familywise,
        "family_error_bound": family_error_bound,
        "results": [o.to_dict() for o in outcomes],
    }


def write_document(path: str | os.PathLike, document: dict[str, Any]) -> None:
    """Write a report document atomically (JSON, one-space indent, no NaN)."""
    write_json_atomic(path, document)
