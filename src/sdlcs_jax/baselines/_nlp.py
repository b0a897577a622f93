r"""The ERM and CCC baselines as nonlinear programs (MPCCs), solved with IPOPT through CasADi.

Both methods plan on the **mean** dynamics only,

$$\bar x_{k+1} = A\bar x_k + B u_k + C\lambda_{k+1} + g,\qquad
\bar y_{k+1} = D\bar x_k + E u_k + F\lambda_{k+1} + h,$$

with $\lambda$ deterministic, the task's $x_0$, input bounds, $0 \le \lambda \le \lambda_u$ and
the terminal rows of `task.constraints` (on $\bar x_N$, no back-off) as hard constraints
(`state_constraints="all"` adds the running rows, on the mean too).
A channel $i$ is *uncertain* when its $y_i$ has variance for some decision, i.e. a row $i$ of
$\partial(D, E, F, h)/\partial\theta_j$ is non-zero for an uncertain parameter $\theta_j$ or
$V_{ii} > 0$; its standard deviation at the decision is

$$\sigma_{k,i}^2 = \sum_j \mathrm{std}_j^2 \big(\partial_j D\,\bar x_k + \partial_j E\,u_k
+ \partial_j F\,\lambda_{k+1} + \partial_j h\big)_i^2 + V_{ii}$$

(exact for the benchmarks, whose matrices are affine in the uncertain parameters; the delta
method otherwise). Certain channels keep the complementarity constraint in the usual NLP
relaxation $\lambda_i \ge 0$, $\bar y_i \ge 0$, $\lambda_i\bar y_i \le t$.

* **ERM** (Drnach and Zhao 2021): the uncertain channels' complementarity constraint is replaced
  by the cost $\beta\sum_{k,i}\mathbb E[\min(\lambda_{k+1,i}, y_{k+1,i})^2]$ (closed form in
  `erm_expectation`); only $\lambda_i \ge 0$ stays.
* **CCC** (Drnach, Zhang and Zhao 2021) at $\Delta_z = \beta_c = \theta_c \ge 1/2$: the same cost,
  and for each uncertain channel $\bar y_i - l_b \ge 0$, $\lambda_i(\bar y_i - u_b) \le 0$ with
  $l_b = -\sigma\Phi^{-1}(\beta_c)$, $u_b = \sigma\Phi^{-1}(\theta_c)$.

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
`warm_start="nominal"` starts it from the nominal MIQP plan instead (see `plan_erm` for why
that is not the default).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import norm

from .._errors import SolverMissingError
from .._lcs import SDLCS
from .._plan import Plan
from .._simulate import simulate
from .._task import Task
from ._erm import erm_casadi, erm_expectation

#: Final relaxation of the certain channels' $\lambda_i y_i \le t$ (the usual NLP treatment).
COMP_TOL = 1e-4
DEFAULT_RELAXATION = (1e-1, 1e-2, 1e-3, COMP_TOL)
DEFAULT_CCC_RELAXATION = (1e-1, 1e-2, 1e-3, 0.0)
#: $\sigma$ is computed as $\sqrt{s^2 + \sigma_f^2}$ in the NLP so that it is smooth at $s = 0$.
SIGMA_FLOOR = 1e-10
STATE_CONSTRAINT_MODES = ("terminal", "all")
_IPOPT_STATUS = {"Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable"}


@dataclasses.dataclass(frozen=True)
class _Data:
    """The numeric data of the NLP (numpy float64), built once from (system, task)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    g: np.ndarray
    D: np.ndarray
    E: np.ndarray
    F: np.ndarray
    h: np.ndarray
    std: np.ndarray  # (J,) parameter std
    dD: np.ndarray  # (J, nc, nx)
    dE: np.ndarray  # (J, nc, nu)
    dF: np.ndarray  # (J, nc, nc)
    dh: np.ndarray  # (J, nc)
    V: np.ndarray  # (nc,) diagonal of V
    uncertain: np.ndarray  # (nc,) bool
    G: np.ndarray  # (L, nx) hard state rows on the mean
    b: np.ndarray  # (L,)
    active: np.ndarray  # (L, N+1) bool


def _data(system: SDLCS, task: Task, state_constraints: str) -> _Data:
    if state_constraints not in STATE_CONSTRAINT_MODES:
        raise ValueError(
            f"state_constraints: expected one of {STATE_CONSTRAINT_MODES}, "
            f"got {state_constraints!r}"
        )
    if task.nx != system.nx or task.nu != system.nu or task.lambda_u.shape != (system.nc,):
        raise ValueError(
            f"task (nx={task.nx}, nu={task.nu}, nc={task.lambda_u.shape[0]}) does not match "
            f"system (nx={system.nx}, nu={system.nu}, nc={system.nc})"
        )
    m = system.nominal.as_dict()
    sens = system.sensitivities()
    names = system.uncertain
    nx, nu, nc = system.nx, system.nu, system.nc

    def stack(field, shape):
        if not names:
            return np.zeros((0, *shape))
        return np.stack([np.asarray(getattr(sens[p], field), dtype=np.float64) for p in names])

    dD, dE, dF = stack("D", (nc, nx)), stack("E", (nc, nu)), stack("F", (nc, nc))
    dh = stack("h", (nc,))
    V = np.diag(np.asarray(system.V, dtype=np.float64)).copy()
    rows = np.concatenate([dD, dE, dF, dh[..., None]], axis=-1) if names else np.zeros((0, nc, 1))
    uncertain = np.any(rows != 0, axis=(0, 2)) | (V > 0)
    G, b, _, active = task.constraint_arrays()
    if state_constraints == "terminal":
        keep = task.terminal_mask()
        G, b, active = G[keep], b[keep], active[keep]
    std = np.array([system.param_std[p] for p in names], dtype=np.float64)
    return _Data(
        **m, std=std, dD=dD, dE=dE, dF=dF, dh=dh, V=V, uncertain=uncertain, G=G, b=b, active=active
    )


def channel_std(data: _Data, x, u, lam) -> np.ndarray:
    r"""$\sigma_{k,i}$ of every channel at a trajectory (numpy; no floor).

    Arguments:
        data: the problem data.
        x: states $\bar x_0..\bar x_{N-1}$ (N x nx) that the $y_{k+1}$ depend on.
        u: inputs (N x nu).
        lam: $\lambda_1..\lambda_N$ (N x nc).

    Returns:
        (N, nc) standard deviations.
    """
    dy = (
        np.einsum("jcx,kx->kjc", data.dD, x)
        + np.einsum("jcu,ku->kjc", data.dE, u)
        + np.einsum("jcd,kd->kjc", data.dF, lam)
        + data.dh[None]
    )
    var = np.einsum("j,kjc->kc", np.square(data.std), np.square(dy)) + data.V[None]
    return np.sqrt(var)


def _ccc_quantile(delta_z: float) -> float:
    r"""$\Phi^{-1}(\Delta_z)$, after checking $1/2 \le \Delta_z < 1$."""
    delta_z = float(delta_z)
    if not (0.5 <= delta_z < 1.0):
        raise ValueError(
            f"plan_ccc: delta_z must lie in [0.5, 1), got {delta_z!r}. With beta_c = theta_c = "
            "delta_z < 0.5 the bounds lb = -sigma Phi^-1(beta_c) and ub = sigma Phi^-1(theta_c) "
            "satisfy lb > ub whenever sigma > 0, so a contact (lambda > 0, which needs "
            "lb <= y-bar <= ub) is impossible on every uncertain channel: the CCC set is empty "
            "of contacts (Drnach, Zhang and Zhao 2021; Shirai et al., Remark 1)."
        )
    return float(norm.ppf(delta_z))


def _rollout_guess(system: SDLCS, task: Task) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero input (clipped into the bounds) rolled out with the exact LCP.

    Dynamics and complementarity hold exactly; only the terminal set is missed.
    """
    u_min, u_max = np.asarray(task.u_min), np.asarray(task.u_max)
    u = np.tile(np.clip(np.zeros(system.nu), u_min, u_max), (task.horizon, 1))
    traj = simulate(system, np.asarray(task.x0), u)
    return u, traj.x, np.minimum(traj.lam, np.asarray(task.lambda_u))


def _initial_guess(system: SDLCS, task: Task, warm_start, solve_nominal, nominal_options) -> tuple:
    """`(u, x, lam, source, seconds)` from a Plan, a named strategy, or the default (see
    `plan_erm`); `seconds` is the solver time spent on the warm start itself."""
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
        if warm_start != "nominal":
            raise ValueError(
                "warm_start: expected a Plan, None, 'deterministic', 'rollout' or 'nominal', "
                f"got {warm_start!r}"
            )
        try:
            from ..plan import plan_nominal
        except ImportError as err:
            raise SolverMissingError(
                "warm_start='nominal' needs sdlcs_jax.plan.plan_nominal, which is not available"
            ) from err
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
    raise TypeError(
        f"warm_start: expected a Plan, a strategy name or None, got {type(warm_start).__name__}"
    )


def _status(word: str) -> str:
    """IPOPT's return status in the plan's vocabulary ("optimal", "acceptable", snake_case)."""
    if word in _IPOPT_STATUS:
        return _IPOPT_STATUS[word]
    snake = "".join("_" + c.lower() if c.isupper() else c for c in word).strip("_")
    return snake.replace("__", "_") or "not_converged"


@dataclasses.dataclass(frozen=True)
class _NLP:
    """The built NLP: the CasADi solver and its bounds; `ubg(t, t_c)` gives the stage's."""

    solver: Any
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg_fixed: np.ndarray  # upper bounds; NaN where a relaxation bound goes
    comp_rows: np.ndarray  # rows bounded by t (certain channels' lambda y)
    ccc_rows: np.ndarray  # rows bounded by t_c (CCC's lambda (y - ub))

    @property
    def relaxed(self) -> bool:
        return bool(self.comp_rows.size or self.ccc_rows.size)

    def ubg(self, t: float, t_c: float) -> np.ndarray:
        out = self.ubg_fixed.copy()
        out[self.comp_rows] = t
        out[self.ccc_rows] = t_c
        return out


def _build(data: _Data, task: Task, beta: float, q: float | None, options: dict) -> _NLP:
    """Build the ERM (q None) or CCC (q = Phi^-1(Delta_z)) NLP on CasADi SX symbols."""
    import casadi as ca

    N, nx, nu, nc = task.horizon, data.A.shape[0], data.B.shape[1], data.h.shape[0]
    x0 = np.asarray(task.x0, dtype=np.float64)
    U = ca.SX.sym("u", N, nu)
    X = ca.SX.sym("x", N, nx)  # x_1..x_N; x_0 is data
    Lam = ca.SX.sym("lam", N, nc)  # lambda_1..lambda_N
    w = ca.veccat(ca.vec(U.T), ca.vec(X.T), ca.vec(Lam.T))

    def state(k):
        return ca.DM(x0) if k == 0 else X[k - 1, :].T

    cert = np.flatnonzero(~data.uncertain)
    unc = np.flatnonzero(data.uncertain)
    Q, R = ca.DM(np.asarray(task.Q)), ca.DM(np.asarray(task.R))
    rows: list[tuple[Any, float, float]] = []  # (expression, lower, upper); NaN = relaxation
    comp, ccc = [], []
    cost, erm = 0.0, 0.0
    for k in range(N):
        xk, uk, lk = state(k), U[k, :].T, Lam[k, :].T
        cost += ca.bilin(Q, xk, xk) + ca.bilin(R, uk, uk)
        mean_next = data.A @ xk + data.B @ uk + data.C @ lk + data.g
        rows += [(e, 0.0, 0.0) for e in ca.vertsplit(state(k + 1) - mean_next)]
        y = data.D @ xk + data.E @ uk + data.F @ lk + data.h
        for i in cert:
            rows.append((y[i], 0.0, np.inf))
            comp.append(len(rows))
            rows.append((lk[i] * y[i], -np.inf, np.nan))
        if unc.size:
            var = ca.DM(data.V + SIGMA_FLOOR**2)
            for j in range(data.std.size):
                dy = data.dD[j] @ xk + data.dE[j] @ uk + data.dF[j] @ lk + data.dh[j]
                var = var + data.std[j] ** 2 * dy**2
            for i in unc:
                sigma = ca.sqrt(var[i])
                erm += erm_casadi(lk[i], y[i], sigma)
                if q is not None:
                    rows.append((y[i] + sigma * q, 0.0, np.inf))  # y - lb >= 0
                    ccc.append(len(rows))
                    rows.append((lk[i] * (y[i] - sigma * q), -np.inf, np.nan))  # <= t_c
    for l, k in zip(*np.nonzero(data.active), strict=True):
        if k > 0:  # x_0 is data: a row violated there is the task's, not the plan's
            rows.append((ca.dot(ca.DM(data.G[l]), state(int(k))), -np.inf, data.b[l]))
    g = ca.veccat(*(e for e, _, _ in rows))
    solver = ca.nlpsol("baseline", "ipopt", {"x": w, "f": cost + beta * erm, "g": g}, options)
    lam_u = np.asarray(task.lambda_u, dtype=np.float64)
    inf = np.full(N * nx, np.inf)
    return _NLP(
        solver=solver,
        lbx=np.concatenate([np.tile(np.asarray(task.u_min), N), -inf, np.zeros(N * nc)]),
        ubx=np.concatenate([np.tile(np.asarray(task.u_max), N), inf, np.tile(lam_u, N)]),
        lbg=np.array([lo for _, lo, _ in rows]),
        ubg_fixed=np.array([hi for _, _, hi in rows]),
        comp_rows=np.asarray(comp, dtype=int),
        ccc_rows=np.asarray(ccc, dtype=int),
    )


def _solve(
    system: SDLCS,
    task: Task,
    *,
    method: str,
    beta: float,
    delta_z: float | None,
    warm_start,
    relaxation: Sequence[float],
    ccc_relaxation: Sequence[float] | None,
    state_constraints: str,
    max_iter: int,
    tol: float,
    ipopt_options: dict[str, Any] | None,
    nominal_options: dict[str, Any] | None = None,
) -> Plan:
    """Validate, build, solve the homotopy stages, retrieve the `Plan`."""
    try:
        import casadi as ca
    except ImportError as err:
        raise SolverMissingError(
            "the ERM and CCC baselines need IPOPT through CasADi: "
            "pip install 'sdlcs_jax[baselines]' (or pip install casadi)"
        ) from err
    beta = float(beta)
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta: expected a non-negative number, got {beta!r}")
    relaxation = tuple(float(t) for t in relaxation)
    if not relaxation or any(not (np.isfinite(t) and t >= 0) for t in relaxation):
        raise ValueError(f"relaxation: expected non-negative bounds, got {relaxation!r}")
    q = None
    schedule = (0.0,) * len(relaxation)
    if method == "ccc":
        q = _ccc_quantile(delta_z)
        schedule = tuple(float(t) for t in ccc_relaxation)
        if len(schedule) != len(relaxation) or any(not (t >= 0) for t in schedule):
            raise ValueError(
                f"ccc_relaxation: expected {len(relaxation)} non-negative bounds (one per "
                f"stage of relaxation), got {ccc_relaxation!r}"
            )
    data = _data(system, task, state_constraints)
    options = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.mu_strategy": "adaptive",
        # IPOPT relaxes every bound and inequality by 1e-8 (relative) by default; for CCC's
        # strict lambda (y - ub) <= 0 that relaxation *is* the whole feasible set (a 1e-8
        # product let the cartpole plan push on a wall 3e-5 m away), so it is switched off.
        "ipopt.bound_relax_factor": 0.0,
    }
    options.update({k if "." in k else f"ipopt.{k}": v for k, v in (ipopt_options or {}).items()})
    nlp = _build(data, task, beta, q, options)
    if not nlp.relaxed:  # nothing depends on t: one stage is the whole problem
        relaxation, schedule = relaxation[-1:], schedule[-1:]

    def solve_nominal() -> Plan:
        # The noise-free contact-implicit problem: no uncertain channels, so the relaxed
        # complementarity on every channel and no ERM term; from the zero-input rollout.
        return _solve(
            system.deterministic(),
            task,
            method="erm",
            beta=0.0,
            delta_z=None,
            warm_start="rollout",
            relaxation=relaxation,
            ccc_relaxation=None,
            state_constraints=state_constraints,
            max_iter=max_iter,
            tol=tol,
            ipopt_options=ipopt_options,
        )

    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    u0, x_guess, lam_guess, source, warm_time = _initial_guess(
        system, task, warm_start, solve_nominal, nominal_options
    )
    guess = np.clip(
        np.concatenate([u0.ravel(), x_guess[1:].ravel(), lam_guess.ravel()]), nlp.lbx, nlp.ubx
    )
    stages, solve_time, multipliers, finite = [], 0.0, {}, True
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
    Q, R = np.asarray(task.Q), np.asarray(task.R)
    quadratic = float(np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u))
    unc = data.uncertain
    sigma = np.sqrt(psi[:, unc] ** 2 + SIGMA_FLOOR**2)  # as in the NLP
    erm_value = float(np.sum(np.asarray(erm_expectation(lam[:, unc], y[:, unc], sigma))))
    from ..plan import propagate_covariance  # the MIQPCC's propagation, for reference

    settings = {
        "beta": beta,
        "delta_z": None if q is None else float(delta_z),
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
        "max_iter": int(max_iter),
        "tol": float(tol),
        "casadi": ca.__version__,
    }
    return Plan(
        system=system,
        task=task,
        method=method,
        u=u,
        x=x,
        lam=lam,
        z=y <= task.epsilon,
        Sigma_x=propagate_covariance(system, task),
        psi=psi,
        objective=quadratic + beta * erm_value,
        status=status,
        gap=0.0,
        solve_time=solve_time,
        solver="ipopt",
        settings=settings,
    )


def plan_erm(
    system: SDLCS,
    task: Task,
    *,
    beta: float = 1e3,
    warm_start=None,
    relaxation: Sequence[float] = DEFAULT_RELAXATION,
    state_constraints: str = "terminal",
    max_iter: int = 3000,
    tol: float = 1e-8,
    ipopt_options: dict[str, Any] | None = None,
    nominal_options: dict[str, Any] | None = None,
) -> Plan:
    r"""The ERM baseline (Drnach and Zhao 2021): mean dynamics plus an expected-residual cost.

    $$\min\ \sum_{k<N} \bar x_k^\top Q\bar x_k + u_k^\top R u_k
    + \beta\sum_{k,\ i\ \text{uncertain}} \mathbb E[\min(\lambda_{k+1,i}, y_{k+1,i})^2]$$

    subject to the mean dynamics, $x_0$, input bounds, $0 \le \lambda \le \lambda_u$, the
    terminal set on $\bar x_N$, and the relaxed complementarity
    $\bar y_i \ge 0,\ \lambda_i\bar y_i \le t$ on the certain channels (see the module docstring).

    Arguments:
        system, task: what to plan for.
        beta: ERM weight $\beta$ (the paper uses 1e3, 1e4, 1e5).
        warm_start: where IPOPT starts. None or "deterministic" (default): this same NLP on
            `system.deterministic()` (the noise-free contact-implicit problem, relaxed
            complementarity on every channel), itself started from "rollout"; "rollout": zero
            input rolled out with the exact LCP; "nominal": the MIQP plan of
            `sdlcs_jax.plan.plan_nominal` (called with `nominal_options`; give it a
            `time_limit`, the sliding box's does not finish in 60 s); or any `Plan`.
            `settings["warm_start"]` records the source ("deterministic_nlp:<status>",
            "nominal_miqp:<status>", "rollout", "plan:<method>") and
            `settings["warm_start_solve_time"]` its solver time.
            Why the deterministic NLP and not the nominal MIQP plan by default: both are the
            noise-free contact-implicit plan (the issue's "nominal plan"), one as the NLP's own
            relaxation, one as the MIQP. Measured on the 12 stored N = 20 cases (warm start:
            the stored `<system>_nominal.json`), the MIQP start reaches the same local optimum
            on the cartpole (4 of 4) and the dual manipulators at beta = 1e3, 1e4 and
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

    Returns:
        A `Plan` with method "erm"; `status` is "optimal" (IPOPT: locally optimal),
        "acceptable", or IPOPT's word for the failure (e.g. "maximum_iterations_exceeded"),
        and the plan is returned either way. `psi` holds $\sigma_{k,i}$ at the solution.

    Example:
        >>> system, task = sdlcs_jax.systems.get("cartpole_softwalls", horizon=8)
        >>> plan = plan_erm(system, task, beta=1e3)
    """
    return _solve(
        system,
        task,
        method="erm",
        beta=beta,
        delta_z=None,
        warm_start=warm_start,
        relaxation=relaxation,
        ccc_relaxation=None,
        state_constraints=state_constraints,
        max_iter=max_iter,
        tol=tol,
        ipopt_options=ipopt_options,
        nominal_options=nominal_options,
    )


def plan_ccc(
    system: SDLCS,
    task: Task,
    *,
    delta_z: float = 0.5,
    beta: float = 1e3,
    warm_start=None,
    relaxation: Sequence[float] = DEFAULT_RELAXATION,
    ccc_relaxation: Sequence[float] = DEFAULT_CCC_RELAXATION,
    state_constraints: str = "terminal",
    max_iter: int = 3000,
    tol: float = 1e-8,
    ipopt_options: dict[str, Any] | None = None,
    nominal_options: dict[str, Any] | None = None,
) -> Plan:
    r"""The CCC baseline (Drnach, Zhang and Zhao 2021): ERM cost plus chance complementarity.

    For each uncertain channel, with $\beta_c = \theta_c = \Delta_z$,
    $l_b = -\sigma\Phi^{-1}(\beta_c)$ and $u_b = \sigma\Phi^{-1}(\theta_c)$:
    $\bar y - l_b \ge 0$, $\lambda \ge 0$, $\lambda(\bar y - u_b) \le 0$; at $\Delta_z = 1/2$,
    $l_b = u_b = 0$ (strict complementarity on the mean). Everything else is as in `plan_erm`.

    Arguments:
        system, task: what to plan for.
        delta_z: $\Delta_z \in [1/2, 1)$; below 1/2 the set admits no contact (ValueError).
        beta: ERM weight $\beta$.
        warm_start, relaxation, state_constraints, max_iter, tol, ipopt_options,
            nominal_options: as in `plan_erm`.
        ccc_relaxation: the homotopy schedule of $t_c$ in $\lambda(\bar y - u_b) \le t_c$, one
            value per stage of `relaxation`; the default ends at 0 (the method's constraint).

    Returns:
        A `Plan` with method "ccc" (status as in `plan_erm`).
    """
    return _solve(
        system,
        task,
        method="ccc",
        beta=beta,
        delta_z=delta_z,
        warm_start=warm_start,
        relaxation=relaxation,
        ccc_relaxation=ccc_relaxation,
        state_constraints=state_constraints,
        max_iter=max_iter,
        tol=tol,
        ipopt_options=ipopt_options,
        nominal_options=nominal_options,
    )


def residuals(plan: Plan) -> dict[str, float]:
    r"""The largest violation of each constraint family of an ERM or CCC plan (0 = satisfied).

    Arguments:
        plan: a plan made by `plan_erm` or `plan_ccc`.

    Returns:
        `dynamics` ($\max|\bar x_{k+1} - A\bar x_k - Bu_k - C\lambda_{k+1} - g|$), `inputs`,
        `lam_bounds`, `state` (the hard rows on the mean), `y_nonneg` and `comp` (certain
        channels: $\max(-\bar y)_+$ and $\max(\lambda\bar y - t)_+$), and for CCC `ccc_lb` and
        `ccc_ub` ($\max(l_b - \bar y)_+$, $\max(\lambda(\bar y - u_b))_+$).
    """
    if plan.method not in ("erm", "ccc"):
        raise ValueError(f"residuals: expected an ERM or CCC plan, got method {plan.method!r}")
    settings = plan.settings
    data = _data(plan.system, plan.task, settings["state_constraints"])
    u, x, lam = (np.asarray(a) for a in (plan.u, plan.x, plan.lam))
    task = plan.task
    pos = lambda a: float(np.max(a, initial=0.0)) if np.size(a) else 0.0  # noqa: E731
    dyn = x[1:] - (x[:-1] @ data.A.T + u @ data.B.T + lam @ data.C.T + data.g)
    y = x[:-1] @ data.D.T + u @ data.E.T + lam @ data.F.T + data.h
    state = [data.G[l] @ x[k] - data.b[l] for l, k in zip(*np.nonzero(data.active), strict=True)]
    cert = ~data.uncertain
    out = {
        "dynamics": float(np.max(np.abs(dyn))),
        "inputs": pos(np.concatenate([np.asarray(task.u_min) - u, u - np.asarray(task.u_max)])),
        "lam_bounds": pos(np.concatenate([-lam, lam - np.asarray(task.lambda_u)])),
        "state": pos(np.asarray(state)),
        "y_nonneg": pos(-y[:, cert]),
        "comp": pos(lam[:, cert] * y[:, cert] - settings["comp_tol"]),
    }
    if plan.method == "ccc":
        q = float(norm.ppf(settings["delta_z"]))
        sigma = np.sqrt(np.square(np.asarray(plan.psi)) + SIGMA_FLOOR**2)[:, data.uncertain]
        yu, lu = y[:, data.uncertain], lam[:, data.uncertain]
        out["ccc_lb"] = pos(-sigma * q - yu)
        out["ccc_ub"] = pos(lu * (yu - sigma * q) - settings["ccc_relaxation"][-1])
    return out
