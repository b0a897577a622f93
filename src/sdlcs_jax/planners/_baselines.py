r"""The baselines of the paper's comparison as planners: `ERM` (Drnach and Zhao, RA-L 2021)
and `CCC` (Drnach, Zhang and Zhao, arXiv 2105.09973), NLPs solved with IPOPT through CasADi
(`sdlcs_jax.planners.nlp`), their one settings object `NLPSettings`, and the functions
`plan_erm` and `plan_ccc`.

Nothing here imports CasADi: `plan` does (the optional extra `baselines`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import equinox as eqx
import numpy as np

from .._lcs import SDLCS
from .._options import STATE_CONSTRAINT_MODES, Method, StateConstraints, check_choice
from .._plan import Plan
from .._task import Task
from ._interface import AbstractPlanner
from .nlp import DEFAULT_CCC_RELAXATION, DEFAULT_RELAXATION, WARM_STARTS, ccc_quantile

__all__ = ["CCC", "ERM", "NLPSettings", "plan_ccc", "plan_erm"]


def _floats(values: Sequence[float]) -> tuple[float, ...]:
    return tuple(float(t) for t in values)


class NLPSettings(eqx.Module):
    r"""How to solve the ERM or CCC NLP: the start, the relaxation homotopy, the state rows kept,
    IPOPT's limits. Validated when made; both baselines hold one.

    Arguments:
        warm_start: where IPOPT starts. None or "deterministic" (default): this same NLP on
            `system.deterministic()` (the noise-free contact-implicit problem, relaxed
            complementarity on every channel), itself started from "rollout"; "rollout": zero
            input rolled out with the exact LCP; "nominal": the MIQP plan of
            `sdlcs_jax.planners.plan_nominal` (called with `nominal_options`; give it a
            `time_limit`, the sliding box's does not finish in 60 s); or any `Plan`.
            `settings["warm_start"]` records the source ("deterministic_nlp:<status>",
            "nominal_miqp:<status>", "rollout", "plan:<method>") and
            `settings["warm_start_solve_time"]` its solver time.
            Why the deterministic NLP and not the nominal MIQP plan by default: both are the
            noise-free contact-implicit plan, one as the NLP's own relaxation, one as the
            MIQP. Measured on the 12 stored N = 20 cases (warm start: the stored
            `<system>_nominal.json`), the MIQP start reaches the same local optimum on the
            cartpole (4 of 4) and the dual manipulators at beta = 1e3, 1e4 and
            Delta_z = 0.5, lower costs on the sliding box (0.271-0.278 instead of
            0.280-0.289, the same terminal violation 0.50), but at beta = 1e5 on the dual
            manipulators a local optimum of 3.2 times the cost (5.57 instead of 1.75). It is
            not uniformly better, and it costs an MIQP solve (1-60 s, against 0.01-0.1 s), so
            the default stays the deterministic NLP (docs/baselines.md).
        relaxation: the homotopy schedule of $t$; the last value is the final relaxation.
        state_constraints: "terminal" (the terminal rows only, the default) or "all" (every
            row of `task.constraints` on the mean, no back-off).
        max_iter, tol: IPOPT's iteration limit and tolerance per stage.
        ipopt_options: further IPOPT options (names with or without the "ipopt." prefix).
        nominal_options: keyword arguments of `plan_nominal` for `warm_start="nominal"`
            (e.g. `time_limit`).
    """

    warm_start: Plan | str | None = None
    relaxation: tuple[float, ...] = eqx.field(default=DEFAULT_RELAXATION, converter=_floats)
    state_constraints: StateConstraints = "terminal"
    max_iter: int = 3000
    tol: float = 1e-8
    ipopt_options: dict[str, Any] | None = None
    nominal_options: dict[str, Any] | None = None

    def __check_init__(self):
        r = self.relaxation
        if not r or any(not (np.isfinite(t) and t >= 0) for t in r):
            raise ValueError(f"relaxation: expected non-negative bounds, got {r!r}")
        check_choice("state_constraints", self.state_constraints, STATE_CONSTRAINT_MODES)
        if isinstance(self.warm_start, str) and self.warm_start not in WARM_STARTS:
            raise ValueError(
                "warm_start: expected a Plan, None, 'deterministic', 'rollout' or 'nominal', "
                f"got {self.warm_start!r}"
            )
        if not isinstance(self.warm_start, (Plan, str, type(None))):
            raise TypeError(
                "warm_start: expected a Plan, a strategy name or None, got "
                f"{type(self.warm_start).__name__}"
            )


def _beta(beta: float) -> float:
    beta = float(beta)
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta: expected a non-negative number, got {beta!r}")
    return beta


def _nlp_settings(settings: NLPSettings | None, keywords: dict[str, Any], owner: str):
    if settings is None:
        return NLPSettings(**keywords)
    if keywords:
        raise TypeError(f"{owner}: give the settings as `settings` or as keywords, not both")
    return settings


class ERM(AbstractPlanner):
    r"""Expected residual minimisation: mean dynamics plus an expected-residual cost.

    $$\min\ \sum_{k<N} \bar x_k^\top Q\bar x_k + u_k^\top R u_k
    + \beta\sum_{k,\ i\ \text{uncertain}} \mathbb E[\min(\lambda_{k+1,i}, y_{k+1,i})^2]$$

    subject to the mean dynamics, $x_0$, input bounds, $0 \le \lambda \le \lambda_u$, the
    terminal set on $\bar x_N$, and the relaxed complementarity
    $\bar y_i \ge 0,\ \lambda_i\bar y_i \le t$ on the certain channels
    (`sdlcs_jax.planners.nlp`).

    Arguments:
        beta: ERM weight $\beta$ (the paper uses 1e3, 1e4, 1e5).
        settings: how to solve the NLP (`NLPSettings`), or its fields as keywords.

    `plan` returns a `Plan` with method "erm"; `status` is "optimal" (IPOPT: locally optimal),
    "acceptable", or IPOPT's word for the failure (e.g. "maximum_iterations_exceeded"), and the
    plan is returned either way. `psi` holds $\sigma_{k,i}$ at the solution.
    """

    settings: NLPSettings
    beta: float
    method: ClassVar[Method] = "erm"

    def __init__(
        self, settings: NLPSettings | None = None, *, beta: float = 1e3, **nlp_settings: Any
    ):
        self.beta = _beta(beta)
        self.settings = _nlp_settings(settings, nlp_settings, "ERM")

    def plan(self, system: SDLCS, task: Task) -> Plan:
        from .nlp import solve_nlp

        return solve_nlp(system, task, self.settings, method="erm", beta=self.beta)


class CCC(AbstractPlanner):
    r"""Chance complementarity constraints: the ERM cost plus, for each uncertain channel with
    $\beta_c = \theta_c = \Delta_z$, $l_b = -\sigma\Phi^{-1}(\beta_c)$ and
    $u_b = \sigma\Phi^{-1}(\theta_c)$: $\bar y - l_b \ge 0$, $\lambda \ge 0$,
    $\lambda(\bar y - u_b) \le 0$; at $\Delta_z = 1/2$, $l_b = u_b = 0$ (strict
    complementarity on the mean). Everything else is as in `ERM`.

    Arguments:
        delta_z: $\Delta_z \in [1/2, 1)$; below 1/2 the set admits no contact (ValueError).
        beta: ERM weight $\beta$.
        ccc_relaxation: the homotopy schedule of $t_c$ in $\lambda(\bar y - u_b) \le t_c$, one
            value per stage of `settings.relaxation`; the default ends at 0 (the method's
            constraint).
        settings: how to solve the NLP (`NLPSettings`), or its fields as keywords.

    `plan` returns a `Plan` with method "ccc" (status as for `ERM`).
    """

    settings: NLPSettings
    delta_z: float
    beta: float
    ccc_relaxation: tuple[float, ...]
    method: ClassVar[Method] = "ccc"

    def __init__(
        self,
        settings: NLPSettings | None = None,
        *,
        delta_z: float = 0.5,
        beta: float = 1e3,
        ccc_relaxation: Sequence[float] = DEFAULT_CCC_RELAXATION,
        **nlp_settings: Any,
    ):
        self.beta = _beta(beta)
        self.settings = _nlp_settings(settings, nlp_settings, "CCC")
        ccc_quantile(delta_z)
        schedule = _floats(ccc_relaxation)
        if len(schedule) != len(self.settings.relaxation) or any(not (t >= 0) for t in schedule):
            raise ValueError(
                f"ccc_relaxation: expected {len(self.settings.relaxation)} non-negative bounds "
                f"(one per stage of relaxation), got {ccc_relaxation!r}"
            )
        self.delta_z = float(delta_z)
        self.ccc_relaxation = schedule

    def plan(self, system: SDLCS, task: Task) -> Plan:
        from .nlp import solve_nlp

        return solve_nlp(
            system,
            task,
            self.settings,
            method="ccc",
            beta=self.beta,
            delta_z=self.delta_z,
            ccc_relaxation=self.ccc_relaxation,
        )


def plan_erm(system: SDLCS, task: Task, **settings: Any) -> Plan:
    """The ERM baseline: `ERM(**settings).plan(system, task)`.

    Arguments:
        system, task: what to plan for.
        settings: `beta` and the fields of `NLPSettings` (warm_start, relaxation,
            state_constraints, max_iter, tol, ipopt_options, nominal_options).

    Returns:
        A `Plan` with method "erm" (see `ERM`).

    Example:
        >>> system, task = sdlcs_jax.systems.get("cartpole_softwalls", horizon=8)
        >>> plan = plan_erm(system, task, beta=1e3)
    """
    return ERM(**settings).plan(system, task)


def plan_ccc(system: SDLCS, task: Task, **settings: Any) -> Plan:
    """The CCC baseline: `CCC(**settings).plan(system, task)`.

    Arguments:
        system, task: what to plan for.
        settings: `delta_z`, `beta`, `ccc_relaxation` and the fields of `NLPSettings`.

    Returns:
        A `Plan` with method "ccc" (see `CCC`).
    """
    return CCC(**settings).plan(system, task)
