r"""The decision-independent numbers of the deterministic equivalent (one place for all).

For every step $k = 0..N-1$ and channel $i$ the MIQPCC of the paper reads

$$z_0 + z_1 = 1,\quad 0 \le \lambda \le M_\lambda z_0,\quad \lambda \le \lambda_u,$$
$$\zeta\psi z_0 + (\epsilon + \eta\psi) z_1 \;\le\; \bar y \;\le\; (\epsilon - \zeta\psi) z_0
+ M_y z_1,$$

and every state row $a_l^\top\bar x_k \le b_l - \alpha_l\kappa_{l,k}$. `Coefficients` holds
$\psi$, the mode bands and the two big-M arrays ($M_\lambda = M_y = M$, the paper's constant,
unless bound tightening replaced them by valid per-(k, i) bounds). z is stored as one binary
per (k, i): $z = z_0$ (True = contact), $z_1 = 1 - z$.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.stats import norm

from ..._allocation import RiskAllocation
from ..._covariance import propagate_covariance, y_std
from ..._lcs import SDLCS
from ..._options import CONTACT_FORMS, Contact, check_choice
from ..._task import Task


@dataclasses.dataclass(frozen=True)
class RiskMultipliers:
    r"""The standard-normal quantiles of the deterministic equivalents.

    Arguments:
        alpha: $\Phi^{-1}(1 - r_l)$ per state constraint row $l$ (its stated risk $r_l$).
        theta: $\Delta / (2 N n_c)$, each complementarity chance constraint's risk.
        zeta: $\Phi^{-1}(1 - \theta/2)$ (the contact mode's two one-sided halves).
        eta: $\Phi^{-1}(1 - \theta)$ (the no-contact mode).
    """

    alpha: np.ndarray
    theta: float
    zeta: float
    eta: float


def risk_multipliers(task: Task, nc: int) -> RiskMultipliers:
    r"""$\alpha_l$, $\theta$, $\zeta$, $\eta$ of the paper's MIQPCC for `task`."""
    _, _, risk, _ = task.constraint_arrays()
    theta = task.comp_risk(nc)
    return RiskMultipliers(
        alpha=norm.isf(risk),
        theta=float(theta),
        zeta=float(norm.isf(theta / 2.0)),
        eta=float(norm.isf(theta)),
    )


@dataclasses.dataclass(frozen=True)
class Coefficients:
    r"""Constants of one MIQPCC instance.

    Arguments:
        Sigma_x: `(N+1, nx, nx)` state covariances.
        psi: `(N, nc)`, $\psi_{k,i} = \sqrt{\Sigma_{y_{k+1},ii}}$.
        mult: $\alpha_l, \theta, \zeta, \eta$.
        kappa: `(L, N+1)`, $\sqrt{a_l^\top\Sigma_{x_k}a_l}$.
        state_rhs: `(L, N+1)`, $b_l - \alpha_l\kappa_{l,k}$ (used where `active`).
        active: `(L, N+1)` bool, the steps each row applies at.
        G: `(L, nx)` rows $a_l^\top$.
        contact_lo, contact_hi: `(N, nc)`, $\zeta\psi$ and $\epsilon - \zeta\psi$.
        free_lo: `(N, nc)`, $\epsilon + \eta\psi$.
        lam_big, y_big: `(N, nc)`, $M_\lambda$ and $M_y$.
        forced: `(N, nc)` int8: 1 = contact forced, 0 = no contact forced, -1 = free
            (set where the pre-check or tightening proved one mode impossible).
        u_lo, u_hi: `(N, nu)` input bounds: the task's, intersected with the cost cutoff
            where one was applied (`with_cost_cutoff`).
        contact: the contact form, one of `CONTACT_FORMS`.
        cost_cutoff: the objective bound behind `u_lo`, `u_hi` (None: the task's bounds).
    """

    Sigma_x: np.ndarray
    psi: np.ndarray
    mult: RiskMultipliers
    kappa: np.ndarray
    state_rhs: np.ndarray
    active: np.ndarray
    G: np.ndarray
    contact_lo: np.ndarray
    contact_hi: np.ndarray
    free_lo: np.ndarray
    lam_big: np.ndarray
    y_big: np.ndarray
    forced: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    contact: Contact = "paper"
    cost_cutoff: float | None = None
    allocation: RiskAllocation | None = None

    def comp_quantiles(self) -> tuple[np.ndarray, np.ndarray]:
        r"""`(N, nc)` arrays $\zeta_{k,i}$ and $\eta_{k,i}$ (the uniform split's scalars
        everywhere unless `allocation` gives per-(k, i) risks)."""
        if self.allocation is None:
            shape = self.psi.shape
            return np.full(shape, self.mult.zeta), np.full(shape, self.mult.eta)
        theta = self.allocation.comp
        return norm.isf(theta / 2.0), norm.isf(theta)

    def replace(self, **changes) -> Coefficients:
        return dataclasses.replace(self, **changes)


def coefficients(
    system: SDLCS,
    task: Task,
    *,
    contact: Contact = "paper",
    Sigma_x: np.ndarray | None = None,
    allocation: RiskAllocation | None = None,
) -> Coefficients:
    r"""The paper's constants for `(system, task)`, with the constant big-M `task.big_m`.

    Arguments:
        system, task: the problem.
        contact: "paper" (contact band $[\zeta\psi, \epsilon - \zeta\psi]$) or "lcp" (contact
            band $[0, 0]$: the noise-free LCP's $y = 0$; no-contact keeps
            $\bar y \ge \epsilon + \eta\psi$).
        Sigma_x: `(N+1, nx, nx)` state covariances to use (default: `propagate_covariance`,
            the paper's; see also `propagate_covariance_along_modes`).
    """
    check_choice("contact", contact, CONTACT_FORMS)
    N, nc = task.horizon, system.nc
    if Sigma_x is None:
        Sigma_x = propagate_covariance(system, task)
    Sigma_x = np.asarray(Sigma_x, dtype=np.float64)
    if Sigma_x.shape != (N + 1, system.nx, system.nx):
        raise ValueError(
            f"Sigma_x: expected shape {(N + 1, system.nx, system.nx)}, got {Sigma_x.shape}"
        )
    ps = y_std(system, task, Sigma_x)
    mult = risk_multipliers(task, nc)
    G, b, risk, active = task.constraint_arrays()
    kappa = np.sqrt(np.clip(np.einsum("li,kij,lj->lk", G, Sigma_x, G), 0.0, None))
    eps, M = task.epsilon, task.big_m
    state_rhs = b[:, None] - mult.alpha[:, None] * kappa
    zeta: float | np.ndarray = mult.zeta
    eta: float | np.ndarray = mult.eta
    if allocation is not None:
        allocation.check(task, nc, "allocation")
        # inactive entries keep the row's own risk: their constants are never used
        alpha = norm.isf(np.where(active, allocation.state, risk[:, None]))
        state_rhs = b[:, None] - alpha * kappa
        if allocation.backoffs is not None:
            state_rhs = np.where(active, b[:, None] - allocation.backoffs, state_rhs)
        zeta, eta = norm.isf(allocation.comp / 2.0), norm.isf(allocation.comp)
    return Coefficients(
        Sigma_x=Sigma_x,
        psi=ps,
        mult=mult,
        kappa=kappa,
        state_rhs=state_rhs,
        active=active,
        G=G,
        contact_lo=zeta * ps if contact == "paper" else np.zeros((N, nc)),
        contact_hi=eps - zeta * ps if contact == "paper" else np.zeros((N, nc)),
        free_lo=eps + eta * ps,
        lam_big=np.full((N, nc), M),
        y_big=np.full((N, nc), M),
        forced=np.full((N, nc), -1, dtype=np.int8),
        u_lo=np.broadcast_to(np.asarray(task.u_min, dtype=np.float64), (N, task.nu)).copy(),
        u_hi=np.broadcast_to(np.asarray(task.u_max, dtype=np.float64), (N, task.nu)).copy(),
        contact=contact,
        allocation=allocation,
    )


def with_cost_cutoff(coef: Coefficients, task: Task, cutoff: float) -> Coefficients:
    r"""Input bounds implied by an objective bound: every optimum has cost $\le J$.

    Each term of the cost is non-negative, so at an optimum
    $u_k^\top R u_k \le J - \bar x_0^\top Q \bar x_0$ and hence
    $|u_{k,j}| \le \sqrt{(J - \bar x_0^\top Q\bar x_0)\,(R^{-1})_{jj}}$. With $J$ the cost
    of a feasible point (an incumbent) these bounds cut off no optimum: the optimal value is
    unchanged and a lower bound of the restricted problem is one of the original.

    Arguments:
        coef: the current constants.
        task: the task (Q, R, x0).
        cutoff: $J$, the cost of a known feasible point.
    """
    R = np.asarray(task.R, dtype=np.float64)
    if not np.all(np.linalg.eigvalsh(R) > 0):
        return coef
    x0 = np.asarray(task.x0, dtype=np.float64)
    budget = float(cutoff) - float(x0 @ np.asarray(task.Q) @ x0)
    # a margin so that rounding never cuts off the incumbent itself
    budget = max(budget, 0.0) * (1 + 1e-6) + 1e-9
    radius = np.sqrt(budget * np.diag(np.linalg.inv(R)))
    return coef.replace(
        u_lo=np.maximum(coef.u_lo, -radius[None, :]),
        u_hi=np.minimum(coef.u_hi, radius[None, :]),
        cost_cutoff=float(cutoff),
    )
