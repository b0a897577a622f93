"""What one plan's report page shows, as plain numbers: computed once, drawn and printed later.

Nothing here imports matplotlib. The intervals are the verifier's own (Clopper-Pearson at the
report's confidence), taken per step and per constraint from the exact integer counts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._plan import Plan
from .._probability import clopper_pearson
from .._sequential import FAIL, INCONCLUSIVE, PASS
from .._simulate import Trajectory, simulate
from .._verify import NO_DELTA, Report

#: The system models carry state names but no units; every axis says so instead of guessing.
NO_UNIT = "unit not stated"

#: The verdicts in the order the index lists them: what needs attention first.
VERDICT_ORDER = (FAIL, INCONCLUSIVE, PASS, NO_DELTA)


def quantity(name: str, unit: str | None = None) -> str:
    """An axis label: the quantity's name and its unit, or that the model states none."""
    return f"{name} [{unit or NO_UNIT}]"


@dataclasses.dataclass(frozen=True)
class Bound:
    """One chance-constraint row drawn on one state's panel: `state <= value` or `>= value`."""

    name: str
    state: int
    value: float
    upper: bool
    steps: np.ndarray  # the steps where the row applies


@dataclasses.dataclass(frozen=True)
class Rates:
    """Violation (or agreement) rates with their exact intervals, from integer counts."""

    counts: np.ndarray
    samples: int
    rate: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, counts, samples: int, confidence: float) -> Rates:
        counts = np.asarray(counts, dtype=np.int64)
        ci = [clopper_pearson(int(k), samples, confidence) for k in counts.ravel()]
        lo = np.array([c[0] for c in ci]).reshape(counts.shape)
        hi = np.array([c[1] for c in ci]).reshape(counts.shape)
        return cls(counts, samples, counts / samples, lo, hi)


@dataclasses.dataclass(frozen=True)
class PlanView:
    """Everything a plan's page shows; built by `plan_view`."""

    name: str
    source: str | None
    plan: Plan
    report: Report
    replay: Trajectory  # noise-free, nominal parameters, exact LCP (the reference simulator)
    contact_form: str
    bounds: tuple[Bound, ...]  # axis-aligned rows, drawn on their state's panel
    other_rows: tuple[int, ...]  # rows on several states: drawn on a panel of their own
    counted: np.ndarray  # (L, N+1): row l counts at step k under the report's events
    per_step: Rates  # (N+1,) any counted row violated at step k
    per_constraint_step: Rates  # (L, N+1)
    per_constraint: Rates  # (L,)
    modes: Rates  # (nc + 2,): each channel, the acting channels jointly, all jointly

    @property
    def mode_names(self) -> list[str]:
        """The rows of `modes`: each channel, the acting ones jointly, all jointly."""
        left_out = self.report.mode_channels_left_out
        acting = (
            f"acting channels jointly (without {', '.join(left_out)})"
            if left_out
            else "acting channels jointly (all act)"
        )
        return [*self.plan.system.contact_names, acting, "all channels jointly"]

    @property
    def steps(self) -> np.ndarray:
        return np.arange(self.plan.task.horizon + 1)


def contact_form(plan: Plan) -> str:
    """The MIQPCC's contact form ("paper" or "lcp"); the baselines are relaxed MPCCs."""
    form = plan.settings.get("contact")
    if form is not None:
        return str(form)
    return "mpcc" if plan.method in ("erm", "ccc") else "-"


def _counts(rate, samples: int) -> np.ndarray:
    """The verifier's integer counts back from its rates (count / samples, exact in float64)."""
    return np.rint(np.asarray(rate, dtype=np.float64) * samples).astype(np.int64)


def plan_view(name: str, plan: Plan, report: Report, source: str | None = None) -> PlanView:
    """Collect what the page of `plan` shows; `report` must come from `verify(..., keep=K)`."""
    if report.trajectories is None or report.bands is None:
        raise ValueError(
            f"{name}: the report has no sampled trajectories; verify with "
            "sdlcs_jax.verify(plan, samples, **sdlcs_jax.report_sampling(samples))"
        )
    task, n = plan.task, report.samples
    G, b, _, active = task.constraint_arrays()
    counted = active & (task.terminal_mask()[:, None] if report.events == "terminal" else True)
    bounds, other = [], []
    for l, c in enumerate(task.constraints):
        nz = np.flatnonzero(G[l])
        if nz.size == 1:
            i = int(nz[0])
            bounds.append(Bound(c.name, i, b[l] / G[l, i], G[l, i] > 0, np.flatnonzero(active[l])))
        else:
            other.append(l)
    channels = list(plan.system.contact_names)
    agree = [report.mode_agreement_per_channel[c] for c in channels]
    acting = report.mode_agreement_acting
    agree += [report.mode_agreement if acting is None else acting, report.mode_agreement]
    per_constraint = [report.per_constraint[c] for c in task.constraint_names]
    conf = report.confidence
    return PlanView(
        name=name,
        source=source,
        plan=plan,
        report=report,
        replay=simulate(plan.system, plan.task.x0, plan.u, epsilon=plan.task.epsilon),
        contact_form=contact_form(plan),
        bounds=tuple(bounds),
        other_rows=tuple(other),
        counted=counted,
        per_step=Rates.of(_counts(report.per_step, n), n, conf),
        per_constraint_step=Rates.of(_counts(report.per_constraint_step, n), n, conf),
        per_constraint=Rates.of(_counts(per_constraint, n), n, conf),
        modes=Rates.of(_counts(agree, n), n, conf),
    )


def sort_key(view: PlanView, position: int) -> tuple[int, int]:
    """FAILs first, then INCONCLUSIVE, PASS, NO_DELTA; the given order within each."""
    return (VERDICT_ORDER.index(view.report.verdict), position)
