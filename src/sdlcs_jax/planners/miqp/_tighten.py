r"""Valid per-(k, i) bounds on $\lambda$ and $\bar y$: interval arithmetic, LP over the relaxation.

The paper's big-M uses one constant $M$ for every $\lambda_{k+1,i}$ and $\bar y_{k+1,i}$. Any
valid bound does the same job with a tighter relaxation:

* $M_\lambda(k, i) = \max \lambda_{k+1,i}$ with the contact mode fixed at (k, i)
  (the big-M row $\lambda \le M_\lambda z$ only binds there);
* $M_y(k, i) = \max \bar y_{k+1,i}$ with the no-contact mode fixed at (k, i)
  (the row $\bar y \le (\epsilon - \zeta\psi) z + M_y (1 - z)$ only binds there),

each maximised over the LP relaxation of the MIQPCC (z in [0, 1], everything else exact),
which contains the MIQPCC's feasible set, so the bounds cut off no feasible point and the
optimum is unchanged. A mode whose LP is infeasible is impossible and is fixed. Rounds repeat
with the tightened big-M (each round's relaxation is tighter than the last).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from ..._lcs import SDLCS
from ..._task import Task
from ._coefficients import Coefficients

__all__ = ["IntervalBounds", "Relaxation", "TightenStats", "interval_bounds", "tighten"]


def _imatvec(M: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interval of `M @ v` for `v` in `[lo, hi]` (infinite bounds allowed; 0 * inf = 0)."""
    pos, neg = M > 0, M < 0
    with np.errstate(invalid="ignore"):
        lo_terms = np.where(pos, M * lo, 0.0) + np.where(neg, M * hi, 0.0)
        hi_terms = np.where(pos, M * hi, 0.0) + np.where(neg, M * lo, 0.0)
    return lo_terms.sum(axis=-1), hi_terms.sum(axis=-1)


@dataclasses.dataclass(frozen=True)
class IntervalBounds:
    r"""Boxes around the reachable means, from interval arithmetic (no solver).

    Arguments:
        x_lo, x_hi: `(N+1, nx)` bounds on $\bar x_k$.
        y_hi_free: `(N, nc)` upper bound on $\bar y_{k+1,i}$ with $\lambda_{k+1,i} = 0$.
        y_lo_contact, y_hi_contact: `(N, nc)` bounds on $\bar y_{k+1,i}$ with
            $0 \le \lambda_{k+1,i} \le \lambda_{u,i}$.
    """

    x_lo: np.ndarray
    x_hi: np.ndarray
    y_hi_free: np.ndarray
    y_lo_contact: np.ndarray
    y_hi_contact: np.ndarray


def interval_bounds(system: SDLCS, task: Task, coef: Coefficients) -> IntervalBounds:
    r"""Interval arithmetic through the mean dynamics with $u \in [u_{min}, u_{max}]$,
    $0 \le \lambda \le \min(\lambda_u, M_\lambda)$, intersected with the single-state rows of
    the deterministic state constraints (a row $c\,x_j \le r$ bounds $x_j$ directly)."""
    m = system.nominal.as_dict()
    N, nx, nc = task.horizon, system.nx, system.nc
    lam_hi = np.minimum(np.asarray(task.lambda_u, dtype=np.float64)[None, :], coef.lam_big)
    x_lo = np.zeros((N + 1, nx))
    x_hi = np.zeros((N + 1, nx))
    x_lo[0] = x_hi[0] = np.asarray(task.x0)
    single = [
        (l, int(np.flatnonzero(row)[0]), float(row[np.flatnonzero(row)[0]]))
        for l, row in enumerate(coef.G)
        if np.count_nonzero(row) == 1
    ]

    def clip_rows(k):
        for l, j, c in single:
            if coef.active[l, k]:
                r = coef.state_rhs[l, k] / c
                if c > 0:
                    x_hi[k, j] = min(x_hi[k, j], r)
                else:
                    x_lo[k, j] = max(x_lo[k, j], r)

    u_lo, u_hi = coef.u_lo, coef.u_hi
    nu = u_lo.shape[1]
    for k in range(N):
        lo = np.concatenate([x_lo[k], u_lo[k], np.zeros(nc)])
        hi = np.concatenate([x_hi[k], u_hi[k], lam_hi[k]])
        M = np.hstack([m["A"], m["B"], m["C"]])
        a, b = _imatvec(M, lo, hi)
        x_lo[k + 1], x_hi[k + 1] = a + m["g"], b + m["g"]
        clip_rows(k + 1)
    y_hi_free = np.zeros((N, nc))
    y_lo_c = np.zeros((N, nc))
    y_hi_c = np.zeros((N, nc))
    for k in range(N):
        M = np.hstack([m["D"], m["E"], m["F"]])
        for i in range(nc):
            lo = np.concatenate([x_lo[k], u_lo[k], np.zeros(nc)])
            hi = np.concatenate([x_hi[k], u_hi[k], lam_hi[k]])
            a, b = _imatvec(M[i : i + 1], lo, hi)
            y_lo_c[k, i], y_hi_c[k, i] = a[0] + m["h"][i], b[0] + m["h"][i]
            hi[nx + nu + i] = 0.0
            _, b = _imatvec(M[i : i + 1], lo, hi)
            y_hi_free[k, i] = b[0] + m["h"][i]
    return IntervalBounds(x_lo, x_hi, y_hi_free, y_lo_c, y_hi_c)


class Relaxation:
    r"""The LP relaxation of the MIQPCC (z continuous in [0, 1]; no objective).

    Variables, in order: $\bar x_0..\bar x_N$, $u_0..u_{N-1}$, $\lambda_1..\lambda_N$, $z$.
    Built once per `Coefficients`; `maximise(c, fix)` solves one LP.
    """

    def __init__(self, system: SDLCS, task: Task, coef: Coefficients):
        m = system.nominal.as_dict()
        N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
        self.N, self.nx, self.nu, self.nc = N, nx, nu, nc
        self.ox, self.ou = 0, (N + 1) * nx
        self.ol = self.ou + N * nu
        self.oz = self.ol + N * nc
        self.n = self.oz + N * nc
        self.h = m["h"]
        eq_rows, eq_rhs = [], []
        ub_rows, ub_rhs = [], []
        I_x = sp.eye(nx, format="csr")

        def block(k_x=None, mx=None, k_u=None, mu=None, k_l=None, ml=None, k_z=None, mz=None):
            rows = next(b for b in (mx, mu, ml, mz) if b is not None).shape[0]
            out = sp.lil_matrix((rows, self.n))
            if mx is not None:
                out[:, self.ox + k_x * nx : self.ox + (k_x + 1) * nx] = mx
            if mu is not None:
                out[:, self.ou + k_u * nu : self.ou + (k_u + 1) * nu] = mu
            if ml is not None:
                out[:, self.ol + k_l * nc : self.ol + (k_l + 1) * nc] = ml
            if mz is not None:
                out[:, self.oz + k_z * nc : self.oz + (k_z + 1) * nc] = mz
            return out.tocsr()

        eq_rows.append(block(k_x=0, mx=I_x.toarray()))
        eq_rhs.append(np.asarray(task.x0))
        for k in range(N):
            row = block(k_x=k, mx=-m["A"], k_u=k, mu=-m["B"], k_l=k, ml=-m["C"])
            row = row + block(k_x=k + 1, mx=np.eye(nx))
            eq_rows.append(row)
            eq_rhs.append(m["g"])
        for k in range(N):
            Y = block(k_x=k, mx=m["D"], k_u=k, mu=m["E"], k_l=k, ml=m["F"])
            lo_c, lo_f = coef.contact_lo[k], coef.free_lo[k]
            hi_c, big = coef.contact_hi[k], coef.y_big[k]
            # -y + (lo_c - lo_f) z <= h - lo_f   (lower band)
            ub_rows.append(-Y + block(k_z=k, mz=np.diag(lo_c - lo_f)))
            ub_rhs.append(self.h - lo_f)
            # y + (big - hi_c) z <= big - h      (upper band)
            ub_rows.append(Y + block(k_z=k, mz=np.diag(big - hi_c)))
            ub_rhs.append(big - self.h)
            # lam - M_lam z <= 0
            ub_rows.append(block(k_l=k, ml=np.eye(nc), k_z=k, mz=-np.diag(coef.lam_big[k])))
            ub_rhs.append(np.zeros(nc))
        for l in range(coef.G.shape[0]):
            for k in map(int, np.flatnonzero(coef.active[l])):
                ub_rows.append(block(k_x=k, mx=coef.G[l : l + 1]))
                ub_rhs.append(np.array([coef.state_rhs[l, k]]))
        self.A_eq = sp.vstack(eq_rows, format="csr")
        self.b_eq = np.concatenate(eq_rhs)
        self.A_ub = sp.vstack(ub_rows, format="csr")
        self.b_ub = np.concatenate(ub_rhs)
        lo = np.full(self.n, -np.inf)
        hi = np.full(self.n, np.inf)
        lo[self.ou : self.ol] = coef.u_lo.ravel()
        hi[self.ou : self.ol] = coef.u_hi.ravel()
        lo[self.ol : self.oz] = 0.0
        hi[self.ol : self.oz] = np.tile(np.asarray(task.lambda_u), N)
        lo[self.oz :] = 0.0
        hi[self.oz :] = 1.0
        forced = coef.forced.ravel()
        lo[self.oz :][forced == 1] = 1.0
        hi[self.oz :][forced == 0] = 0.0
        self.lo, self.hi = lo, hi
        self.D, self.E, self.F = m["D"], m["E"], m["F"]
        self.lp_count = 0
        self._lp = None

    def y_row(self, k: int, i: int) -> tuple[np.ndarray, float]:
        r"""`(c, c0)` with $\bar y_{k+1,i} = c^\top v + c_0$."""
        c = np.zeros(self.n)
        c[self.ox + k * self.nx : self.ox + (k + 1) * self.nx] = self.D[i]
        c[self.ou + k * self.nu : self.ou + (k + 1) * self.nu] = self.E[i]
        c[self.ol + k * self.nc : self.ol + (k + 1) * self.nc] = self.F[i]
        return c, float(self.h[i])

    def lam_col(self, k: int, i: int) -> int:
        return self.ol + k * self.nc + i

    def z_col(self, k: int, i: int) -> int:
        return self.oz + k * self.nc + i

    def _soplex(self):
        """The relaxation as a SoPlex LP (through PySCIPOpt), built on first use."""
        if self._lp is None:
            from pyscipopt import LP

            lp = LP(sense="maximize")
            inf = lp.infinity()
            A = sp.vstack([self.A_eq, self.A_ub]).tocsc()
            lhs = np.concatenate([self.b_eq, np.full(self.A_ub.shape[0], -inf)])
            rhs = np.concatenate([self.b_eq, self.b_ub])
            lp.addRows([[] for _ in range(A.shape[0])], lhss=lhs.tolist(), rhss=rhs.tolist())
            cols = [
                list(
                    zip(
                        A.indices[A.indptr[j] : A.indptr[j + 1]].tolist(),
                        A.data[A.indptr[j] : A.indptr[j + 1]].tolist(),
                        strict=True,
                    )
                )
                for j in range(A.shape[1])
            ]
            self._lp_lo = np.where(np.isfinite(self.lo), self.lo, -inf)
            self._lp_hi = np.where(np.isfinite(self.hi), self.hi, inf)
            lp.addCols(
                cols, objs=[0.0] * self.n, lbs=self._lp_lo.tolist(), ubs=self._lp_hi.tolist()
            )
            self._lp = lp
            self._lp_obj: list[int] = []
        return self._lp

    def _linprog(self, c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
        res = linprog(
            -c,
            A_ub=self.A_ub,
            b_ub=self.b_ub,
            A_eq=self.A_eq,
            b_eq=self.b_eq,
            bounds=np.column_stack([lo, hi]),
            method="highs",
        )
        if res.status == 0:
            return float(-res.fun)
        if res.status == 2:
            return None
        # unbounded, or neither LP solver could decide: no information, keep the old bound
        return np.inf

    def maximise(self, c: np.ndarray, fix: dict[int, float] | None = None) -> float | None:
        """`max c^T v` over the relaxation (some columns fixed); None where infeasible.

        SoPlex (warm-started between calls) answers; anything but "optimal" is confirmed
        by HiGHS (scipy) from scratch, since an infeasible LP fixes a mode. Where neither
        decides, `inf` (no bound) is returned: tightening then keeps the bound it had.
        """
        fix = fix or {}
        self.lp_count += 1
        lp = self._soplex()
        nz = np.flatnonzero(c)
        for j in self._lp_obj:
            lp.chgObj(j, 0.0)
        for j in map(int, nz):
            lp.chgObj(j, float(c[j]))
        self._lp_obj = nz.tolist()
        for col, value in fix.items():
            lp.chgBound(int(col), float(value), float(value))
        value = lp.solve()
        optimal = bool(lp.isOptimal())
        for col in fix:
            lp.chgBound(int(col), float(self._lp_lo[col]), float(self._lp_hi[col]))
        if optimal:
            return float(value)
        lo, hi = self.lo.copy(), self.hi.copy()
        for col, v in fix.items():
            lo[col] = hi[col] = v
        return self._linprog(c, lo, hi)


@dataclasses.dataclass(frozen=True)
class TightenStats:
    """What the tightening did and found.

    Arguments:
        lp_count: the LPs solved.
        impossible: the modes found impossible, `(k, i, mode)`.
        infeasible: the MIQPCC has no feasible point.
        relaxation_infeasible: that because the whole LP relaxation is empty.
    """

    lp_count: int
    impossible: tuple[tuple[int, int, str], ...] = ()
    infeasible: bool = False
    relaxation_infeasible: bool = False


def _margin(bound: float) -> float:
    """A bound loosened by the LP's tolerance, so that it never cuts a feasible point."""
    return bound + 1e-7 * max(1.0, abs(bound))


def tighten(
    system: SDLCS, task: Task, coef: Coefficients, *, rounds: int = 2
) -> tuple[Coefficients, TightenStats]:
    r"""Replace the constant big-M by valid per-(k, i) bounds from the LP relaxation.

    Arguments:
        system, task: the problem.
        coef: the current constants (its `forced` modes are respected).
        rounds: LP rounds; each re-solves with the previous round's bounds.

    Returns:
        `(coef, stats)`: the tightened constants (`lam_big`, `y_big`, `forced` updated) and
        a `TightenStats`.
    """
    N, nc = task.horizon, system.nc
    lam_u = np.asarray(task.lambda_u, dtype=np.float64)
    impossible: list[tuple[int, int, str]] = []
    lp_count = 0
    for _ in range(rounds):
        relax = Relaxation(system, task, coef)
        if relax.maximise(np.zeros(relax.n)) is None:
            # the whole relaxation is empty (with the forced modes): no mode anywhere helps
            return coef, TightenStats(
                lp_count + relax.lp_count, tuple(impossible), True, relaxation_infeasible=True
            )
        lam_big = coef.lam_big.copy()
        y_big = coef.y_big.copy()
        forced = coef.forced.copy()
        for k in range(N):
            for i in range(nc):
                zc = relax.z_col(k, i)
                if forced[k, i] != 0:
                    c = np.zeros(relax.n)
                    c[relax.lam_col(k, i)] = 1.0
                    best = relax.maximise(c, {zc: 1.0})
                    if best is None:
                        forced[k, i] = 0
                        impossible.append((k, i, "contact"))
                    else:
                        lam_big[k, i] = min(lam_big[k, i], lam_u[i], _margin(max(best, 0.0)))
                if forced[k, i] != 1:
                    c, c0 = relax.y_row(k, i)
                    best = relax.maximise(c, {zc: 0.0})
                    if best is None:
                        if forced[k, i] == 0:
                            return coef.replace(forced=forced), TightenStats(
                                lp_count + relax.lp_count,
                                (*impossible, (k, i, "no_contact")),
                                infeasible=True,
                            )
                        forced[k, i] = 1
                        impossible.append((k, i, "no_contact"))
                    else:
                        y_big[k, i] = min(y_big[k, i], _margin(max(best + c0, coef.free_lo[k, i])))
        lp_count += relax.lp_count
        coef = coef.replace(lam_big=lam_big, y_big=y_big, forced=forced)
    return coef, TightenStats(lp_count, tuple(impossible))
