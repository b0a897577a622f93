r"""The MIQPCC as a cvxpy problem: `build(system, task, coef) -> (problem, handles)`.

$$\min \sum_{k=0}^{N-1} \bar x_k^\top Q \bar x_k + u_k^\top R u_k$$
subject to $\bar x_0 = x_0$, $\bar x_{k+1} = A\bar x_k + Bu_k + C\lambda_{k+1} + g$,
$u_k \in \mathcal U$, $\lambda \le \lambda_u$, $a_l^\top\bar x_k \le b_l - \alpha_l\kappa_{l,k}$
and, per (k, i), $0 \le \lambda \le M_\lambda z$,
$\zeta\psi z + (\epsilon + \eta\psi)(1 - z) \le \bar y \le (\epsilon - \zeta\psi) z + M_y(1-z)$
with $\bar y_{k+1} = D\bar x_k + Eu_k + F\lambda_{k+1} + h$ and one binary $z = z_0$
(True = contact; $z_1 = 1 - z$).

The first layer of the planner, as in a cvxpy reduction: build -> solve (`_solvers`) ->
retrieve (`_point`); the strategy (`_strategy`) decides what to build and solve.
"""

from __future__ import annotations

import dataclasses

import cvxpy as cp
import numpy as np

from ..._lcs import SDLCS, psd_factor
from ..._task import Task
from ._coefficients import Coefficients
from ._hull import StepModes, hull_rows

__all__ = ["Handles", "build"]


@dataclasses.dataclass(frozen=True)
class Handles:
    """The cvxpy variables and expressions of one built problem."""

    x: cp.Variable  # (N+1, nx)
    u: cp.Variable  # (N, nu)
    lam: cp.Variable  # (N, nc), row k is lambda_{k+1}
    z: cp.Variable | cp.Parameter  # (N, nc) boolean, True = contact (a Parameter if fixed)
    y: cp.Expression  # (N, nc), row k is ybar_{k+1}
    coef: Coefficients
    #: the three rows that hold z: $\lambda \le M_\lambda z$, the lower and the upper bound
    #: of $\bar y$ (their multipliers give the cost's gradient in z, `_first_point`)
    mode_rows: tuple[cp.Constraint, ...] = ()


def _quadratic(v: cp.Expression, M: np.ndarray) -> tuple[cp.Expression, list]:
    r"""$\sum_k v_k^\top M v_k$ as a sum of elementwise squares (separable for the MIP solver).

    A sum of small cones gives the branch-and-bound one outer approximation per term, and
    separate squares keep cvxpy's bound propagation away from $\infty \cdot 0$.
    """
    if not np.any(M):
        return cp.Constant(0.0), []
    if np.count_nonzero(M - np.diag(np.diag(M))) == 0:
        d = np.diag(M)
        keep = np.flatnonzero(d > 0)
        scaled = cp.multiply(v[:, keep], np.broadcast_to(np.sqrt(d[keep]), (v.shape[0], keep.size)))
        return cp.sum(cp.square(scaled)), []
    L = psd_factor(M)
    w = cp.Variable((v.shape[0], L.shape[1]))
    return cp.sum(cp.square(w)), [w == v @ L]


def build(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    *,
    modes: np.ndarray | None = None,
    hull: StepModes | None = None,
    mode_counts: bool = False,
    count_bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[cp.Problem, Handles]:
    r"""The MIQPCC as a cvxpy problem, with its handles.

    Arguments:
        system, task: the problem (the nominal matrices of `system` are used).
        coef: the deterministic-equivalent constants (`coefficients`, possibly tightened).
        modes: `(N, nc)` bool; if given, z is fixed to it and the problem is the convex QP of
            that mode sequence (used to polish the MIP solver's point).
        hull: the modes each step may take (`_hull.step_modes`): add the per-step convex hull
            of the modes and take its perspective cost (`formulation="hull"`, `_hull`); the
            big-M rows stay. Ignored where `modes` is given.
        mode_counts: add one integer variable per channel, $n_i = \sum_k z_{k,i}$ (an exact
            reformulation: a sum of binaries is an integer), for the MIP solver to branch on
            and cut with. Ignored where `modes` is given.
        count_bounds: `(lo, hi)`, `(nc,)` integers: bounds on those counts (with
            `mode_counts`), valid for every optimum (`_hull.count_bounds`).

    Returns:
        `(problem, handles)`.
    """
    m = system.nominal.as_dict()
    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    x = cp.Variable((N + 1, nx), name="x")
    u = cp.Variable((N, nu), name="u")
    lam = cp.Variable((N, nc), name="lambda")
    z: cp.Variable | cp.Parameter
    if modes is None:
        z = cp.Variable((N, nc), boolean=True, name="z")
    else:
        z = cp.Parameter((N, nc), name="z", value=np.asarray(modes, dtype=np.float64))
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + np.broadcast_to(m["h"], (N, nc))
    lambda_u = np.broadcast_to(np.asarray(task.lambda_u, dtype=np.float64), (N, nc))
    mode_rows = (
        lam <= cp.multiply(coef.lam_big, z),
        y >= cp.multiply(coef.contact_lo, z) + cp.multiply(coef.free_lo, 1 - z),
        y <= cp.multiply(coef.contact_hi, z) + cp.multiply(coef.y_big, 1 - z),
    )
    cons = [  # this order is the order of SCIP's rows (and so its search): keep it
        x[0] == np.asarray(task.x0, dtype=np.float64),
        x[1:]
        == x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + np.broadcast_to(m["g"], (N, nx)),
        lam >= 0,
        lam <= lambda_u,
        *mode_rows,
    ]
    for l in range(coef.G.shape[0]):
        steps = np.flatnonzero(coef.active[l])
        cons.append(x[steps] @ coef.G[l] <= coef.state_rhs[l, steps])
    for j in range(nu):
        hi = np.flatnonzero(np.isfinite(coef.u_hi[:, j]))
        lo = np.flatnonzero(np.isfinite(coef.u_lo[:, j]))
        if hi.size:
            cons.append(u[hi, j] <= coef.u_hi[hi, j])
        if lo.size:
            cons.append(u[lo, j] >= coef.u_lo[lo, j])
    for value in (0, 1):
        mask = (coef.forced == value).astype(np.float64)
        if mask.any() and modes is None:
            cons.append(cp.multiply(mask, z) == value * mask)
    cost_x, extra_x = _quadratic(x[:-1], np.asarray(task.Q, dtype=np.float64))
    cost_u, extra_u = _quadratic(u, np.asarray(task.R, dtype=np.float64))
    objective = cost_x + cost_u
    if hull is not None and modes is None:
        objective, rows = hull_rows(system, task, coef, x, u, lam, z, hull)
        cons += rows
    if mode_counts and modes is None:
        counts = cp.Variable(nc, integer=True, name="mode_counts")
        cons += [counts == cp.sum(z, axis=0)]
        if count_bounds is not None:
            c_lo, c_hi = (np.asarray(b, dtype=np.float64) for b in count_bounds)
            cons += [counts >= c_lo, counts <= c_hi]
    problem = cp.Problem(cp.Minimize(objective), cons + extra_x + extra_u)
    return problem, Handles(x=x, u=u, lam=lam, z=z, y=y, coef=coef, mode_rows=mode_rows)
