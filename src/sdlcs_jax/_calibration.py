r"""The calibration step of `certify`: what the samples of a plan say, and the re-plan.

* `margins`: the empirical margins $d_{l,k} = a_l^\top(x_k - \bar x_k)$ of every state row on
  exact-LCP rollouts (of the plan's policy where it has gains) and their joint violation;
* `input_deviations`: the policy's input deviations $K_k(x_k - \bar x_k)$ on the same rollouts;
* `quantile_backoffs`, `backoffs_of`, `predicted_scale`: the empirical-quantile back-offs, the
  back-offs a plan was made with, and the global risk scale the samples predict;
* `mode_fixed_plan`: the MIQPCC's convex QP with a given mode sequence under new back-offs,
  as a checked `Plan` (a re-plan that cannot change the modes: cheap and deterministic).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ._allocation import RiskAllocation
from ._errors import InfeasibleError
from ._lcs import SDLCS, model_digest
from ._options import Contact
from ._plan import Plan
from ._task import Task

__all__ = [
    "SCALE_BRACKET",
    "backoffs_of",
    "input_deviations",
    "margins",
    "mode_fixed_plan",
    "predicted_scale",
    "quantile_backoffs",
]


def _trajectories(plan: Plan, samples: int, seed: int) -> dict:
    from ._verify import trajectories

    return trajectories(plan, samples, seed)


def margins(plan: Plan, samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    r"""The empirical margins of `plan`'s state rows on `samples` exact-LCP rollouts.

    Returns:
        `(d, violated)`: `d` `(samples, L, N+1)` with $d_{l,k} = a_l^\top(x_k - \bar x_k)$
        (deviation from the plan's mean, the quantity a back-off must cover), and
        `violated` `(samples,)` the joint violation of each rollout (as `verify` counts).
        A plan with gains is rolled out as its policy (the verifier's closed loop).
    """
    d, violated, _ = calibration_samples(plan, samples, seed)
    return d, violated


def calibration_samples(
    plan: Plan, samples: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`margins` and `input_deviations` from one set of rollouts: `(d, violated, du)`, `du`
    None for an open-loop plan."""
    tr = _trajectories(plan, samples, seed)
    G, _, _, _ = plan.task.constraint_arrays()
    dx = tr["x"] - np.asarray(plan.x)[None]
    d = np.einsum("skn,ln->slk", dx, G)
    du = input_deviations(plan, dx) if plan.has_feedback else None
    return d, np.asarray(tr["violated"], dtype=bool), du


def input_deviations(plan: Plan, dx: np.ndarray) -> np.ndarray:
    r"""`(S, N, nu)`: $K_k\,\delta x_k$ of the plan's gains for state deviations `dx`
    `(S, N+1, nx)` (before clipping: what an input bound must leave room for)."""
    K = np.asarray(plan.K, dtype=np.float64)
    return np.einsum("kun,skn->sku", K, dx[:, :-1])


def quantile_backoffs(d: np.ndarray, levels: np.ndarray, active: np.ndarray) -> np.ndarray:
    r"""`(L, N+1)` back-offs: the $(1 - \text{level})$ sample quantile of `d[:, l, k]` where
    `active`, 0 elsewhere (the "higher" quantile: at most `level` of the samples exceed it)."""
    out = np.zeros(active.shape)
    for l, k in np.argwhere(active):
        out[l, k] = np.quantile(d[:, l, k], 1.0 - levels[l, k], method="higher")
    return out


def input_backoffs(du: np.ndarray, level: float, finite: np.ndarray) -> np.ndarray:
    r"""`(N, nu)` input back-offs: the $(1 - \text{level})$ sample quantile of $|K\delta x|$
    where the input has a finite bound (`finite`, `(nu,)`), 0 elsewhere."""
    q = np.quantile(np.abs(du), 1.0 - level, axis=0, method="higher")
    return np.where(finite[None, :], q, 0.0)


def backoffs_of(plan: Plan) -> np.ndarray:
    """`(L, N+1)` the back-offs `plan` was made with (its own, or the Gaussian ones)."""
    from scipy.stats import norm

    alloc = plan.risk_allocation
    if alloc is not None and alloc.backoffs is not None:
        return np.asarray(alloc.backoffs)
    G, _, risk, active = plan.task.constraint_arrays()
    state = alloc.state if alloc is not None else np.where(active, risk[:, None], 0.5)
    S = np.asarray(plan.Sigma_x)
    kappa = np.sqrt(np.clip(np.einsum("li,kij,lj->lk", G, S, G), 0.0, None))
    return np.where(active, norm.isf(np.where(active, state, 0.5)) * kappa, 0.0)


def slack(plan: Plan) -> np.ndarray:
    """`(L, N+1)` how far each active row's planned mean sits inside its back-off (inf where a
    row does not apply): 0 where the row binds."""
    G, b, _, active = plan.task.constraint_arrays()
    margin = b[:, None] - (np.asarray(plan.x) @ G.T).T
    return np.where(active, np.maximum(margin - backoffs_of(plan), 0.0), np.inf)


#: the range of the global risk scale `predicted_scale` searches (at the top every row's
#: back-off is its median or more: `min(scale * r, 0.5)`)
SCALE_BRACKET = (1e-3, 1e4)


def predicted_scale(
    plan: Plan, d: np.ndarray, risks: np.ndarray, level: float, bracket=SCALE_BRACKET
) -> float:
    r"""The scale $\sigma$ at which the calibration samples `d` predict a joint violation
    frequency of `level`, if every row keeps the slack it has beyond its back-off in `plan`
    (a re-planned mean moves with its back-off where the row binds and stays where not)."""
    _, _, _, active = plan.task.constraint_arrays()
    excess = slack(plan)
    ds = np.sort(d, axis=0)
    n = d.shape[0]

    def freq(scale: float) -> float:
        q = np.minimum(scale * risks, 0.5)
        idx = np.clip(np.ceil((1.0 - q) * (n - 1)).astype(int), 0, n - 1)
        back = np.take_along_axis(ds, idx[None], axis=0)[0]
        limit = np.where(active, back + excess, np.inf)
        return float(np.mean(np.any(d > limit[None], axis=(1, 2))))

    lo, hi = bracket
    if freq(hi) <= level:
        return hi
    if freq(lo) > level:
        return lo
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if freq(mid) <= level else (lo, mid)
    return lo


def mode_fixed_plan(
    system: SDLCS,
    task: Task,
    modes: np.ndarray,
    allocation: RiskAllocation,
    *,
    contact: Contact,
    input_backoff: np.ndarray | None = None,
    solver: str = "CLARABEL",
    settings: dict | None = None,
) -> Plan | None:
    r"""The MIQPCC with its modes fixed to `modes` under `allocation` (and the input bounds
    moved in by `input_backoff`): the convex QP's optimum as a checked `Plan` (status
    "optimal" of the QP, gap 0: optimal for these modes only), None where these modes are
    infeasible. Built on the planner's public layers (`coefficients`, `polish`, `retrieve`)."""
    from .planners.miqp import SolveInfo, backed_off, coefficients, polish, retrieve

    coef = coefficients(system, task, contact=contact, allocation=allocation)
    if input_backoff is not None:
        try:
            coef = backed_off(coef, np.asarray(input_backoff, dtype=np.float64))
        except InfeasibleError:  # no input left at some step: these modes drop out
            return None
    with warnings.catch_warnings():  # "inaccurate": polish returns None, the sequence drops out
        warnings.simplefilter("ignore", UserWarning)
        point = polish(system, task, coef, np.asarray(modes, dtype=bool), solver=solver)
    if point is None:
        return None
    info = SolveInfo(status="optimal", gap=0.0, solve_time=0.0, solver=solver)
    record = {**(settings or {}), "modes": "fixed", "contact": contact}
    plan = retrieve(system, task, coef, point, info, method="miqpcc", settings=record)
    return plan.replace(risk_allocation=allocation)


def problem_digest(system: SDLCS, task: Task) -> tuple:
    """What a plan's problem is, by value: the model's computation and parameters, the noise,
    and every number of the task (start, cost, bounds, constraints, band, big-M, lambda_u)."""
    from ._runner import array_digest

    G, b, _, active = task.constraint_arrays()
    arrays = (system.W, system.V, task.x0, task.Sigma0, task.Q, task.R, task.u_min, task.u_max)
    return (
        model_digest(system),
        system.param_items,
        system.std_items,
        array_digest(*arrays, task.lambda_u, G, b, active),
        (task.epsilon, task.big_m, task.sigma_y),
    )


class Replanner:
    r"""How `certify` plans: the uniform plan, then re-plans under calibrated back-offs.

    Arguments:
        system, task, contact: the problem and the MIQPCC's contact form.
        replan: "miqp" (each re-plan is a time-limited MIQP, warm-started from the cheapest
            candidate mode sequence still feasible under the new back-offs, else from
            `first_point`) or "modes" (the convex QP of the cheapest feasible candidate mode
            sequence; the MIQP only where no candidate is feasible).
        feedback: "none" or "lqr" (each plan gets TV-LQR gains along its own modes:
            `lqr_gains(..., Q=feedback_Q, R=feedback_R)`).
        settings: `MIQPSettings` fields for every MIQP (`time_limit`, `first_point`, ...);
            `warm_start` applies to the uniform plan.
    """

    def __init__(
        self,
        system: SDLCS,
        task: Task,
        *,
        contact: Contact,
        replan: str,
        feedback: str,
        feedback_Q=None,
        feedback_R=None,
        settings: dict,
    ):
        self.system, self.task, self.contact = system, task, contact
        self.replan, self.feedback = replan, feedback
        self.Q, self.R = feedback_Q, feedback_R
        self.settings = dict(settings)
        self.first_start = self.settings.pop("warm_start", True)
        polish = self.settings.get("polish", "CLARABEL")
        self.qp_solver = polish or "CLARABEL"

    def _policy(self, plan: Plan) -> Plan:
        if self.feedback != "lqr":
            return plan
        from ._feedback import lqr_gains, with_gains

        return with_gains(plan, lqr_gains(self.system, self.task, z=plan.z, Q=self.Q, R=self.R))

    def uniform(self, given: Plan | None = None) -> Plan:
        """The paper's MIQPCC (with its TV-LQR gains attached under `feedback="lqr"`), or
        `given`, checked to be a paper's plan of this problem."""
        from .planners import MIQPCC

        if given is not None:
            settings = given.settings
            if (
                given.method != "miqpcc"
                or given.risk_allocation is not None
                or settings.get("contact") != self.contact
                or given.task.delta != self.task.delta
                or given.task.horizon != self.task.horizon
                or given.system.name != self.system.name
                or problem_digest(given.system, given.task)
                != problem_digest(self.system, self.task)
            ):
                raise ValueError(
                    "uniform: expected the paper's MIQPCC plan (uniform split, contact "
                    f"{self.contact!r}) of this system and task"
                )
            return self._policy(given.replace(K=None))
        planner = MIQPCC(contact=self.contact, warm_start=self.first_start, **self.settings)
        return self._policy(planner.plan(self.system, self.task))

    def best_fixed(
        self,
        allocation: RiskAllocation,
        candidates: list[Plan],
        input_backoff: np.ndarray | None,
    ) -> Plan | None:
        """The cheapest mode-fixed plan over the candidates' distinct mode sequences."""
        from ._errors import PlanningError

        best: Plan | None = None
        seen: set[bytes] = set()
        for c in candidates:
            z = np.asarray(c.z, dtype=bool)
            if z.tobytes() in seen:
                continue
            seen.add(z.tobytes())
            try:
                p = mode_fixed_plan(
                    self.system,
                    self.task,
                    z,
                    allocation,
                    contact=self.contact,
                    input_backoff=input_backoff,
                    solver=self.qp_solver,
                    settings={"planner": "certify re-plan"},
                )
            except PlanningError:
                p = None
            if p is not None and (best is None or p.objective < best.objective):
                best = p
        return best

    def plan(
        self,
        allocation: RiskAllocation,
        candidates: list[Plan],
        input_backoff: np.ndarray | None = None,
    ) -> tuple[Plan | None, str]:
        """A re-plan and how it was made: "modes" (the QP of a candidate's modes), "miqp from
        modes" (an MIQP warm-started there), "miqp" (no candidate feasible), or the error's
        name where the planner found no plan."""
        from ._errors import InfeasibleError, NoIncumbentError
        from .planners import MIQPSettings
        from .planners.miqp import raise_if_interrupted, solve_miqp

        fixed = self.best_fixed(allocation, candidates, input_backoff)
        if self.replan == "modes" and fixed is not None:
            return self._policy(fixed), "modes"
        settings = MIQPSettings(
            contact=self.contact,
            allocation=allocation,
            warm_start=fixed if fixed is not None else self.first_start,
            **self.settings,
        )
        how = "miqp from modes" if fixed is not None else "miqp"
        try:
            plan = solve_miqp(
                self.system, self.task, settings, method="miqpcc", input_backoff=input_backoff
            )
        except (InfeasibleError, NoIncumbentError) as exc:
            if fixed is not None:
                return self._policy(fixed), "modes"
            return None, type(exc).__name__
        raise_if_interrupted(plan, "certify")  # no further re-plan after a Ctrl-C
        plan = plan.replace(risk_allocation=allocation)
        if fixed is not None and fixed.objective < plan.objective:
            plan, how = fixed, "modes"
        return self._policy(plan), how
