r"""`Enumeration(matrix=...)`: the enumeration of one concrete $F$, its minors baked in.

When $F$ is known when the solver is traced (the dual manipulators' friction block and the
sliding box's $F$ are the same for every sample), every minor of $F$, every basis'
determinant and pivot guard, and every coefficient of the linear forms
$N(T, t) = \sum_r c_r q_r$ are Python numbers. The general path computes them at run time
and reads them back by gathers; here a coefficient of 0 drops its term and $\pm 1$ costs
nothing, so each basic value is one or two additions of $q$'s entries, and the bases that
the pivot guard rejects for this $F$ disappear from the trace.

**The same numbers, where the constants are exact.** The constants are the general
`Enumeration.init` of the matrix, evaluated once; `compute` performs the general path's
floating-point operations on $q$ in the general path's order, leaving out only
multiplications by $\pm 1$ and additions of a zero term. Where every minor is an exact
integer and every coefficient and determinant is $\pm 2^k$ (`Baked.exact`: the friction
matrices of the benchmarks, entries 0 and $\pm 1$), each step is exact or rounds alike on
both paths, fused multiply-adds included, so `lam`, `y` and `result` equal the general
solver's bit for bit (a zero may differ in its sign); `Auto(bake=True)` bakes only such
matrices. For another matrix the minors are rounded once here and per compilation there, so
values agree to round-off only (measured: a few ulp). tests/test_lcp_baked.py checks both on
random, degenerate and non-finite problems. A problem whose $F$ differs from the matrix in
any entry gets `RESULTS.wrong_structure`.

**Why it is faster in a rollout.** XLA copies elementwise producers into each consumer: the
rollout consumes the solution in three places (the state update, the contact modes, the
failure count), so the feasibility tests would run three times. The index of the chosen
basis is therefore materialised once (`materialise`, a division by an exact 1); each output
is then one select per candidate that gives it a value.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._types import Array, Float
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import materialise, opaque_one

Matrix = tuple[tuple[float, ...], ...]


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One usable basis: its bitmask, |det F_SS|, and per index (is_lam, sign, N row or None)."""

    mask: int
    absdet: float
    entries: tuple[tuple[bool, float, int | None], ...]


@dataclasses.dataclass(frozen=True)
class Baked:
    """Everything `compute` needs, as Python numbers (see the module docstring)."""

    n: int
    forms: tuple[tuple[tuple[float, int], ...], ...]  # N rows: (coefficient, q row) terms
    candidates: tuple[Candidate, ...]  # usable bases in preference order
    f_scale: float
    failed_code: int  # no usable basis feasible: secondary_ray or singular
    exact: bool  # every minor an exact integer, every coefficient and |det| 0 or +-2^k


def matrix_zeros(matrix: Matrix) -> tuple[tuple[int, int], ...]:
    """The exact zeros of `matrix`, as `Enumeration.zeros` takes them."""
    F = np.asarray(matrix, dtype=np.float64)
    return tuple((int(i), int(j)) for i, j in zip(*np.nonzero(F == 0), strict=True))


@functools.lru_cache(maxsize=64)
def bake(matrix: Matrix, pivot_tol: float, tol: float) -> Baked:
    """The constants of `Enumeration(matrix=matrix)`, from the general solver's own `init`."""
    from ._enumeration import Enumeration, minor_tables  # the general solver (no cycle)

    general = Enumeration(pivot_tol=pivot_tol, tol=tol, zeros=matrix_zeros(matrix))
    n = len(matrix)
    m = minor_tables(n, frozenset(general.zeros))
    with jax.ensure_compile_time_eval():  # concrete numbers even inside a trace
        state = general.init(jnp.asarray(np.asarray(matrix, dtype=np.float64))[..., None])
        table, det, ok = (np.asarray(state[k])[..., 0] for k in ("table", "det", "ok"))
        f_scale = float(np.asarray(state["f_scale"])[0])
    K = m.N_coef.shape[1]
    forms = []
    for k in range(K):
        terms = []
        for a in range(n):
            c = float(m.N_sign[a, k] * table[m.N_coef[a, k]])  # exact: the sign is +-1
            r = int(m.N_q[a, k])
            if r < n and c != 0.0:
                terms.append((c, r))
        forms.append(tuple(terms))
    candidates = []
    for b in map(int, m.order):
        if not ok[b]:
            continue  # this F fails the pivot guard here: never feasible in the general path
        sgn = 1.0 if det[b] > 0 else -1.0
        entries = []
        for i in range(n):
            k = int(m.V_index[b, i])
            row = k if k < K and forms[k] else None
            entries.append((bool(m.is_lam[b, i]), float(m.V_sign[b, i]) * sgn, row))
        candidates.append(Candidate(int(m.bases[b]), float(abs(det[b])), tuple(entries)))
    every_basis = m.all_bases_possible and bool(ok.all())
    # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignore
    failed = code(RESULTS.secondary_ray if every_basis else RESULTS.singular)  # type: ignore[arg-type]
    scales = [c for terms in forms for c, _ in terms] + [c.absdet for c in candidates]
    exact = bool(
        np.all(table == np.round(table))
        and np.all(np.abs(table) < 2.0**52)
        and all(_power_of_two(abs(c)) for c in scales)
    )
    return Baked(n, tuple(forms), tuple(candidates), f_scale, failed, exact)


def _power_of_two(x: float) -> bool:
    mantissa, _ = np.frexp(x)
    return x > 0 and mantissa == 0.5


def _times(c: float, x: Array) -> Array:
    """`c * x` for a Python float `c`; the same bits for c = +-1, without the multiply."""
    if c == 1.0:
        return x
    if c == -1.0:
        return -x
    return c * x


def baked_init(matrix: Matrix, F: Float[Array, " n n *batch"]) -> dict[str, Any]:
    """Per problem of F's batch: whether F equals `matrix` in every entry."""
    n = len(matrix)
    same = jnp.ones(F.shape[2:], bool)
    for i in range(n):
        for j in range(n):
            same = same & (F[i, j] == matrix[i][j])
    return dict(same=same)


def baked_compute(
    baked: Baked, tol: float, state: dict[str, Any], q: Float[Array, " n *batch"]
) -> Solution:
    """The general `Enumeration.compute` for the baked matrix (see the module docstring)."""
    n = baked.n
    batch = jnp.broadcast_shapes(state["same"].shape, q.shape[1:])
    rows = [jnp.broadcast_to(q[i], batch) for i in range(n)]
    qs, finite = jnp.abs(rows[0]), jnp.isfinite(rows[0])
    for row in rows[1:]:
        qs, finite = jnp.maximum(qs, jnp.abs(row)), finite & jnp.isfinite(row)
    thr_y = tol * qs
    thr_lam = thr_y / baked.f_scale
    N: list[Array | None] = []
    for terms in baked.forms:
        acc = None
        for coef, r in terms:
            t = _times(coef, rows[r])
            acc = t if acc is None else acc + t
        N.append(acc)
    # Basic values (times |det|) and feasibility of each candidate, in preference order.
    values: list[list[Array | None]] = []
    feasible: list[Array | None] = []
    for cand in baked.candidates:
        vals: list[Array | None] = []
        feas = None
        for is_lam, sign, k in cand.entries:
            Nk = None if k is None else N[k]
            if Nk is None:  # a structurally zero value: always feasible (threshold >= 0)
                vals.append(None)
                continue
            v = _times(sign, Nk)
            thr = thr_lam if is_lam else thr_y
            ok = v >= -(thr if cand.absdet == 1.0 else thr * cand.absdet)
            feas = ok if feas is None else feas & ok
            vals.append(v)
        values.append(vals)
        feasible.append(feas)
    nb = len(baked.candidates)
    first: Array = jnp.full(batch, nb, jnp.int32)
    for c in range(nb - 1, -1, -1):  # the first feasible candidate (nb: none)
        feas = feasible[c]
        first = jnp.full(batch, c, jnp.int32) if feas is None else jnp.where(feas, c, first)
    index = jnp.where(finite, jnp.where(state["same"], first, nb + 1), nb + 2)
    # Materialised once for all consumers (`materialise`: a division by an exact 1 that XLA
    # neither folds nor copies), as a float: exact for these small integers. (A gather from
    # a constant table does the same, but its fusions run element by element, 1.13x slower.)
    index = materialise(index.astype(q.dtype), opaque_one(qs[None, None]))
    good = index < nb
    nonfinite = index == nb + 2
    # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
    ok_code = code(RESULTS.successful)  # type: ignore[arg-type]
    wrong = code(RESULTS.wrong_structure)  # type: ignore[arg-type]
    nonfinite_code = code(RESULTS.nonfinite_input)  # type: ignore[arg-type]
    failed = jnp.where(index == nb, baked.failed_code, jnp.where(nonfinite, nonfinite_code, wrong))
    codes = jnp.where(good, ok_code, failed).astype(jnp.int32)
    # One select per candidate that gives output i a value, then the clip at 0; the others
    # (lam_i not basic, a structural zero, a failure) keep the start value. Non-finite input
    # is NaN in lam and y, another failure lam = 0 and y = q (the general path's values).
    lam_start = jnp.where(nonfinite, jnp.nan, 0.0)
    lam, y = [], []
    for i in range(n):
        acc_lam: Array = lam_start
        acc_y: Array = jnp.zeros(batch, q.dtype)
        for c, cand in enumerate(baked.candidates):
            val = values[c][i]
            if val is None:
                continue
            val = val if cand.absdet == 1.0 else val / cand.absdet
            if cand.mask >> i & 1:
                acc_lam = jnp.where(index == c, val, acc_lam)
            else:
                acc_y = jnp.where(index == c, val, acc_y)
        lam.append(jnp.maximum(acc_lam, 0.0))  # NaN stays NaN
        fallback = jnp.where(nonfinite, jnp.nan, rows[i])
        y.append(jnp.where(good, jnp.maximum(acc_y, 0.0), fallback))
    stats = dict(
        steps=jnp.full(batch, 2**n, jnp.int32), num_solutions=jnp.full(batch, -1, jnp.int32)
    )
    return Solution(jnp.stack(lam), jnp.stack(y), results_from_codes(codes), stats)
