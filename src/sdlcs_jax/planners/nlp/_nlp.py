r"""The ERM and CCC baselines solved with IPOPT through CasADi: the start, the relaxation
homotopy, the `Plan` (the NLP itself is built in `_build`).

**Why IPOPT (CasADi) and not `scipy.optimize` with JAX derivatives.** The problems are MPCCs:
complementarity constraints violate MFCQ at every feasible point, and the ERM term has a
near-kink of width $\sigma$ (as small as $10^{-5}\lambda$ on the cartpole). That calls for an
interior-point method with exact sparse Hessians, a restoration phase and warm starts across
a relaxation homotopy: IPOPT. It is also what the paper solved its baselines with (PYROBOCOP
is built on IPOPT), so the comparison keeps the solver as well as the formulation. CasADi ships
IPOPT with MUMPS in a pip wheel, and its algorithmic differentiation gives the exact sparse
Hessian of the closed-form ERM (the dynamics are linear: the only nonlinear terms are the ERM,
$\sigma$ and the complementarity products). `scipy`'s SLSQP is dense and quasi-Newton with no
restoration phase, and trust-constr is slow; neither was benchmarked here. CasADi is an
optional dependency (extra `baselines`): importing this module does not need it, solving does.

**Homotopy.** The relaxation bound $t$ of the certain channels decreases over a schedule
(default $10^{-1}, 10^{-2}, 10^{-3}, 10^{-4}$; $10^{-4}$ is the final, reported value), each
stage warm-started from the previous one. CCC's own constraint $\lambda(\bar y - u_b) \le t_c$
follows a schedule ending at $t_c = 0$ (strict, as the method states it); IPOPT's own bound
relaxation (`bound_relax_factor`, 1e-8 by default) is switched off so that "strict" means
strict. The status is the final stage's. The first stage starts from the noise-free problem's
solution (this NLP on `system.deterministic()`), itself started from a zero-input rollout;
`warm_start="nominal"` starts it from the nominal MIQP plan instead (see `NLPSettings` for
why that is not the default).

The planners `ERM` and `CCC` (`sdlcs_jax.planners`) hold the settings; `solve_nlp` solves.

The planners `ERM` and `CCC` (`sdlcs_jax.planners`) hold the settings; `solve_nlp` solves.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ..._covariance import propagate_covariance
from ..._errors import SolverMissingError
from ..._lcs import SDLCS
from ..._options import Method
from ..._plan import Plan
from ..._simulate import simulate
from ..._task import Task
from ._build import SIGMA_FLOOR, build_nlp, ccc_quantile, channel_std, nlp_data
from ._erm import erm_expectation

if TYPE_CHECKING:
    from .._baselines import NLPSettings

#: The named starts of the NLP (or a `Plan`; None is "deterministic").
WARM_STARTS = ("deterministic", "rollout", "nominal")
_IPOPT_STATUS = {"Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable"}


def _rollout_guess(system: SDLCS, task: Task) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero input (clipped into the bounds) rolled out with the exact LCP.

    Dynamics and complementarity hold exactly; only the terminal set is missed.
    """
    u_min, u_max = np.asarray(task.u_min), np.asarray(task.u_max)
    u = np.tile(np.clip(np.zeros(system.nu), u_min, u_max), (task.horizon, 1))
    traj = simulate(system, np.asarray(task.x0), u)
    return u, traj.x, np.minimum(traj.lam, np.asarray(task.lambda_u))


def _initial_guess(system: SDLCS, task: Task, warm_start, solve_nominal, nominal_options) -> tuple:
    """`(u, x, lam, source, seconds)` from a Plan, a named strategy (`WARM_STARTS`), or the
    default (see `NLPSettings`); `seconds` is the solver time spent on the warm start itself."""
    N = task.horizon
    if warm_start is None:
        warm_start = "deterministic"
    seconds, source = 0.0, None
    if isinstance(warm_start, str):
        if warm_start == "rollout":
            return (*_rollout_guess(system, task), "rollout", 0.0)
        if warm_start == "deterministic":
            plan = solve_nominal()
            return (
                np.asarray(plan.u),
                np.asarray(plan.x),
                np.asarray(plan.lam),
                f"deterministic_nlp:{plan.status}",
                plan.solve_time,
            )
        from .._miqpcc import plan_nominal

        warm_start = plan_nominal(system, task, **(nominal_options or {}))
        seconds, source = warm_start.solve_time, f"nominal_miqp:{warm_start.status}"
    if isinstance(warm_start, Plan):
        if warm_start.task.horizon != N or warm_start.u.shape != (N, system.nu):
            raise ValueError(
                f"warm_start: plan has horizon {warm_start.task.horizon} and u shape "
                f"{tuple(warm_start.u.shape)}; expected horizon {N}, u shape {(N, system.nu)}"
            )
        return (
            np.asarray(warm_start.u),
            np.asarray(warm_start.x),
            np.asarray(warm_start.lam),
            source or f"plan:{warm_start.method}",
            seconds,
        )
    raise TypeError(f"warm_start: expected a Plan or one of {WARM_STARTS}, got {warm_start!r}")


def _status(word: str) -> str:
    """IPOPT's return status in the plan's vocabulary ("optimal", "acceptable", snake_case)."""
    if word in _IPOPT_STATUS:
        return _IPOPT_STATUS[word]
    snake = "".join("_" + c.lower() if c.isupper() else c for c in word).strip("_")
    return snake.replace("__", "_") or "not_converged"


def solve_nlp(
    system: SDLCS,
    task: Task,
    settings: NLPSettings,
    *,
    method: Method,
    beta: float,
    delta_z: float | None = None,
    ccc_relaxation: tuple[float, ...] | None = None,
) -> Plan:
    """Build the ERM (or, with `delta_z`, the CCC) NLP, solve its homotopy stages, retrieve
    the `Plan` (the settings are checked by `NLPSettings`, `ERM` and `CCC`)."""
    try:
        import casadi as ca
    except ImportError as err:
        raise SolverMissingError(
            "the ERM and CCC baselines need IPOPT through CasADi: "
            "pip install 'sdlcs_jax[baselines]' (or pip install casadi)"
        ) from err
    relaxation = settings.relaxation
    q = None
    schedule = (0.0,) * len(relaxation)
    if method == "ccc":
        if delta_z is None or ccc_relaxation is None:  # CCC always passes both
            raise ValueError("solve_nlp: method 'ccc' needs delta_z and ccc_relaxation")
        q = ccc_quantile(delta_z)
        schedule = ccc_relaxation
    state_constraints = settings.state_constraints
    data = nlp_data(system, task, state_constraints)
    options = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": int(settings.max_iter),
        "ipopt.tol": float(settings.tol),
        "ipopt.mu_strategy": "adaptive",
        # IPOPT relaxes every bound and inequality by 1e-8 (relative) by default; for CCC's
        # strict lambda (y - ub) <= 0 that relaxation *is* the whole feasible set (a 1e-8
        # product let the cartpole plan push on a wall 3e-5 m away), so it is switched off.
        "ipopt.bound_relax_factor": 0.0,
    }
    ipopt_options = settings.ipopt_options or {}
    options.update({k if "." in k else f"ipopt.{k}": v for k, v in ipopt_options.items()})
    nlp = build_nlp(data, task, beta, q, options)
    if not nlp.relaxed:  # nothing depends on t: one stage is the whole problem
        relaxation, schedule = relaxation[-1:], schedule[-1:]

    def solve_nominal() -> Plan:
        # The noise-free contact-implicit problem: no uncertain channels, so the relaxed
        # complementarity on every channel and no ERM term; from the zero-input rollout.
        nominal = dataclasses.replace(
            settings, warm_start="rollout", relaxation=relaxation, nominal_options=None
        )
        return solve_nlp(system.deterministic(), task, nominal, method="erm", beta=0.0)

    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    u0, x_guess, lam_guess, source, warm_time = _initial_guess(
        system, task, settings.warm_start, solve_nominal, settings.nominal_options
    )
    guess = np.clip(
        np.concatenate([u0.ravel(), x_guess[1:].ravel(), lam_guess.ravel()]), nlp.lbx, nlp.ubx
    )
    stages, solve_time, finite = [], 0.0, True
    multipliers: dict[str, Any] = {}  # the last finite stage's duals, to start the next
    for t, t_c in zip(relaxation, schedule, strict=True):
        start = time.perf_counter()
        sol = nlp.solver(
            x0=guess, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg(t, t_c), **multipliers
        )
        solve_time += time.perf_counter() - start
        stats = nlp.solver.stats()
        stages.append((t, t_c, str(stats["return_status"]), int(stats["iter_count"])))
        candidate = np.asarray(sol["x"]).ravel()
        finite = bool(np.all(np.isfinite(candidate)))
        if finite:  # otherwise keep the last finite iterate (still a verifiable plan)
            guess = candidate
            multipliers = {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}
    word = stages[-1][2]
    status = _status(word) if finite else f"{_status(word)}_nonfinite_iterate"

    u = guess[: N * nu].reshape(N, nu)
    x = np.vstack([np.asarray(task.x0), guess[N * nu : N * (nu + nx)].reshape(N, nx)])
    lam = guess[N * (nu + nx) :].reshape(N, nc)
    y = x[:-1] @ data.D.T + u @ data.E.T + lam @ data.F.T + data.h
    psi = channel_std(data, x[:-1], u, lam)
    quadratic = task.cost(x, u)
    unc = data.uncertain
    sigma = np.sqrt(psi[:, unc] ** 2 + SIGMA_FLOOR**2)  # as in the NLP
    erm_value = float(np.sum(np.asarray(erm_expectation(lam[:, unc], y[:, unc], sigma))))
    record = {
        "beta": beta,
        "delta_z": None if q is None or delta_z is None else float(delta_z),
        "relaxation": relaxation,
        "ccc_relaxation": None if q is None else schedule,
        "comp_tol": relaxation[-1],
        "state_constraints": state_constraints,
        "uncertain_channels": tuple(int(i) for i in np.flatnonzero(unc)),
        "sigma_floor": SIGMA_FLOOR,
        "warm_start": source,
        "warm_start_solve_time": float(warm_time),
        "stages": tuple(stages),
        "erm_cost": erm_value,
        "quadratic_cost": quadratic,
        "ipopt_status": word,
        "max_iter": int(settings.max_iter),
        "tol": float(settings.tol),
        "casadi": ca.__version__,  # type: ignore[attr-defined]  # not in casadi's stubs
    }
    return Plan(
        system=system,
        task=task,
        method=method,
        u=u,
        x=x,
        lam=lam,
        z=y <= task.epsilon,
        Sigma_x=propagate_covariance(system, task),  # the MIQPCC's, for reference
        psi=psi,
        objective=quadratic + beta * erm_value,
        status=status,
        gap=0.0,
        solve_time=solve_time,
        solver="ipopt",
        settings=record,
    )
