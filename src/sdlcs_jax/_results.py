"""The verifier's results: `Report` (a fixed-sample verification) and `CheckResult` (a
sequential test), and what a plan promises (`planned_delta`, `NO_DELTA`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ._options import UNPROMISED_METHODS
from ._plan import Plan
from ._sequential import FAIL, INCONCLUSIVE, PASS

#: The verdict of a report whose plan promises no Delta.
NO_DELTA = "NO_DELTA"


def planned_delta(plan: Plan) -> float | None:
    """The violation probability `plan` promises: its task's Delta, or None (see above)."""
    return None if plan.method in UNPROMISED_METHODS else plan.task.delta


@dataclasses.dataclass(frozen=True)
class Report:
    r"""The verifier's findings for one plan (all rates are fractions of `samples`).

    Modes: a channel counts as "in contact" at a step when its realised $y \le \epsilon$, the
    plan's own definition ($z_0$ keeps $\bar y \le \epsilon - \zeta\psi$, $z_1$ keeps
    $\bar y \ge \epsilon + \eta\psi$). Where an LCP has several solutions (a sticking
    friction cone: $\lambda_+ = \lambda_-$ is free), the realised $y$ of the slack channels
    depends on the solver's choice among equivalent solutions, so a disagreement on those
    channels can be one of representation, not of motion: read `mode_agreement_per_channel`,
    or `mode_agreement_acting`, which leaves out every channel whose force does not enter the
    dynamics (a zero column of C: the slack, whose mode a sticking LCP leaves free).
    """

    samples: int
    violations: int
    # samples violating a terminal-set constraint or failing an LCP, counted in the same pass:
    # the `violations` of events="terminal" (what the paper judges ERM and CCC plans by)
    terminal_violations: int
    probability: float
    ci: tuple[float, float]  # Clopper-Pearson, two-sided at `confidence`
    wilson: tuple[float, float]
    confidence: float
    events: str
    planned_delta: float | None  # None: the plan's method promises no Delta (NO_DELTA)
    per_constraint: dict[str, float]  # counted constraints: violated at any step it applies
    per_step: np.ndarray  # (N+1,) a counted constraint violated at step k
    per_constraint_step: np.ndarray  # (counted constraints, N+1), rows as `per_constraint`
    lcp_failures: int  # samples with at least one failed LCP (counted as violations)
    failed_solves: int  # failed LCPs in all
    mode_agreement: float  # samples whose realised modes equal the plan's z at every step
    mode_agreement_per_channel: dict[str, float]  # the same, one channel at a time
    multiple_solution_lcps: int | None  # LCPs with more than one solution (None: unknown)
    replay_max_dev: float  # noise-free replay vs planned x-bar, max abs over steps/states
    replay_dev: np.ndarray  # (nx,) per state
    replay_violates: bool  # does the noise-free replay itself violate a counted constraint?
    seed: int
    solver: str
    devices: int
    wall_s: float
    compile_s: float  # XLA compilation in this call (runner, replay); 0.0: compiled before
    rollouts_per_s: float
    trajectories: np.ndarray | None = None  # (keep, N+1, nx)
    bands: dict[float, tuple[np.ndarray, np.ndarray]] | None = None
    # (N, nu) fraction of samples whose policy input was clipped at the bounds (a NaN input
    # is not: its sample fails, `lcp_failures`); None for an open-loop plan (its inputs
    # lie within the bounds: nothing to clip)
    saturation: np.ndarray | None = None
    contact_model: str = "exact"  # the simulator's contact model (`sdlcs_jax.contact`)
    # as mode_agreement, jointly over the channels whose force acts on the state only
    mode_agreement_acting: float | None = None
    mode_channels_left_out: tuple[str, ...] = ()  # the slacks left out of it
    rng: str = "threefry"  # the random-number generator (`_options.RNGS`)

    @property
    def verdict(self) -> str:
        """PASS if the interval lies below the planned Delta, FAIL if above, else INCONCLUSIVE.

        NO_DELTA for a plan whose method promises no violation probability (nominal, ERM,
        CCC): judge its estimate against your own bound, e.g. with `check(plan, delta=...)`.
        """
        if self.planned_delta is None:
            return NO_DELTA
        if self.ci[1] <= self.planned_delta:
            return PASS
        if self.ci[0] > self.planned_delta:
            return FAIL
        return INCONCLUSIVE

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible summary (no trajectories)."""
        return {
            "samples": self.samples,
            "violations": self.violations,
            # added to sdlcs-report/1 later: a reader of older files takes it with .get
            "terminal_violations": self.terminal_violations,
            "violation_probability": self.probability,
            "ci": list(self.ci),
            "wilson": list(self.wilson),
            "confidence": self.confidence,
            "events": self.events,
            "delta": self.planned_delta,
            "verdict": self.verdict,
            "per_constraint": dict(self.per_constraint),
            "per_step": self.per_step.tolist(),
            "lcp_failures": self.lcp_failures,
            "failed_solves": self.failed_solves,
            "mode_agreement": self.mode_agreement,
            "mode_agreement_per_channel": dict(self.mode_agreement_per_channel),
            "mode_agreement_acting": self.mode_agreement_acting,
            "mode_channels_left_out": list(self.mode_channels_left_out),
            "multiple_solution_lcps": self.multiple_solution_lcps,
            "nominal_replay_max_dev": self.replay_max_dev,
            "nominal_replay_dev": self.replay_dev.tolist(),
            "nominal_replay_violates": self.replay_violates,
            "seed": self.seed,
            "solver": self.solver,
            "devices": self.devices,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "rollouts_per_s": self.rollouts_per_s,
            # a feedback plan only: an open-loop plan's summary is as it always was
            **({} if self.saturation is None else {"saturation": self.saturation.tolist()}),
            # a non-exact contact model only: an exact-model summary is as it always was
            **({} if self.contact_model == "exact" else {"contact_model": self.contact_model}),
            # a non-default generator only: a threefry summary is as it always was
            **({} if self.rng == "threefry" else {"rng": self.rng}),
        }


@dataclasses.dataclass(frozen=True)
class CheckResult:
    r"""Outcome of the sequential test of $P(\text{violation}) \le \Delta$.

    `ci` is the confidence sequence's interval at the stopping time (`SequentialTest.interval`):
    each end is a one-sided bound at `confidence`, valid although the test stopped when it had
    decided; `probability` is k/n at that time, which the stopping biases away from `delta`.
    """

    verdict: str  # PASS, FAIL or INCONCLUSIVE (budget spent without a decision)
    delta: float
    confidence: float
    samples: int
    violations: int
    probability: float
    ci: tuple[float, float]
    looks: int  # looks taken, at the sample counts of `look_schedule(budget)`
    log_evidence: float
    threshold: float
    budget: int
    seed: int
    events: str
    wall_s: float
    rng: str = "threefry"  # the random-number generator (`_options.RNGS`)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["ci"] = list(self.ci)
        if self.rng == "threefry":  # a non-default generator only: as it always was
            del out["rng"]
        return out
