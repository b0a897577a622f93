r"""The MIQP planners: `MIQPCC` (the paper's) and `Nominal` (the same problem without
uncertainty), their one settings object `MIQPSettings`, and the functions `plan_miqpcc` and
`plan_nominal`.

Nothing here imports cvxpy: `plan` loads the solver layers (`sdlcs_jax.planners.miqp`).
"""

from __future__ import annotations

import dataclasses
import inspect
import signal
import sys
from collections.abc import Callable
from typing import Any, ClassVar

import equinox as eqx
import numpy as np

from .._allocation import RiskAllocation
from .._lcs import SDLCS
from .._options import (
    BRANCHINGS,
    CONTACT_FORMS,
    FEEDBACK_FORCES,
    FEEDBACK_MODES,
    FIRST_POINTS,
    FORMULATIONS,
    MODE_COUNTS,
    RACE_RUNS,
    SIGMA_X_MODES,
    Branching,
    Contact,
    Feedback,
    FeedbackForces,
    FirstPoint,
    Formulation,
    Method,
    ModeCounts,
    RaceRun,
    SigmaX,
    check_choice,
)
from .._plan import Plan
from .._task import Task
from ._interface import AbstractPlanner

__all__ = ["MIQPCC", "MIQPSettings", "Nominal", "plan_miqpcc", "plan_nominal"]


class MIQPSettings(eqx.Module):
    r"""How to solve one MIQP: the solver, its limits, the bound tightening, the warm start,
    the contact form and the polish. Validated when made; every MIQP planner holds one.

    Arguments:
        solver: a cvxpy MIQP solver ("SCIP", default; "GUROBI", "CPLEX", ... if installed).
        time_limit: solver seconds in all (None: no limit); at the limit the best point found
            is returned with its gap (status "time_limit"), or `NoIncumbentError` if none.
        mip_gap: the relative gap at which the solver stops (status "optimal").
        tighten: replace the constant big-M by valid per-(k, i) bounds from the LP relaxation
            (same optimum, tighter relaxation); False keeps the paper's constant M.
        tighten_rounds: LP rounds of the tightening.
        warm_start: True: a first solve of at most `warm_start_time` seconds; if it does not
            prove optimality, its incumbent's cost bounds the inputs of every optimum
            ($u_k^\top R u_k \le J$), the big-M is tightened again and a second solve starts
            from the incumbent. A `Plan`: its point (where feasible here) is the incumbent.
            False: one solve.
        warm_start_time: seconds of the first solve.
        first_point: where the first incumbent of `warm_start=True` comes from: "solver"
            (default: the first solve above), "erm" (no MIP solver: the contact modes of
            the ERM NLP, the convex QP with those modes fixed and a local search over single
            mode flips guided by that QP's multipliers, until a single-flip local optimum or
            `first_point_time` seconds; the solver's first solve where that finds no
            feasible point) or "nominal" (the same, seeded by the noise-free NLP's modes,
            ERM's where those are infeasible). Same optimum, found sooner on the box and the
            dual manipulators (docs/planner.md).
        first_point_time: the most seconds of the local search of "erm" / "nominal".
        conflict_cuts: add the conflict inequalities $\ell_a + \ell_b \le 1$ of the mode
            pairs whose LP relaxation is infeasible with both fixed (SCIP only;
            `planners/miqp/_conflicts.py`). Valid: the same optimum.
        formulation: "big_m" (default, the paper's) or "hull": the big-M rows plus, per
            step, the convex hull of the step's contact modes and the perspective of its
            cost (`planners/miqp/_hull.py`). Same optimum; a tighter relaxation (the sliding
            box's root bound goes from 0 to within 0.2 % of the optimum, docs/planner.md).
            "auto": "hull" where the contact rows do not depend on the states ($D = 0$, the
            sliding box), else "big_m" (`miqp._hull.auto_formulation`).
        mode_counts: add an integer $n_i = \sum_k z_{k,i}$ per channel for the solver to
            branch on (exact). With SCIP it also turns SCIP's presolve off
            (`presolving/maxrounds` 0, unless `options` set it): the presolve
            multi-aggregates the count away. docs/planner.md measures it. "auto": the
            counts where the formulation taken is the hull (whose relaxation bounds them).
        branching: SCIP's order of branching on the modes: "scip" (default, SCIP's own) or
            "state_first": the modes of the channels whose gap depends on the state (the
            rows of $D$ that are not zero: the dual manipulators' arm contacts) get branching
            priority 1, the others 0 (SCIP picks among the fractional modes of the highest
            priority by its own scores). Exact: only the search order changes. SCIP only.
            Measured on the dual manipulators in docs/planner.md.
        contact: "paper" (contact keeps $\bar y \in [\zeta\psi, \epsilon - \zeta\psi]$) or
            "lcp" (contact keeps $\bar y = 0$, what the exact LCP gives noise-free, so that the
            noise-free replay follows the plan; the contact mode's chance constraint is
            dropped, the no-contact mode keeps its margin).
        polish: a QP solver that re-solves the final mode sequence's QP (an exactly feasible
            point; big-M rows leak within the MIP solver's integrality tolerance); None keeps
            the MIP solver's point.
        verbose: the solver's log.
        allocation: the risk of every chance constraint per step, and optional back-offs
            (`sdlcs_jax.RiskAllocation`); None (default) is the paper's uniform Boole split.
            A plan made with any other allocation records it (`Plan.risk_allocation`).
        options: passed to `cvxpy.Problem.solve` (e.g. `{"scip_params": {...}}`).
        threads: SCIP's threads: 1 (default) runs `optimize`; 2 or more run SCIP's
            concurrent solve (`solveConcurrent`: that many differently set SCIP solvers race
            on copies of the problem and the first to finish wins; the other solvers ignore
            it). Same optimum where both are proven (docs/planner.md measures the time).
            After a concurrent solve SCIP's dual bound read back can be stale: where it does
            not prove `mip_gap` the status is "gap_unverified", not "optimal".
        progress: called while SCIP solves with a `miqp.Progress` (seconds since the solve
            began, the best incumbent cost and dual bound of all stages so far, their gap)
            at each new incumbent and about every half second, and at each improvement of a
            `first_point`; `Progress.has_incumbent` is False (incumbent inf) only while no
            point is known yet. None: nothing (the other solvers ignore it).
        race: None (default: one solve) or two or more named runs (`RACE_RUNS`, e.g.
            `("erm", "nominal")`), each solving this MIQP in its own process with its own
            first point and SCIP settings; the first proof stops the others
            (`planners/miqp/_race.py`). The plan is the cheapest point of all runs, its
            bound the best of their bounds, "optimal" only where that gap is at most
            `mip_gap`; `settings["race"]` records each run. SCIP only, `threads=1` per run;
            each child pays a fresh process's start (imports, JAX compiles: a few seconds).
            POSIX only (the children are stopped and killed by signals; refused on Windows).
            Races may run from several threads at once (each reserves its own workers).
            `progress` is called once some run has an incumbent, with the best incumbent
            and bound of all runs.
    """

    solver: str = "SCIP"
    time_limit: float | None = None
    mip_gap: float = 1e-4
    tighten: bool = True
    tighten_rounds: int = 2
    warm_start: bool | Plan = True
    warm_start_time: float = 0.25
    first_point: FirstPoint = "solver"
    first_point_time: float = 1.0
    conflict_cuts: bool = False
    formulation: Formulation = "big_m"
    mode_counts: ModeCounts = False
    branching: Branching = "scip"
    contact: Contact = "paper"
    polish: str | None = "CLARABEL"
    verbose: bool = False
    allocation: RiskAllocation | None = None
    options: dict[str, Any] = eqx.field(default_factory=dict, converter=dict)
    progress: Callable[[Any], None] | None = None
    threads: int = 1
    race: tuple[RaceRun, ...] | None = eqx.field(
        default=None, converter=lambda r: None if r is None else tuple(r)
    )

    def __check_init__(self):
        if self.race is not None:
            self._check_race()
        if isinstance(self.threads, bool) or not isinstance(self.threads, (int, np.integer)):
            raise TypeError(f"threads: expected a positive integer, got {self.threads!r}")
        if self.threads < 1:
            raise ValueError(f"threads: expected a positive integer, got {self.threads!r}")
        if self.threads != 1 and str(self.solver).upper() != "SCIP":
            raise ValueError(
                f"threads: SCIP's concurrent solve only; expected 1 with solver "
                f"{self.solver!r} (set that solver's own threads in `options`)"
            )
        check_choice("contact", self.contact, CONTACT_FORMS)
        check_choice("first_point", self.first_point, FIRST_POINTS)
        check_choice("formulation", self.formulation, FORMULATIONS)
        check_choice("branching", self.branching, BRANCHINGS)
        if self.branching != "scip" and str(self.solver).upper() != "SCIP":  # else ignored
            raise ValueError(
                f"branching: {self.branching!r} is SCIP only (branching priorities); expected "
                f"'scip' with solver {self.solver!r}"
            )
        if not isinstance(self.mode_counts, (bool, np.bool_, str)):  # 0 / 1 would pass the check
            raise TypeError(f"mode_counts: expected one of {MODE_COUNTS}, got {self.mode_counts!r}")
        check_choice("mode_counts", self.mode_counts, MODE_COUNTS)
        if not self.first_point_time >= 0:
            raise ValueError(
                f"first_point_time: expected a non-negative number of seconds, got "
                f"{self.first_point_time!r}"
            )
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(
                f"time_limit: expected a positive number of seconds, got {self.time_limit!r}"
            )
        if not 0 <= self.mip_gap < 1:
            raise ValueError(f"mip_gap: expected a relative gap in [0, 1), got {self.mip_gap!r}")
        if self.allocation is not None and not isinstance(self.allocation, RiskAllocation):
            raise TypeError(
                f"allocation: expected a RiskAllocation or None, got {type(self.allocation)}"
            )
        if not isinstance(self.warm_start, (bool, Plan)):
            raise TypeError(
                f"warm_start: expected True, False or a Plan, got {type(self.warm_start)}"
            )

    def _check_race(self) -> None:
        race = self.race or ()
        for run in race:
            check_choice("race", run, RACE_RUNS)
        if len(race) < 2 or len(set(race)) != len(race):
            raise ValueError(
                f"race: expected two or more different runs of {RACE_RUNS}, got {race!r}"
            )
        if str(self.solver).upper() != "SCIP" or self.threads != 1:
            raise ValueError(
                "race: SCIP runs with threads=1 each; expected solver 'SCIP', threads 1"
            )
        if isinstance(self.warm_start, Plan):
            raise ValueError("race: a Plan as warm_start is not supported; give warm_start=True")
        missing = [name for name in ("SIGKILL", "pthread_sigmask") if not hasattr(signal, name)]
        if missing:  # Windows: the race stops and kills its processes by POSIX signals
            raise ValueError(
                f"race: needs POSIX signals (missing on this platform, {sys.platform}: "
                f"signal.{' and signal.'.join(missing)}); plan without race, e.g. "
                "first_point='erm'"
            )


#: The keyword names of `MIQPSettings` (the rest of a `plan_miqpcc` call goes to `options`).
_SETTING_NAMES = tuple(f.name for f in dataclasses.fields(MIQPSettings) if f.name != "options")


def _solve_settings(
    settings: MIQPSettings | None, keywords: dict[str, Any], owner: str
) -> MIQPSettings:
    if settings is None:
        return MIQPSettings(**keywords)
    if keywords:
        raise TypeError(f"{owner}: give the settings as `settings` or as keywords, not both")
    return settings


class MIQPCC(AbstractPlanner):
    r"""The paper's MIQPCC, solved with an MIQP solver through cvxpy.

    Arguments:
        settings: how to solve each MIQP (`MIQPSettings`); or give its fields as keywords,
            `MIQPCC(time_limit=60)`.
        sigma_x: "paper" (default): the paper's state covariance, which treats $\lambda$ as
            deterministic (assumption 2). "modes": the covariance along the plan's own contact
            modes, with the contact forces' response to the state
            (`propagate_covariance_along_modes`); the problem is re-solved with it until the
            modes repeat (the covariance depends on the modes, so this is a fixed point, not
            one MIQP). It keeps the plan's promise where the paper's covariance is too narrow:
            with `contact="lcp"`, the cartpole at Delta = 0.02 gives 0.045 with "paper" and
            1.2e-4 with "modes" (docs/planner.md). It is a linearisation in the planned
            modes: for stiff contacts whose samples switch modes (the dual manipulators) it
            over-predicts the spread and can make the problem infeasible. Each re-plan gets
            `time_limit`; the plan's `solve_time` is their sum, `settings["sigma_x_iterations"]`
            their count, and `settings["sigma_x_paper_steps"]` the steps whose contact set
            has a singular F (sticking friction), where the paper's propagation is kept.
        sigma_x_iterations: the most re-plans; `PlanningError` if the modes have not settled.
        feedback: "none" (default, the paper's open-loop inputs) or "lqr": a policy, the inputs
            planned together with TV-LQR gains along the plan's modes (`solve_with_feedback`,
            docs/feedback.md): the closed-loop covariance in the state chance constraints, the
            input bounds as chance constraints, re-planned until the modes repeat (at most
            `feedback_iterations` re-plans). The plan stores the gains (`Plan.K`). It takes
            the place of `sigma_x` (the closed loop is propagated along the modes).
        feedback_Q, feedback_R: the LQR weights (default identities; see `lqr_gains`).
        feedback_input_risk: each input bound's risk (default Delta / (2 N nu)).
        feedback_forces: "lambda_u" (default, the paper's worst case) or "planned": the
            contact forces at which the closed-loop covariance takes the parametric spread of
            C lambda and F lambda, the worst case lambda_u or the last plan's own forces
            (`closed_loop_covariance(forces=...)`; docs/feedback.md: on the dual manipulators
            the worst case over-predicts the box's terminal spread about 2x).

    `plan` returns a `Plan` with method "miqpcc"; `plan.settings` records every setting, the
    number of tightening LPs, the forced modes, each solver stage and the planner's wall time.
    It raises `InfeasibleError` where the pre-check (before any solver runs), the LP
    relaxation or the solver proved the problem infeasible (`err.diagnosis` lists the
    pre-check's findings), `SolverMissingError` where `solver` is not installed or cannot
    take an MIQP, and `NoIncumbentError` where the time limit passed before any feasible
    point was found.
    """

    settings: MIQPSettings
    sigma_x: SigmaX
    sigma_x_iterations: int
    feedback: Feedback = "none"
    feedback_iterations: int = 5
    feedback_Q: Any = None
    feedback_R: Any = None
    feedback_input_risk: float | None = None
    feedback_forces: FeedbackForces = "lambda_u"
    method: ClassVar[Method] = "miqpcc"

    def __init__(
        self,
        settings: MIQPSettings | None = None,
        *,
        sigma_x: SigmaX = "paper",
        sigma_x_iterations: int = 5,
        feedback: Feedback = "none",
        feedback_iterations: int = 5,
        feedback_Q=None,
        feedback_R=None,
        feedback_input_risk: float | None = None,
        feedback_forces: FeedbackForces = "lambda_u",
        **solve_settings: Any,
    ):
        # checked first: the covariance model is the planner's own choice
        check_choice("sigma_x", sigma_x, SIGMA_X_MODES)
        if isinstance(sigma_x_iterations, bool) or not (
            isinstance(sigma_x_iterations, int) and sigma_x_iterations >= 1
        ):
            raise ValueError(
                f"sigma_x_iterations: expected a positive integer, got {sigma_x_iterations!r}"
            )
        check_choice("feedback", feedback, FEEDBACK_MODES)
        if isinstance(feedback_iterations, bool) or not (
            isinstance(feedback_iterations, int) and feedback_iterations >= 1
        ):
            raise ValueError(
                f"feedback_iterations: expected a positive integer, got {feedback_iterations!r}"
            )
        self.settings = _solve_settings(settings, solve_settings, "MIQPCC")
        self.sigma_x = sigma_x
        self.sigma_x_iterations = sigma_x_iterations
        self.feedback = feedback
        self.feedback_iterations = feedback_iterations
        self.feedback_Q = feedback_Q
        self.feedback_R = feedback_R
        self.feedback_input_risk = feedback_input_risk
        check_choice("feedback_forces", feedback_forces, FEEDBACK_FORCES)
        self.feedback_forces = feedback_forces

    def plan(self, system: SDLCS, task: Task) -> Plan:
        from .miqp import solve_along_modes, solve_miqp, solve_with_feedback

        if self.feedback == "lqr":
            return solve_with_feedback(
                system,
                task,
                self.settings,
                self.feedback_iterations,
                Q=self.feedback_Q,
                R=self.feedback_R,
                input_risk=self.feedback_input_risk,
                forces=self.feedback_forces,
            )
        if self.sigma_x == "paper":
            plan = solve_miqp(system, task, self.settings, method="miqpcc")
        else:
            plan = solve_along_modes(system, task, self.settings, self.sigma_x_iterations)
        return _with_allocation(plan, self.settings.allocation)


class Nominal(AbstractPlanner):
    r"""The deterministic (noise-free) contact-implicit plan: the MIQPCC without uncertainty.

    The same problem as `MIQPCC` on `system.deterministic()` with $\Sigma_0 = 0$: then
    $\psi = \kappa = 0$, contact keeps $0 \le \bar y \le \epsilon$ and no contact
    $\bar y \ge \epsilon$. The plan (method "nominal") is stored with the real `system` and
    `task` so that a verifier judges it under the real uncertainty (its `Sigma_x` and `psi`
    are the zeros it was planned with).

    Arguments:
        settings: how to solve the MIQP (`MIQPSettings`), or its fields as keywords.
    """

    settings: MIQPSettings
    method: ClassVar[Method] = "nominal"

    def __init__(self, settings: MIQPSettings | None = None, **solve_settings: Any):
        self.settings = _solve_settings(settings, solve_settings, "Nominal")

    def plan(self, system: SDLCS, task: Task) -> Plan:
        from .miqp import solve_miqp

        nx = system.nx
        plan = solve_miqp(
            system.deterministic(),
            task.replace(Sigma0=np.zeros((nx, nx))),
            self.settings,
            method="nominal",
            plan_system=system,
            plan_task=task,
        )
        return _with_allocation(plan, self.settings.allocation)


def _with_allocation(plan: Plan, allocation: RiskAllocation | None) -> Plan:
    """The plan, recording its allocation where it is not the paper's uniform split."""
    if allocation is None or allocation.is_uniform(plan.task, plan.system.nc):
        return plan
    return plan.replace(risk_allocation=allocation)


def _split(keywords: dict[str, Any], own: tuple[str, ...] = ()) -> dict[str, Any]:
    """A `plan_*` call's keywords: the settings by name, every other keyword into `options`."""
    known = {k: v for k, v in keywords.items() if k in _SETTING_NAMES or k in own}
    extra = {k: v for k, v in keywords.items() if k not in known}
    return {**known, "options": extra} if extra else known


def plan_miqpcc(system: SDLCS, task: Task, **settings: Any) -> Plan:
    """Plan with the paper's MIQPCC: `MIQPCC(**settings).plan(system, task)`.

    Arguments:
        system: the SDLCS.
        task: the task; `task.sigma_y` picks the reading of $\\Sigma_y$.
        settings: the fields of `MIQPSettings` (solver, time_limit, mip_gap, tighten,
            tighten_rounds, warm_start, warm_start_time, contact, polish, verbose) and of
            `MIQPCC` (sigma_x, sigma_x_iterations, feedback, feedback_iterations, feedback_Q,
            feedback_R, feedback_input_risk, feedback_forces); any other keyword is passed to
            `cvxpy.Problem.solve` (e.g. `scip_params={...}`).

    Returns:
        A `Plan` with method "miqpcc" (see `MIQPCC`, `MIQPSettings`).
    """
    return MIQPCC(**_split(settings, _MIQPCC_OWN)).plan(system, task)


_MIQPCC_OWN = (
    "sigma_x",
    "sigma_x_iterations",
    "feedback",
    "feedback_iterations",
    "feedback_Q",
    "feedback_R",
    "feedback_input_risk",
    "feedback_forces",
)


def plan_nominal(system: SDLCS, task: Task, **settings: Any) -> Plan:
    """The noise-free contact-implicit plan: `Nominal(**settings).plan(system, task)`.

    Arguments:
        system, task: what to plan for (the plan is stored with them).
        settings: the fields of `MIQPSettings`; any other keyword is passed to
            `cvxpy.Problem.solve`.

    Returns:
        A `Plan` with method "nominal" (see `Nominal`).
    """
    return Nominal(**_split(settings)).plan(system, task)


def _signature(*params: inspect.Parameter) -> inspect.Signature:
    """`(system, task, *, <the settings' fields>, **options)`: for `help` and editors."""
    fields = [
        inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default)
        for f in dataclasses.fields(MIQPSettings)
        if f.name != "options"
    ]
    head = [
        inspect.Parameter(n, inspect.Parameter.POSITIONAL_OR_KEYWORD) for n in ("system", "task")
    ]
    tail = [inspect.Parameter("options", inspect.Parameter.VAR_KEYWORD)]
    return inspect.Signature(head + fields + list(params) + tail, return_annotation=Plan)


plan_miqpcc.__signature__ = _signature(  # type: ignore[attr-defined]
    inspect.Parameter("sigma_x", inspect.Parameter.KEYWORD_ONLY, default="paper"),
    inspect.Parameter("sigma_x_iterations", inspect.Parameter.KEYWORD_ONLY, default=5),
    inspect.Parameter("feedback", inspect.Parameter.KEYWORD_ONLY, default="none"),
    inspect.Parameter("feedback_iterations", inspect.Parameter.KEYWORD_ONLY, default=5),
    inspect.Parameter("feedback_Q", inspect.Parameter.KEYWORD_ONLY, default=None),
    inspect.Parameter("feedback_R", inspect.Parameter.KEYWORD_ONLY, default=None),
    inspect.Parameter("feedback_input_risk", inspect.Parameter.KEYWORD_ONLY, default=None),
    inspect.Parameter("feedback_forces", inspect.Parameter.KEYWORD_ONLY, default="lambda_u"),
)
plan_nominal.__signature__ = _signature()  # type: ignore[attr-defined]
