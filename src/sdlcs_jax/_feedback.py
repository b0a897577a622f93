r"""Feedback policies: the plan's contact modes linearised, time-varying LQR gains along them,
the closed-loop covariance, and the noise-free replay of a policy.

A plan with gains $K$ is the policy

$$u_k = \mathrm{clip}(\bar u_k + K_k(x_k - \bar x_k),\ u_{min},\ u_{max}).$$

Mode-linearised dynamics (the model of `sigma_x="modes"`): at step k let $a$ be the channels
the plan has in contact ($z_{k,i}$ True). On the exact LCP those keep $y_a = 0$, so
$\lambda_a = -F_{aa}^{-1}(D_a x + E_a u + h_a + v_a)$ and, to first order in the deviations,

$$\delta x_{k+1} = A_k\delta x_k + B_k\delta u_k + \ldots,\quad
A_k = A - C_{:,a}F_{aa}^{-1}D_{a,:},\quad B_k = B - C_{:,a}F_{aa}^{-1}E_{a,:}.$$

Where $F_{aa}$ is singular (sticking friction) the step keeps $A$, $B$ (the paper's model);
those steps are reported (`ModeDynamics.paper_steps`). A mode whose pair $(A_k, B_k)$ is not
controllable (an arm out of contact cannot move the box) is reported too
(`ModeDynamics.uncontrollable`): the Riccati recursion needs no inverse of it (its only
inverse is of $R + B_k^\top P B_k$, positive definite for $R \succ 0$), so the gains there
act on what the inputs can reach and leave the rest to the open-loop spread.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._covariance import covariance_parts, sigma_cl
from ._lcs import SDLCS
from ._plan import Plan
from ._simulate import Trajectory, simulate
from ._task import Task

__all__ = [
    "ClosedLoop",
    "ModeDynamics",
    "closed_loop_covariance",
    "force_variances",
    "lqr_gains",
    "mode_dynamics",
    "simulate_policy",
    "with_gains",
]

#: The condition number above which a contact set's F_aa counts as singular (as in
#: `propagate_covariance_along_modes`).
SINGULAR_COND = 1e12


class ModeDynamics(NamedTuple):
    """The plan's modes linearised (module docstring), one entry per step k = 0..N-1."""

    A: np.ndarray  # (N, nx, nx) A_k
    B: np.ndarray  # (N, nx, nu) B_k
    Kc: list  # per step: C_{:,a} F_aa^{-1} (nx, |a|), or None (no contact / paper step)
    channels: list  # per step: the channels a in contact (index arrays)
    paper_steps: list[int]  # steps whose F_aa is singular: A, B kept
    uncontrollable: list[tuple[int, int]]  # (k, dimension of the uncontrollable subspace)


def _uncontrollable_dim(A: np.ndarray, B: np.ndarray) -> int:
    """nx - rank [B, AB, ..., A^{nx-1} B] (a relative tolerance on the singular values)."""
    nx = A.shape[0]
    blocks, M = [], B
    for _ in range(nx):
        blocks.append(M)
        M = A @ M
    ctrb = np.concatenate(blocks, axis=1)
    if not np.any(ctrb):
        return nx
    s = np.linalg.svd(ctrb, compute_uv=False)
    return nx - int(np.count_nonzero(s > 1e-9 * s[0]))


def mode_dynamics(system: SDLCS, task: Task, z) -> ModeDynamics:
    """The linearised dynamics along the modes `z` (N, nc) at the nominal matrices."""
    z = np.asarray(z, dtype=bool)
    N = task.horizon
    if z.shape != (N, system.nc):
        raise ValueError(f"z: expected shape {(N, system.nc)}, got {z.shape}")
    A, B, C, D, E, F = (np.asarray(getattr(system.nominal, f), dtype=np.float64) for f in "ABCDEF")
    As, Bs, Kcs, chans, paper, unctrl = [], [], [], [], [], []
    for k in range(N):
        a = np.flatnonzero(z[k])
        Ak, Bk, Kc = A, B, None
        if a.size:
            Faa = F[np.ix_(a, a)]
            if np.linalg.cond(Faa) > SINGULAR_COND:
                paper.append(k)
            else:
                Kc = C[:, a] @ np.linalg.inv(Faa)
                Ak, Bk = A - Kc @ D[a, :], B - Kc @ E[a, :]
        As.append(Ak)
        Bs.append(Bk)
        Kcs.append(Kc)
        chans.append(a)
        dim = _uncontrollable_dim(Ak, Bk)
        if dim:
            unctrl.append((k, dim))
    return ModeDynamics(np.array(As), np.array(Bs), Kcs, chans, paper, unctrl)


def _weight(M, n: int, name: str, *, definite: bool) -> np.ndarray:
    M = np.asarray(M, dtype=np.float64)
    if M.shape != (n, n):
        raise ValueError(f"{name}: expected shape {(n, n)}, got {M.shape}")
    if not np.all(np.isfinite(M)) or not np.allclose(M, M.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{name}: expected a finite symmetric matrix")
    low = float(np.linalg.eigvalsh(M).min()) if n else 1.0
    if definite and not low > 0:
        raise ValueError(
            f"{name}: expected a positive definite weight (smallest eigenvalue {low:.3g}); "
            "the Riccati recursion inverts R + B' P B"
        )
    if low < -1e-12 * max(float(np.abs(M).max()), 1e-300):
        raise ValueError(f"{name}: expected a positive semidefinite weight")
    return M


def lqr_gains(
    system: SDLCS,
    task: Task,
    plan: Plan | None = None,
    *,
    Q=None,
    R=None,
    Qf=None,
    z=None,
) -> np.ndarray:
    r"""Time-varying LQR gains $K_0..K_{N-1}$ along the plan's contact modes.

    Minimises $\sum_k \delta x_k^\top Q\,\delta x_k + \delta u_k^\top R\,\delta u_k +
    \delta x_N^\top Q_f\,\delta x_N$ for the mode-linearised deviation dynamics
    (`mode_dynamics`, the module docstring): $P_N = Q_f$,
    $K_k = -(R + B_k^\top P_{k+1}B_k)^{-1}B_k^\top P_{k+1}A_k$,
    $P_k = Q + A_k^\top P_{k+1}(A_k + B_kK_k)$.

    Arguments:
        system, task: the problem.
        plan: the plan whose modes `plan.z` are followed (or give `z`).
        Q: state weight (nx, nx), PSD; default the identity (the benchmarks' task Q is 0,
            which would give K = 0: the deviation weights are the user's choice).
        R: input weight (nu, nu), positive definite; default the identity.
        Qf: terminal weight; default `Q`.
        z: the modes (N, nc), instead of `plan`.

    Returns:
        `(N, nu, nx)` float64 gains, for `with_gains(plan, K)`.
    """
    if z is None:
        if plan is None:
            raise ValueError("lqr_gains: give the plan (its modes) or z")
        z = plan.z
    nx, nu = system.nx, system.nu
    Qm = _weight(np.eye(nx) if Q is None else Q, nx, "Q", definite=False)
    Rm = _weight(np.eye(nu) if R is None else R, nu, "R", definite=True)
    P = _weight(Qm if Qf is None else Qf, nx, "Qf", definite=False)
    dyn = mode_dynamics(system, task, z)
    K = np.zeros((task.horizon, nu, nx))
    for k in range(task.horizon - 1, -1, -1):
        Ak, Bk = dyn.A[k], dyn.B[k]
        S = Rm + Bk.T @ P @ Bk
        K[k] = -np.linalg.solve(S, Bk.T @ P @ Ak)
        P = Qm + Ak.T @ P @ (Ak + Bk @ K[k])
        P = 0.5 * (P + P.T)
    return K


class ClosedLoop(NamedTuple):
    """The closed-loop covariances along the modes (`closed_loop_covariance`)."""

    Sigma_x: np.ndarray  # (N+1, nx, nx)
    Sigma_u: np.ndarray  # (N, nu, nu): K_k Sigma_x_k K_k^T, the spread of the policy inputs
    paper_steps: list[int]  # steps whose F_aa is singular (the paper's A, B kept)
    uncontrollable: list[tuple[int, int]]  # (k, uncontrollable dimension) of the mode


def closed_loop_covariance(system: SDLCS, task: Task, z, K, *, forces=None) -> ClosedLoop:
    r"""$\Sigma_{x_k}$ under the policy with gains `K` along the modes `z` (first order).

    $$\Sigma_{x_{k+1}} = (A_k + B_kK_k)\Sigma_{x_k}(A_k + B_kK_k)^\top + W
    + \Sigma_{C\lambda}(\lambda_u) + K^c_k(V_{aa} + \Sigma_{F\lambda,aa})K_k^{c\top},$$

    $K^c_k = C_{:,a}F_{aa}^{-1}$ (zero without contact or at a paper step), and the inputs'
    spread $\Sigma_{u_k} = K_k\Sigma_{x_k}K_k^\top$. With K = 0 it is
    `propagate_covariance_along_modes`; exact (no saturation, no mode switch) for a linear
    system with Gaussian noise. Saturation is not modelled (the planner bounds its chance).

    `forces` (N, nc), default None: the paper's worst case, $\Sigma_{C\lambda}$ and
    $\Sigma_{F\lambda}$ at $\lambda = \lambda_u$ at every step. Given (e.g. the plan's own
    $\bar\lambda$, `feedback_forces="planned"`), step k uses the first-order spread at
    $\lambda = $ `forces[k]`: $\sum_j\sigma_j^2((\partial C/\partial\theta_j)\bar\lambda_k)^2$
    and the same for F (`force_variances`). On the dual manipulators the worst case
    $\lambda_u = 5$ against planned arm forces of 1.1-1.8 is what makes the default
    over-predict the box's terminal spread about 2x (docs/feedback.md).
    """
    K = np.asarray(K, dtype=np.float64)
    N, nx, nu = task.horizon, system.nx, system.nu
    if K.shape != (N, nu, nx):
        raise ValueError(f"K: expected shape {(N, nu, nx)}, got {K.shape}")
    dyn = mode_dynamics(system, task, z)
    V = np.asarray(system.V, dtype=np.float64)
    W = np.asarray(system.W, dtype=np.float64)
    if forces is None:  # the paper's worst case, the same at every step
        step_noise = np.broadcast_to(sigma_cl(system, task.lambda_u) + W, (N, nx, nx))
        f_var = covariance_parts(system, task, mode="paper")["F lambda_u"]
    else:
        lam = np.asarray(forces, dtype=np.float64)
        if lam.shape != (N, system.nc) or not np.all(np.isfinite(lam)) or np.any(lam < 0):
            raise ValueError(
                f"forces: expected finite non-negative contact forces of shape "
                f"{(N, system.nc)}, got shape {lam.shape}"
            )
        c_var, f_var = force_variances(system, lam)
        step_noise = np.einsum("ki,ij->kij", c_var, np.eye(nx)) + W
    Sx = np.zeros((N + 1, nx, nx))
    Su = np.zeros((N, nu, nu))
    Sx[0] = np.asarray(task.Sigma0, dtype=np.float64)
    for k in range(N):
        Acl = dyn.A[k] + dyn.B[k] @ K[k]
        nxt = Acl @ Sx[k] @ Acl.T + step_noise[k]
        Kc, a = dyn.Kc[k], dyn.channels[k]
        if Kc is not None:
            nxt = nxt + Kc @ (V[np.ix_(a, a)] + np.diag(f_var[k, a])) @ Kc.T
        Sx[k + 1] = 0.5 * (nxt + nxt.T)
        Su[k] = K[k] @ Sx[k] @ K[k].T
    return ClosedLoop(Sx, 0.5 * (Su + np.swapaxes(Su, 1, 2)), dyn.paper_steps, dyn.uncontrollable)


def force_variances(system: SDLCS, forces) -> tuple[np.ndarray, np.ndarray]:
    r"""The parametric spread of $C\lambda$ and $F\lambda$ at given contact forces.

    For forces $\lambda_k$ (N, nc): $\sum_j \sigma_j^2((\partial C/\partial\theta_j)
    \lambda_k)^2$ per state, `(N, nx)`, and the same with $\partial F/\partial\theta_j$ per
    channel, `(N, nc)` (independent parameters; the first-order spread at $\lambda_k$, where
    the paper takes the worst case over $0 \le \lambda \le \lambda_u$).
    """
    lam = np.asarray(forces, dtype=np.float64)
    c_var = np.zeros((lam.shape[0], system.nx))
    f_var = np.zeros((lam.shape[0], system.nc))
    std = system.param_std
    for name, sens in system.sensitivities().items():
        dC = np.asarray(sens.C, dtype=np.float64)
        dF = np.asarray(sens.F, dtype=np.float64)
        c_var += std[name] ** 2 * (lam @ dC.T) ** 2
        f_var += std[name] ** 2 * (lam @ dF.T) ** 2
    return c_var, f_var


def with_gains(plan: Plan, K) -> Plan:
    """`plan` as the policy with gains `K` (N, nu, nx), validated (shape, finite).

    K = 0 gives the open-loop plan back (written as sdlcs-plan/1, verified as before).
    """
    return plan.replace(K=K)


def simulate_policy(plan: Plan, *, params=None, x0=None, w=None, v=None, K=None) -> Trajectory:
    """One rollout of `plan`'s policy (exact LCP per step, numpy): the reference simulator
    with $u_k = \\mathrm{clip}(\\bar u_k + K_k(x_k - \\bar x_k), u_{min}, u_{max})$.

    Arguments:
        plan: the plan (its gains unless `K` is given).
        params: physical parameters (default nominal); x0 (default the task's);
        w, v: additive noise (N, nx), (N, nc) (default zero).
    """
    task = plan.task
    K = np.asarray(plan.K if K is None else K, dtype=np.float64)
    ubar, xbar = np.asarray(plan.u), np.asarray(plan.x)
    lo, hi = np.asarray(task.u_min), np.asarray(task.u_max)

    def policy(k: int, xk: np.ndarray) -> np.ndarray:
        return np.clip(ubar[k] + K[k] @ (xk - xbar[k]), lo, hi)

    return simulate(
        plan.system,
        task.x0 if x0 is None else x0,
        ubar,
        params=params,
        w=w,
        v=v,
        epsilon=task.epsilon,
        policy=policy,
    )
