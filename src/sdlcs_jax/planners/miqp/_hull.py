r"""The per-step convex hull of the contact modes (`formulation="hull"`).

At step $k$ the MIQPCC's mode rows involve only $v_k = (\bar x_{k,S}, u_k, \lambda_{k+1})$,
with $S$ the states that enter $\bar y_{k+1}$ (columns of $D$) or the cost ($Q$). For each
mode $m \in \{0, 1\}^{n_c}$ of the step they define a polyhedron $P_{k,m}$ (free channels:
$\lambda_i = 0$, $\epsilon + \eta\psi \le \bar y_i \le M_y$; contact channels:
$0 \le \lambda_i \le \min(\lambda_{u,i}, M_\lambda)$, $\bar y_i$ in the contact band; the input
bounds), and the step's cost $\ell(v) = \bar x_{k,S}^\top Q_S \bar x_{k,S} + u_k^\top R u_k$
is convex. The big-M rows describe $\bigcup_m P_{k,m}$ only at integral $z$; their relaxation
lets the friction of the sliding box act as a free actuator ($u = 0$, $\lambda_\pm$ at a
fractional $z$ move the box: root bound 0). The disjunctive (Balas / Ceria-Soares)
extended formulation describes the closed convex hull of $\bigcup_m \mathrm{epi}\,\ell \cap
P_{k,m}$ instead: copies $v^m$, weights $w^m \ge 0$ with

$$\sum_m w^m = 1,\quad \sum_m v^m = v_k,\quad \sum_{m:\,m_i = 1} w^m = z_{k,i},\quad
A_m v^m \le b_m w^m,\quad \frac{\ell_2(v^m)}{w^m} \le t^m,$$

(the cost's perspective, a rotated second-order cone), and the cost $\sum_{k,m} t^m$.

Why it is valid (it cuts off no feasible point and keeps every optimum):

* every feasible point of the MIQPCC extends to it, at the same cost: take $w^m = 1$,
  $v^m = v_k$, $t^m = \ell(v_k)$ for the point's own mode $m = z_k$ and zero for every other
  mode (for those, $A_m 0 \le 0$ and $0/0 := 0$ in the closed perspective);
* conversely at integral $z$ the linking rows put all weight on the mode $m = z_k$ (every
  channel's sum is 0 or 1), so $v^m = v_k \in P_{k,m}$ and $t^m \ge \ell(v_k)$: a point of the
  extended problem is a point of the MIQPCC with at least its cost. Hence the optima agree;
* in the relaxation $\sum_m t^m \ge \sum_m w^m \ell(v^m / w^m) \ge \ell(v_k)$ (Jensen), so the
  bound is never below the big-M relaxation's (whose rows are kept).

A mode is left out of a step (no copy) where the pre-check or the tightening forced the other
value at one of its channels, or where the LP relaxation with the whole step fixed to it is
proven infeasible (`step_modes`): no feasible point uses it.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..._lcs import SDLCS, psd_factor
from ..._task import Task
from ._coefficients import Coefficients
from ._tighten import Relaxation

__all__ = [
    "StepModes",
    "auto_formulation",
    "count_bounds",
    "hull_rows",
    "relaxation",
    "relaxation_bound",
    "step_modes",
]


def auto_formulation(system: SDLCS, formulation: str, mode_counts: bool | str) -> tuple[str, bool]:
    r"""The formulation and mode counts taken for `MIQPSettings.formulation` /
    `.mode_counts`: `("big_m" | "hull", counts)`.

    "auto" takes the hull exactly where the contact rows do not depend on the states
    ($D = 0$: $\bar y_{k+1} = Eu_k + F\lambda_{k+1} + h$, the sliding box), else the big-M
    rows (the cartpole, the dual manipulators). The rule reads the system's structure, not a
    measurement of the instance. With $D = 0$ each step's disjunction lives in
    $(u_k, \lambda_{k+1})$ alone, and its hull is what the big-M relaxation lacks (friction
    as a free actuator; the box's root bound goes from 0 to within 0.1 % of the optimum).
    With $D \ne 0$ the step's rows also hold $\bar x_k$, which the relaxed earlier steps
    have already mixed, and every mode's copy carries those states: measured, the hull lifts
    the dual manipulators' bound nowhere (it stays 0) and slows both such benchmarks
    (docs/planner.md).

    `mode_counts="auto"` adds the counts where the hull is taken: their bounds come from the
    hull's relaxation (`count_bounds`); with the big-M rows alone they give the relaxation
    nothing to bite on and only cost SCIP its presolve (measured on the box). True / False
    are taken as given, whatever the formulation.
    """
    if formulation == "auto":
        D = np.asarray(system.nominal.as_dict()["D"], dtype=np.float64)
        formulation = "big_m" if np.any(D != 0) else "hull"
    counts = formulation == "hull" if mode_counts == "auto" else bool(mode_counts)
    return formulation, counts


@dataclasses.dataclass(frozen=True)
class StepModes:
    """The modes each step may take: `modes[k]` is `(n_k, nc)` bool (True = contact), and the
    LPs solved to rule the others out."""

    modes: tuple[np.ndarray, ...]
    lp_count: int


def step_modes(system: SDLCS, task: Task, coef: Coefficients, *, lp: bool = True) -> StepModes:
    r"""The modes of each step that neither `coef.forced` nor the LP relaxation rules out.

    Arguments:
        system, task, coef: the problem.
        lp: also drop a mode whose LP relaxation with the step's $z_k$ fixed to it is proven
            infeasible (an undecided LP keeps the mode).
    """
    N, nc = task.horizon, system.nc
    every = np.array(list(itertools.product((0, 1), repeat=nc)), dtype=bool)
    relax = Relaxation(system, task, coef) if lp else None
    out = []
    for k in range(N):
        f = coef.forced[k]
        keep = [m for m in every if np.all((f < 0) | (m == (f == 1)))]
        if relax is not None:
            keep = [
                m
                for m in keep
                if relax.maximise(
                    np.zeros(relax.n), {relax.z_col(k, i): float(m[i]) for i in range(nc)}
                )
                is not None
            ]
        out.append(np.array(keep, dtype=bool).reshape(-1, nc))
    return StepModes(tuple(out), 0 if relax is None else relax.lp_count)


def _states(system: SDLCS, task: Task) -> np.ndarray:
    """The state indices $S$ that enter $\bar y$ (D's columns) or the cost (Q)."""
    D = np.asarray(system.nominal.as_dict()["D"], dtype=np.float64)
    Q = np.asarray(task.Q, dtype=np.float64)
    return np.flatnonzero(np.any(D != 0, axis=0) | np.any(Q != 0, axis=0))


def hull_rows(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    x: cp.Expression,
    u: cp.Expression,
    lam: cp.Expression,
    z: cp.Expression,
    modes: StepModes,
) -> tuple[cp.Expression, list[cp.Constraint]]:
    r"""The hull's cost $\sum_{k,m} t^m$ (replacing the step costs) and its rows.

    The caller keeps the big-M rows and every other row of the MIQPCC; the state cost of the
    states outside $S$ is zero by the definition of $S$, so the returned cost is the whole
    objective.
    """
    m_ = system.nominal.as_dict()
    D, E, F, h = (np.asarray(m_[key], dtype=np.float64) for key in ("D", "E", "F", "h"))
    S = _states(system, task)
    Q = np.asarray(task.Q, dtype=np.float64)[np.ix_(S, S)]
    R = np.asarray(task.R, dtype=np.float64)
    LQ, LR = psd_factor(Q), psd_factor(R)
    N, nc, nu = task.horizon, system.nc, system.nu
    # every copy of every step in one block (one cvxpy atom per kind: a fast compile)
    step = np.concatenate([np.full(m.shape[0], k) for k, m in enumerate(modes.modes)])
    M = np.concatenate(modes.modes).astype(np.float64)  # (K, nc) the copies' modes
    K = step.size
    agg = sp.csr_matrix((np.ones(K), (step, np.arange(K))), shape=(N, K))
    w = cp.Variable(K, name="hull_w")
    uc = cp.Variable((K, nu), name="hull_u")
    lc = cp.Variable((K, nc), name="hull_lam")
    rows: list[cp.Constraint] = [
        w >= 0,
        lc >= 0,
        agg @ w == 1,
        agg @ uc == u,
        agg @ lc == lam,
        agg @ cp.multiply(M, cp.reshape(w, (K, 1), order="F") @ np.ones((1, nc))) == z,
    ]
    W = cp.reshape(w, (K, 1), order="F") @ np.ones((1, nc))  # (K, nc): w^m in every channel
    lam_hi = np.minimum(np.asarray(task.lambda_u, dtype=np.float64)[None, :], coef.lam_big)
    # free channels: lambda = 0; contact channels: lambda <= lam_hi w
    rows.append(lc <= cp.multiply(M * lam_hi[step], W))
    y = uc @ E.T + lc @ F.T + cp.multiply(np.broadcast_to(h, (K, nc)), W)
    xc = None
    if S.size:
        xc = cp.Variable((K, S.size), name="hull_x")
        rows.append(agg @ xc == x[:-1][:, S])
        y = y + xc @ D[:, S].T
    lo = M * coef.contact_lo[step] + (1 - M) * coef.free_lo[step]
    hi = M * coef.contact_hi[step] + (1 - M) * coef.y_big[step]
    rows += [y >= cp.multiply(lo, W), y <= cp.multiply(hi, W)]
    Wu = cp.reshape(w, (K, 1), order="F") @ np.ones((1, nu))
    for bound, sign in ((coef.u_hi, 1.0), (coef.u_lo, -1.0)):
        finite = np.isfinite(bound[step])
        if finite.any():
            mask = finite.astype(np.float64)
            rhs = np.where(finite, bound[step], 0.0)
            rows.append(sign * cp.multiply(mask, uc) <= sign * cp.multiply(rhs, Wu))
    parts = []
    if LR.shape[1]:
        parts.append(2 * (uc @ LR).T)
    if LQ.shape[1] and xc is not None:
        parts.append(2 * (xc @ LQ).T)
    if not parts:
        return cp.Constant(0.0), rows
    # the perspective l(v / w) w <= t as the rotated cone ||(2 L^T v, t - w)|| <= t + w
    t = cp.Variable(K, name="hull_t")
    X = cp.vstack([*parts, cp.reshape(t - w, (1, K), order="F")])
    rows.append(cp.SOC(t + w, X, axis=0))
    return cp.sum(t), rows


def relaxation(
    system: SDLCS, task: Task, coef: Coefficients, modes: StepModes
) -> tuple[cp.Expression, list[cp.Constraint], cp.Variable]:
    r"""The hull's continuous relaxation ($z \in [0, 1]$): `(cost, rows, z)`. The big-M rows
    of $\bar y$ are left out: the copies' rows imply them (sum the bands over the modes)."""
    N, nc = task.horizon, system.nc
    x = cp.Variable((N + 1, system.nx))
    u = cp.Variable((N, system.nu))
    lam = cp.Variable((N, nc))
    z = cp.Variable((N, nc))
    cost, rows = hull_rows(system, task, coef, x, u, lam, z, modes)
    m = system.nominal.as_dict()
    rows += [
        z >= 0,
        z <= 1,
        x[0] == np.asarray(task.x0, dtype=np.float64),
        x[1:] == x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"][None, :],
        lam <= np.asarray(task.lambda_u, dtype=np.float64)[None, :],
        lam <= cp.multiply(coef.lam_big, z),
    ]
    for l in range(coef.G.shape[0]):
        steps = np.flatnonzero(coef.active[l])
        rows.append(x[steps] @ coef.G[l] <= coef.state_rhs[l, steps])
    for value in (0, 1):
        mask = (coef.forced == value).astype(np.float64)
        if mask.any():
            rows.append(cp.multiply(mask, z) == value * mask)
    return cost, rows, z


def relaxation_bound(
    system: SDLCS, task: Task, coef: Coefficients, modes: StepModes, *, solver: str = "CLARABEL"
) -> float | None:
    """The optimum of the hull's continuous relaxation: a lower bound on the MIQPCC's optimum
    (None where the solver does not end "optimal")."""
    cost, rows, _ = relaxation(system, task, coef, modes)
    problem = cp.Problem(cp.Minimize(cost), rows)
    try:
        problem.solve(solver=solver)
    except cp.SolverError:
        return None
    return float(problem.value) if problem.status == "optimal" else None


def count_bounds(
    system: SDLCS,
    task: Task,
    coef: Coefficients,
    modes: StepModes,
    cutoff: float,
    *,
    solver: str = "CLARABEL",
) -> tuple[np.ndarray, np.ndarray, int]:
    r"""Bounds on each channel's contact count $n_i = \sum_k z_{k,i}$ that every point of cost
    $\le J$ (`cutoff`, an incumbent's cost) satisfies; and the convex solves made.

    $L_i(c)$, the hull relaxation's optimum with $n_i = c$ fixed, is a lower bound on the cost
    of every feasible point with count $c$, and it is convex in $c$ (the value of a convex
    program as a function of the right-hand side of a linear equality). So the counts $c$
    with $L_i(c) \le J$ form an interval, found by walking out from the relaxation's own
    (fractional) count until $L_i$ exceeds $J$; a count outside it costs more than the
    incumbent, so no optimum has it. A solve that does not end "optimal" counts as $\le J$
    (no information), and $J$ is loosened by $10^{-6}$ relative and $10^{-7}$ absolute
    against the solver's tolerance. A cutoff below the relaxation's own optimum, or a
    channel whose interval comes out empty, can only come from a cost computed to a looser
    tolerance than the relaxation's (e.g. an unpolished incumbent): no feasible point has
    such a cost, so the bounds are the trivial ones (0, N) there, never an empty interval
    that would make a feasible MIQP read "infeasible".
    """
    N, nc = task.horizon, system.nc
    cost, rows, z = relaxation(system, task, coef, modes)
    limit = float(cutoff) * (1 + 1e-6) + 1e-7
    lo = np.zeros(nc, dtype=np.int64)
    hi = np.full(nc, N, dtype=np.int64)
    # one problem (compiled once): the counts between two parameter vectors
    c_lo = cp.Parameter(nc, name="count_lo", value=np.zeros(nc))
    c_hi = cp.Parameter(nc, name="count_hi", value=np.full(nc, float(N)))
    counts = cp.sum(z, axis=0)
    problem = cp.Problem(cp.Minimize(cost), [*rows, counts >= c_lo, counts <= c_hi])
    solves = 0

    def value(i: int | None, c: int) -> float | None:
        nonlocal solves
        a, b = np.zeros(nc), np.full(nc, float(N))
        if i is not None:
            a[i] = b[i] = float(c)
        c_lo.value, c_hi.value = a, b
        solves += 1
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "inaccurate": no information
            try:
                problem.solve(solver=solver)
            except cp.SolverError:
                return None
        return float(problem.value) if problem.status == "optimal" else None

    root = value(None, 0)
    if root is None or z.value is None or root > limit:
        return lo, hi, solves
    centre = np.sum(z.value, axis=0)

    def above(i: int, c: int) -> bool:
        v = value(i, c)
        return v is not None and v > limit

    for i in range(nc):
        c = int(np.floor(centre[i] + 1e-9))
        while c >= 0 and not above(i, c):
            c -= 1
        lo[i] = c + 1
        c = int(np.ceil(centre[i] - 1e-9))
        while c <= N and not above(i, c):
            c += 1
        hi[i] = c - 1
        if lo[i] > hi[i]:  # no count within the cutoff: a tolerance artefact (docstring)
            lo[i], hi[i] = 0, N
    return lo, hi, solves
