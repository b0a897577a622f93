r"""The ERM and CCC baselines' nonlinear programs (MPCCs): their data, their CasADi build, and
the residuals of a solved plan.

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
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from scipy.stats import norm

from ..._lcs import SDLCS
from ..._options import STATE_CONSTRAINT_MODES, StateConstraints, check_choice
from ..._plan import Plan
from ..._task import Task, check_dimensions
from ._erm import erm_casadi

#: Final relaxation of the certain channels' $\lambda_i y_i \le t$ (the usual NLP treatment).
COMP_TOL = 1e-4
DEFAULT_RELAXATION = (1e-1, 1e-2, 1e-3, COMP_TOL)
DEFAULT_CCC_RELAXATION = (1e-1, 1e-2, 1e-3, 0.0)
#: $\sigma$ is computed as $\sqrt{s^2 + \sigma_f^2}$ in the NLP so that it is smooth at $s = 0$.
SIGMA_FLOOR = 1e-10


@dataclasses.dataclass(frozen=True)
class NLPData:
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


def nlp_data(system: SDLCS, task: Task, state_constraints: StateConstraints) -> NLPData:
    check_choice("state_constraints", state_constraints, STATE_CONSTRAINT_MODES)
    check_dimensions(system, task)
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
    return NLPData(
        **m, std=std, dD=dD, dE=dE, dF=dF, dh=dh, V=V, uncertain=uncertain, G=G, b=b, active=active
    )


def channel_std(data: NLPData, x, u, lam) -> np.ndarray:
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


def ccc_quantile(delta_z: float) -> float:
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


@dataclasses.dataclass(frozen=True)
class NLP:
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


def build_nlp(data: NLPData, task: Task, beta: float, q: float | None, options: dict) -> NLP:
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

    # Python ints: casadi's index types take no numpy integers
    cert = [int(i) for i in np.flatnonzero(~data.uncertain)]
    unc = [int(i) for i in np.flatnonzero(data.uncertain)]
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
        if unc:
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
    return NLP(
        solver=solver,
        lbx=np.concatenate([np.tile(np.asarray(task.u_min), N), -inf, np.zeros(N * nc)]),
        ubx=np.concatenate([np.tile(np.asarray(task.u_max), N), inf, np.tile(lam_u, N)]),
        lbg=np.array([lo for _, lo, _ in rows]),
        ubg_fixed=np.array([hi for _, _, hi in rows]),
        comp_rows=np.asarray(comp, dtype=int),
        ccc_rows=np.asarray(ccc, dtype=int),
    )


def residuals(plan: Plan) -> dict[str, float]:
    r"""The largest violation of each constraint family of an ERM or CCC plan (0 = satisfied).

    Arguments:
        plan: a plan made by `ERM` or `CCC` (`plan_erm`, `plan_ccc`).

    Returns:
        `dynamics` ($\max|\bar x_{k+1} - A\bar x_k - Bu_k - C\lambda_{k+1} - g|$), `inputs`,
        `lam_bounds`, `state` (the hard rows on the mean), `y_nonneg` and `comp` (certain
        channels: $\max(-\bar y)_+$ and $\max(\lambda\bar y - t)_+$), and for CCC `ccc_lb` and
        `ccc_ub` ($\max(l_b - \bar y)_+$, $\max(\lambda(\bar y - u_b))_+$).
    """
    if plan.method not in ("erm", "ccc"):
        raise ValueError(f"residuals: expected an ERM or CCC plan, got method {plan.method!r}")
    settings = plan.settings
    data = nlp_data(plan.system, plan.task, settings["state_constraints"])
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
