r"""The planners' model of the uncertainty: state covariance propagation and $\Sigma_y$ in its
three readings (`Task.sigma_y`), from the SDLCS's parameter sensitivities and noise.

Everything here is independent of the decisions: the paper takes the worst case
$\lambda = \lambda_u$ for the parametric part of $C\lambda$ and $F\lambda$, so $\Sigma_{x_k}$,
$\kappa$ and $\psi$ are constants and the planning problem stays an MIQP.

Worst case, precisely: for one uncertain parameter $\theta_j$ (std $\sigma_j$) and one row
$i$, the random part of $c + s^\top\lambda$ is $\sigma_j (c + s^\top \lambda)$ with
$s = \partial F_{i,:}/\partial\theta_j$, $c = \partial h_i/\partial\theta_j$; its largest
magnitude over $0 \le \lambda \le \lambda_u$ is
$\max(|c + s_+^\top\lambda_u|, |c + s_-^\top\lambda_u|)$ (a linear form takes its extremes at
vertices). That is the value at $\lambda_u$ whenever the row's sensitivities share one sign,
as in all three benchmarks, and an upper bound otherwise. Contributions of different
parameters add (independent parameters, assumption 3 of the paper: diagonal covariances).
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np

from ._lcs import SDLCS
from ._options import SIGMA_Y_MODES, SigmaY, check_choice
from ._task import Task

__all__ = [
    "covariance_parts",
    "propagate_covariance",
    "propagate_covariance_along_modes",
    "sigma_cl",
    "sigma_y",
    "y_std",
]

# Matrices whose parameter sensitivity would make Sigma depend on the decisions (x, u).
_DECISION_DEPENDENT = ("A", "B", "D", "E")


def _worst_abs(s: np.ndarray, c: np.ndarray, lambda_u: np.ndarray) -> np.ndarray:
    r"""Row-wise $\max_{0\le\lambda\le\lambda_u} |c_i + s_i^\top \lambda|$."""
    hi = c + np.clip(s, 0.0, None) @ lambda_u
    lo = c + np.clip(s, None, 0.0) @ lambda_u
    return np.maximum(np.abs(hi), np.abs(lo))


def _sensitivities(system: SDLCS) -> dict[str, dict[str, np.ndarray]]:
    return {
        name: {f: np.asarray(v, dtype=np.float64) for f, v in lcs.as_dict().items()}
        for name, lcs in system.sensitivities().items()
    }


def _check_supported(system: SDLCS, sigma_y_mode: SigmaY) -> None:
    """The "parametric" and "full" readings refuse sensitivities they cannot honour."""
    if sigma_y_mode == "paper":
        return
    for name, sens in _sensitivities(system).items():
        for f in _DECISION_DEPENDENT + ("g",):
            if np.any(sens[f] != 0.0):
                raise ValueError(
                    f"sigma_y={sigma_y_mode!r}: parameter {name!r} enters {f}; its effect on "
                    f"y or x would depend on the decisions (or is not modelled by the "
                    f"planner's propagation), which this planner does not support. Use "
                    f'sigma_y="paper" (only C lambda and F lambda random, the paper\'s '
                    f"assumption 3)."
                )


def sigma_cl(system: SDLCS, lambda_u) -> np.ndarray:
    r"""$\Sigma_{C\lambda}(\lambda_u)$: the diagonal worst-case covariance of $C\lambda$.

    Arguments:
        system: the SDLCS (its sensitivities $\partial C/\partial\theta_j$ are used).
        lambda_u: per-channel upper bound of $\lambda$.

    Returns:
        `(nx, nx)` diagonal matrix
        $\sum_j \sigma_j^2 \max_{0\le\lambda\le\lambda_u}((\partial C/\partial\theta_j)\lambda)^2$.
    """
    lambda_u = np.asarray(lambda_u, dtype=np.float64)
    var = np.zeros(system.nx)
    std = system.param_std
    for name, sens in _sensitivities(system).items():
        var += std[name] ** 2 * _worst_abs(sens["C"], np.zeros(system.nx), lambda_u) ** 2
    return np.diag(var)


def propagate_covariance(system: SDLCS, task: Task) -> np.ndarray:
    r"""State covariances $\Sigma_{x_0}..\Sigma_{x_N}$ of the planner.

    $\Sigma_{x_{k+1}} = A\Sigma_{x_k}A^\top + \Sigma_{C\lambda}(\lambda_u) + W$,
    $\Sigma_{x_0} = $ `task.Sigma0`.

    Arguments:
        system: the SDLCS.
        task: the task (horizon, Sigma0, lambda_u).

    Returns:
        `(N+1, nx, nx)` array.
    """
    # no channel in contact: the contact forces do not respond to the state
    no_contact = np.zeros((task.horizon, system.nc), dtype=bool)
    return propagate_covariance_along_modes(system, task, no_contact)


@overload
def propagate_covariance_along_modes(
    system: SDLCS, task: Task, z, *, return_fallback: Literal[False] = False
) -> np.ndarray: ...


@overload
def propagate_covariance_along_modes(
    system: SDLCS, task: Task, z, *, return_fallback: Literal[True]
) -> tuple[np.ndarray, list[int]]: ...


def propagate_covariance_along_modes(
    system: SDLCS, task: Task, z, *, return_fallback: bool = False
) -> np.ndarray | tuple[np.ndarray, list[int]]:
    r"""State covariances with the contact forces' response to the state, along modes `z`.

    The paper treats $\lambda$ as deterministic (its assumption 2), so `propagate_covariance`
    ignores that a contact force reacts to the state: a soft wall is a spring. On the exact
    LCP, a channel set $a$ in contact (y = 0) has $\lambda_a = -F_{aa}^{-1}(D_a x + E_a u +
    h_a + v_a)$, so to first order in the deviations

    $$\Sigma_{x_{k+1}} = A_k\Sigma_{x_k}A_k^\top + W + \Sigma_{C\lambda}(\lambda_u)
    + K_k(V_{aa} + \Sigma_{F\lambda,aa})K_k^\top,\quad K_k = C_{:,a}F_{aa}^{-1},\quad
    A_k = A - K_k D_{a,:},$$

    with $a$ the channels in contact at step k ($z_{k,i}$ True), the paper's worst-case
    $\Sigma_{C\lambda}$ and $\Sigma_{F\lambda}$ (at $\lambda_u$), and no change where no
    channel is in contact. It is exact for samples that stay in the planned modes (linear
    dynamics in each mode); with every $z$ False it equals `propagate_covariance`.

    Where $F_{aa}$ is singular (sticking friction: the friction force is not a function of the
    state through this channel set alone), the step falls back to the paper's propagation,
    and `return_fallback` lists those steps.

    Arguments:
        system, task: the problem (nominal A, C, D, F; W, V; Sigma0; lambda_u).
        z: `(N, nc)` bool, the planned contact modes.
        return_fallback: also return the steps that used the paper's propagation.

    Returns:
        `(N+1, nx, nx)` array (and the list of fallback steps).
    """
    z = np.asarray(z, dtype=bool)
    N, nc = task.horizon, system.nc
    if z.shape != (N, nc):
        raise ValueError(f"z: expected shape {(N, nc)}, got {z.shape}")
    nom = system.nominal
    A, C, D, F = (np.asarray(getattr(nom, f), dtype=np.float64) for f in "ACDF")
    V = np.asarray(system.V, dtype=np.float64)
    step_noise = sigma_cl(system, task.lambda_u) + np.asarray(system.W, dtype=np.float64)
    # (N, nc), needed only where some channel is in contact
    f_var = covariance_parts(system, task, mode="paper")["F lambda_u"] if z.any() else None
    out = np.zeros((N + 1, system.nx, system.nx))
    out[0] = np.asarray(task.Sigma0, dtype=np.float64)
    fallback: list[int] = []
    extra: float | np.ndarray  # the contact response's term, 0.0 at a step with none
    for k in range(N):
        a = np.flatnonzero(z[k])
        Ak, extra = A, 0.0
        Faa = F[np.ix_(a, a)]
        if a.size and np.linalg.cond(Faa) > 1e12:
            fallback.append(k)
        elif a.size:
            if f_var is None:  # a channel in contact at step k means z.any()
                raise AssertionError("propagate_covariance_along_modes: f_var not computed")
            K = C[:, a] @ np.linalg.inv(Faa)
            Ak = A - K @ D[a, :]
            extra = K @ (V[np.ix_(a, a)] + np.diag(f_var[k, a])) @ K.T
        nxt = Ak @ out[k] @ Ak.T + step_noise + extra
        out[k + 1] = 0.5 * (nxt + nxt.T)
    return (out, fallback) if return_fallback else out


def covariance_parts(
    system: SDLCS, task: Task, Sigma_x: np.ndarray | None = None, mode: SigmaY | None = None
) -> dict[str, np.ndarray]:
    r"""The named contributions to $\mathrm{diag}\,\Sigma_{y_{k+1}}$, each `(N, nc)`.

    Keys (present only where the reading includes them):
    `"F lambda_u"` (parametric part of $F\lambda$ at the worst case, every reading),
    `"V"` (additive noise, every reading), `"F lambda_u + h"` replaces `"F lambda_u"` in
    "parametric" and "full" (the parameter's joint effect on $F\lambda + h$), and
    `"D Sigma_x D^T"` ("full": the state's uncertainty, $y_{k+1}$ depends on $x_k$).

    Arguments:
        system, task: the problem.
        Sigma_x: the state covariances (default `propagate_covariance(system, task)`).
        mode: the reading (default `task.sigma_y`).
    """
    mode = task.sigma_y if mode is None else mode
    check_choice("sigma_y", mode, SIGMA_Y_MODES)
    _check_supported(system, mode)
    N, nc = task.horizon, system.nc
    lambda_u = np.asarray(task.lambda_u, dtype=np.float64)
    std = system.param_std
    var = np.zeros(nc)
    for name, sens in _sensitivities(system).items():
        c = np.zeros(nc) if mode == "paper" else sens["h"]
        var += std[name] ** 2 * _worst_abs(sens["F"], c, lambda_u) ** 2
    parts = {
        "F lambda_u" if mode == "paper" else "F lambda_u + h": np.broadcast_to(var, (N, nc)).copy(),
        "V": np.broadcast_to(np.diag(np.asarray(system.V, dtype=np.float64)), (N, nc)).copy(),
    }
    if mode == "full":
        Sx = propagate_covariance(system, task) if Sigma_x is None else np.asarray(Sigma_x)
        D = np.asarray(system.nominal.D, dtype=np.float64)
        parts["D Sigma_x D^T"] = np.einsum("ij,kjl,il->ki", D, Sx[:N], D)
    return parts


def sigma_y(
    system: SDLCS, task: Task, Sigma_x: np.ndarray | None = None, mode: SigmaY | None = None
) -> np.ndarray:
    r"""$\Sigma_{y_{k+1}}$ for $k = 0..N-1$ in the reading `mode` (default `task.sigma_y`).

    * "paper": $\Sigma_{F\lambda}(\lambda_u) + V$ (assumption 3: only $C\lambda$ and
      $F\lambda$ random, at the worst case $\lambda_u$);
    * "parametric": every uncertain parameter's effect on $y$: $(\partial F/\partial\theta_j)
      \lambda_u + \partial h/\partial\theta_j$ jointly, plus $V$ (e.g. $\mu$ in $h$);
    * "full": "parametric" plus $D\Sigma_{x_k}D^\top$.

    Parameters entering $D$, $E$ (or $A$, $B$, $g$) are refused by "parametric" and "full":
    their effect would depend on the decisions. The parametric part is diagonal (independent
    elements, the paper's assumption 3); $D\Sigma_x D^\top$ and $V$ enter in full, though only
    the diagonal is used ($\psi$).

    Arguments:
        system, task: the problem.
        Sigma_x: state covariances (default `propagate_covariance(system, task)`).
        mode: "paper", "parametric" or "full".

    Returns:
        `(N, nc, nc)` array; row k is the covariance of $y_{k+1}$.
    """
    mode = task.sigma_y if mode is None else mode
    parts = covariance_parts(system, task, Sigma_x, mode)
    N, nc = task.horizon, system.nc
    diag_key = "F lambda_u" if mode == "paper" else "F lambda_u + h"
    out = np.zeros((N, nc, nc))
    out[:, np.arange(nc), np.arange(nc)] = parts[diag_key]
    out += np.asarray(system.V, dtype=np.float64)
    if mode == "full":
        Sx = propagate_covariance(system, task) if Sigma_x is None else np.asarray(Sigma_x)
        D = np.asarray(system.nominal.D, dtype=np.float64)
        out += np.einsum("ij,kjl,ml->kim", D, Sx[:N], D)
    return out


def y_std(
    system: SDLCS, task: Task, Sigma_x: np.ndarray | None = None, mode: SigmaY | None = None
) -> np.ndarray:
    r"""$\psi_{k,i} = \sqrt{\Sigma_{y_{k+1},ii}}$, `(N, nc)`: the standard deviation of each
    $y_{k+1,i}$ (a plan stores it as `Plan.psi`)."""
    S = sigma_y(system, task, Sigma_x, mode)
    return np.sqrt(np.clip(np.diagonal(S, axis1=1, axis2=2), 0.0, None))
