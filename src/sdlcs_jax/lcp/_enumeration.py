r"""Enumeration of all $2^n$ complementary bases, branch-free, by Cramer's rule.

A basis is a set $S$ of indices with $\lambda_S$ and $y_{\bar S}$ basic:
$\lambda_S = -F_{SS}^{-1} q_S$, $y_{\bar S} = q_{\bar S} + F_{\bar S S}\lambda_S$. Each basic
value times $\det F_{SS}$ is a minor of the augmented matrix $[F\ q]$ (Cramer's rule for
$\lambda_S$, the Schur complement for $y_{\bar S}$):

$$N(T, t) = \det [F\ q]_{T,\ (T \setminus t) \cup q}, \qquad
\lambda_i \det F_{SS} = \pm N(S, i),\quad y_j \det F_{SS} = \pm N(S \cup j, j),$$

and $N(T, t)$ is linear in $q$ with minors of $F$ as coefficients. So `init` computes minors of
$F$ (Laplace expansion, one size at a time), and `compute` needs per problem one short inner
product with $q$ per $N$, a sign test per basis and a single division, for the chosen basis.
Entries of $F$ known to be zero (`zeros`) are dropped at trace time, and with them every
minor, coefficient and basis that they make structurally zero.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._types import Array, Float
from ._baked import Baked, Matrix, bake, baked_compute, baked_init, matrix_zeros
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import AbstractLCPSolver, batch_shape, f_scale, is_finite, q_scale

#: Beyond this n the trace and the work (about 4^n) are too large; Lemke is the tool there.
MAX_N = 8
#: Two basic solutions whose projections differ by less than this (relative to the scale of
#: lambda) are one solution: degenerate bases reproduce it up to round-off times cond(F_SS).
_COUNT_TOL = 1e-8

Key = tuple[tuple[int, ...], tuple[int, ...]]


def _members(mask: int, n: int) -> tuple[int, ...]:
    return tuple(i for i in range(n) if mask >> i & 1)


def basis_order(n: int) -> list[int]:
    """Bases as bitmasks in order of preference: fewest basic lambda, then lowest mask."""
    return sorted(range(2**n), key=lambda m: (bin(m).count("1"), m))


def _projection_weights(n: int) -> np.ndarray:
    # Fixed, incommensurate weights: distinct solutions have distinct projections unless
    # they differ along one hyperplane, which generic data never hits.
    return 1.0 + np.sqrt(np.arange(2, n + 2, dtype=np.float64)) % 1.0


def _drop(seq: tuple[int, ...], a: int) -> tuple[int, ...]:
    return seq[:a] + seq[a + 1 :]


class _Minors:
    """Everything about the enumeration that depends only on n and the zero pattern."""

    def __init__(self, n: int, zeros: frozenset[tuple[int, int]]):
        self.n = n
        self.zeros = zeros
        sets = [_members(mask, n) for mask in range(2**n)]
        # Minors needed: every det F_TT and every coefficient minor F[T \ r, T \ t].
        wanted: list[Key] = [(T, T) for T in sets]
        for T in sets:
            for t in T:
                wanted += [(_drop(T, a), tuple(c for c in T if c != t)) for a in range(len(T))]
        self.terms: dict[Key, list[tuple[bool, tuple[int, int], Key]]] = {}
        for key in wanted:
            self._expand(key)
        # Minors by size, structurally non-zero only; each size is one vectorised step.
        self.levels = [
            sorted(k for k, t in self.terms.items() if len(k[0]) == m and t)
            for m in range(1, n + 1)
        ]
        # All minors in one table: row 0 is the empty minor (1), the last row a zero.
        table = [((), ())] + [k for level in self.levels for k in level]
        self.row = {k: i for i, k in enumerate(table)}
        self.zero_row = len(table)
        # Level m: value = sum over term slots a of sign * F[flat index] * (level m-1)[sub],
        # the previous level extended by a zero row; empty slots read zeros.
        self.level_arrays = []
        for m, level in enumerate(self.levels, start=1):
            prev = self.levels[m - 2] if m > 1 else [((), ())]
            prev_row = {k: i for i, k in enumerate(prev)}
            f_idx = np.full((m, len(level)), n * n, np.int32)
            s_idx = np.full((m, len(level)), len(prev), np.int32)
            sign = np.zeros((m, len(level)))
            for k, key in enumerate(level):
                for a, (flip, (r, c), sub) in enumerate(self.terms[key]):
                    f_idx[a, k], s_idx[a, k] = r * n + c, prev_row[sub]
                    sign[a, k] = -1.0 if flip else 1.0
            self.level_arrays.append((f_idx, s_idx, sign))
        # N(T, t) = sum over r in T of c(T, t, r) q_r with c = +-minor(T \ r, T \ t).
        N_terms = {}
        for mask, T in enumerate(sets):
            for t in T:
                cols = tuple(c for c in T if c != t)
                row = []
                for a, r in enumerate(T):
                    key = (_drop(T, a), cols)
                    if self.nonzero(key):
                        row.append(((a + len(T) - 1) % 2 == 1, r, self.row[key]))
                if row:
                    N_terms[mask, t] = row
        self.N_index = {k: i for i, k in enumerate(N_terms)}
        K = len(N_terms)
        self.N_coef = np.full((n, K), self.zero_row, np.int32)  # term slot -> table row
        self.N_q = np.full((n, K), n, np.int32)  # term slot -> q row (n: a zero)
        self.N_sign = np.zeros((n, K))
        for k, row in enumerate(N_terms.values()):
            for a, (flip, r, table_row) in enumerate(row):
                self.N_coef[a, k], self.N_q[a, k] = table_row, r
                self.N_sign[a, k] = -1.0 if flip else 1.0
        # Bases whose det F_SS is structurally zero can never be used.
        self.bases = [mask for mask, T in enumerate(sets) if self.nonzero((T, T))]
        self.all_bases_possible = len(self.bases) == 2**n
        self.det_rows = np.array([self.row[T, T] for T in (sets[S] for S in self.bases)])
        # Per usable basis and index i: the N row of z_i det F_SS (K: a zero), its sign,
        # and whether z_i is a lambda (i in S) or a y.
        nb = len(self.bases)
        self.V_index = np.full((nb, n), K, np.int32)
        self.V_sign = np.ones((nb, n))
        self.is_lam = np.zeros((nb, n), bool)
        for b, S in enumerate(self.bases):
            members = sets[S]
            for i in range(n):
                if S >> i & 1:
                    flip = (len(members) - members.index(i)) % 2 == 1
                    n_key = (S, i)
                else:
                    flip = (len(members) - sum(1 for m in members if m < i)) % 2 == 1
                    n_key = (S | 1 << i, i)
                self.V_index[b, i] = self.N_index.get(n_key, K)
                self.V_sign[b, i] = -1.0 if flip else 1.0
                self.is_lam[b, i] = bool(S >> i & 1)
        # Preference order over the usable bases (positions into self.bases).
        slot = {S: b for b, S in enumerate(self.bases)}
        self.order = np.array([slot[S] for S in basis_order(n) if S in slot], np.int32)
        self.masks = np.array(self.bases, np.int32)[self.order]
        self.hadamard_sets = [sets[S] for S in self.bases]

    def nonzero(self, key: Key) -> bool:
        return not key[0] or bool(self.terms[key])

    def _expand(self, key: Key) -> None:
        """Laplace expansion of `key` along its last column, keeping non-zero terms."""
        if key in self.terms or not key[0]:
            return
        rows, cols = key
        m = len(rows)
        terms = []
        for a, r in enumerate(rows):
            entry = (r, cols[-1])
            if entry in self.zeros:
                continue
            sub = (_drop(rows, a), cols[:-1])
            self._expand(sub)
            if self.nonzero(sub):
                terms.append(((a + m - 1) % 2 == 1, entry, sub))
        self.terms[key] = terms


@functools.lru_cache(maxsize=64)
def _minors(n: int, zeros: frozenset[tuple[int, int]]) -> _Minors:
    return _Minors(n, zeros)


def minor_tables(n: int, zeros: frozenset[tuple[int, int]]) -> _Minors:
    """The index tables of the enumeration for size `n` and the zero pattern `zeros`
    (cached; shared with the baked path, `_baked.py`)."""
    return _minors(n, zeros)


class Enumeration(AbstractLCPSolver):
    r"""Examine every complementary basis; return the most preferred feasible one.

    Complete for every LCP that has a basic solution at a basis passing the pivot guard
    (every P-matrix; the friction LCPs of the benchmarks), and branch-free, so a batch runs
    at full vector speed. The work grows as $4^n$: use it for $n \le 5$ (up to 8 works,
    slowly) and `Lemke` above.

    **Several solutions.** Of all feasible bases, the one returned is the first in the order
    *fewest basic* $\lambda$ *, then lowest bitmask* ($S = \{\}$, then $\{0\}$ before
    $\{1\}$ before $\{0, 1\}$): the solution with the fewest active contact forces, e.g. for
    a sticking box the smallest friction force that holds it. The order is fixed, so the
    choice is deterministic.

    Arguments:
        count: also count the distinct basic solutions (`stats["num_solutions"]`, 0 if none);
            compares the basic solutions pairwise, which cuts the throughput 2-3x at
            $n = 5$. Without it `num_solutions` is -1.
        pivot_tol: a basis is used only if
            $|\det F_{SS}| > \text{pivot\_tol} \prod_{i \in S} \|F_{iS}\|_1$ (a fraction of
            Hadamard's bound): this rejects singular and near-singular bases.
        tol: feasibility tolerance, relative: $y_i \ge -\text{tol}\,\|q\|_\infty$ and
            $\lambda_i \ge -\text{tol}\,\|q\|_\infty / \max|F|$ (then clipped to 0).
        zeros: `(i, j)` entries of $F$ that are zero in every problem (a static sparsity
            pattern: `Auto().select` fills it from its example). They are skipped at trace
            time; a problem whose $F$ is non-zero there gets `RESULTS.wrong_structure`.
        chunk: lanes per chunk in `solve_lcp_batch` (None: the measured default for n).
        matrix: a concrete $F$ (a tuple of rows) that every problem has: its minors are
            baked into the trace as constants (`_baked.py`), with the same results as
            without it on that $F$ (a zero may differ in sign) and faster inside a rollout;
            `zeros` defaults to its exact zeros. A problem with another $F$ gets
            `RESULTS.wrong_structure`. Not with `count`. Each distinct matrix is a new
            compilation: `Auto(bake=True)` uses it for the blocks of $F$ that no sample
            changes.
    """

    count: bool = eqx.field(static=True, default=False)
    pivot_tol: float = eqx.field(static=True, default=1e-10)
    tol: float = eqx.field(static=True, default=1e-10)
    zeros: tuple[tuple[int, int], ...] = eqx.field(static=True, default=())
    chunk: int | None = eqx.field(static=True, default=None)
    matrix: Matrix | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if not (self.pivot_tol >= 0 and self.tol >= 0):
            raise ValueError(
                f"Enumeration: pivot_tol and tol must be >= 0, got {self.pivot_tol}, {self.tol}"
            )
        if self.matrix is not None:
            M = np.asarray(self.matrix, dtype=np.float64)
            if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)):
                raise ValueError(
                    f"Enumeration.matrix: expected a square matrix of finite numbers, got "
                    f"shape {M.shape}"
                )
            if self.count:
                raise ValueError("Enumeration: matrix= does not count solutions (count=False)")
            exact = set(matrix_zeros(self.matrix))
            if not {tuple(z) for z in self.zeros} <= exact:
                raise ValueError(
                    f"Enumeration.zeros: entries {sorted(set(self.zeros) - exact)} are not "
                    "zeros of matrix"
                )

    def chunk_size(self, n: int) -> int | None:
        if self.chunk is not None:
            return self.chunk
        # Measured (benchmarks/lcp_throughput.py): the working set of a chunk (every N and
        # every basis mask of its lanes) must stay in cache.
        return 1024 if n <= 3 else 512

    def _minors(self, n: int) -> _Minors:
        if n > MAX_N:
            raise ValueError(f"Enumeration: n = {n} > {MAX_N}; use Lemke() for large LCPs")
        zeros = frozenset((int(i), int(j)) for i, j in self.zeros)
        bad = [z for z in zeros if not (0 <= z[0] < n and 0 <= z[1] < n)]
        if bad:
            raise ValueError(f"Enumeration.zeros: entries {sorted(bad)} outside a {n}x{n} F")
        return _minors(n, zeros)

    @property
    def counts_solutions(self) -> bool:
        return self.count

    @property
    def description(self) -> str:
        return "Enumeration(baked)" if self.matrix is not None else "Enumeration"

    def _baked(self, n: int) -> Baked:
        assert self.matrix is not None
        if n != len(self.matrix):
            raise ValueError(
                f"Enumeration.matrix: {len(self.matrix)}x{len(self.matrix)}, F {n}x{n}"
            )
        self._minors(n)  # the size check
        return bake(self.matrix, self.pivot_tol, self.tol)

    def init(self, F: Float[Array, " n n *batch"]) -> dict[str, Any]:
        n = F.shape[0]
        if self.matrix is not None:
            self._baked(n)
            return baked_init(self.matrix, F)
        minors = self._minors(n)
        fb = F.shape[2:]
        col = (slice(None),) + (None,) * len(fb)  # a static per-row vector against F's batch
        F_ext = jnp.concatenate([F.reshape(n * n, *fb), jnp.zeros((1, *fb), F.dtype)])
        one = jnp.ones((1, *fb), F.dtype)
        zero = jnp.zeros((1, *fb), F.dtype)
        prev, levels = one, []
        for f_idx, s_idx, sign in minors.level_arrays:
            prev_ext = jnp.concatenate([prev, zero])
            value = jnp.zeros((f_idx.shape[1], *fb), F.dtype)
            for a in range(f_idx.shape[0]):
                value = value + sign[a][col] * F_ext[f_idx[a]] * prev_ext[s_idx[a]]
            # A minor feeds many larger ones; materialise each size once rather than let XLA
            # inline its expansion into every consumer.
            (prev,) = lax.optimization_barrier((value,))
            levels.append(prev)
        table = jnp.concatenate([one, *levels, zero])
        det = table[minors.det_rows]
        absF = jnp.abs(F)
        hadamard = []
        for T in minors.hadamard_sets:
            h = jnp.ones(fb, F.dtype)
            for i in T:
                h = h * sum(absF[i, j] for j in T if (i, j) not in minors.zeros)
            hadamard.append(h)
        ok = jnp.abs(det) > self.pivot_tol * jnp.stack(hadamard)
        pattern_ok = jnp.ones(fb, bool)
        for i, j in sorted(minors.zeros):
            pattern_ok = pattern_ok & (F[i, j] == 0)
        return dict(F=F, table=table, det=det, ok=ok, pattern_ok=pattern_ok, f_scale=f_scale(F))

    def compute(self, state: dict[str, Any], q: Float[Array, " n *batch"]) -> Solution:
        if self.matrix is not None:
            return baked_compute(self._baked(q.shape[0]), self.tol, state, q)
        F, table, det, ok = state["F"], state["table"], state["det"], state["ok"]
        n = F.shape[0]
        minors = self._minors(n)
        batch = batch_shape(F, q)
        col = (slice(None),) + (None,) * len(batch)
        qs = q_scale(q)
        thr_y = self.tol * qs
        thr_lam = thr_y / state["f_scale"]

        # Stage 1: every non-zero N(T, t), an inner product of minors with q.
        q_ext = jnp.concatenate([q, jnp.zeros((1, *q.shape[1:]), q.dtype)])
        N = jnp.zeros((minors.N_coef.shape[1], *batch), q.dtype)
        for a in range(n):
            N = N + minors.N_sign[a][col] * table[minors.N_coef[a]] * q_ext[minors.N_q[a]]
        # XLA copies cheap elementwise producers into every consumer; each barrier
        # materialises a stage once (in cache, for a chunk) instead.
        (N,) = lax.optimization_barrier((N,))

        # Stage 2: the basic values of every usable basis, times |det F_SS|, and feasibility.
        N_ext = jnp.concatenate([N, jnp.zeros((1, *batch), q.dtype)])
        sgn = jnp.sign(det)[:, None]
        absdet = jnp.abs(det)[:, None]
        V = N_ext[minors.V_index] * (minors.V_sign[(...,) + (None,) * len(batch)] * sgn)
        is_lam = minors.is_lam[(...,) + (None,) * len(batch)]
        thr = jnp.where(is_lam, thr_lam[None, None], thr_y[None, None]) * absdet
        feasible = (V >= -thr).all(axis=1) & ok
        (V, feasible) = lax.optimization_barrier((V, feasible))

        # Stage 3: the most preferred feasible basis and its values.
        feasible_o = feasible[minors.order]
        first = jnp.argmax(feasible_o, axis=0)
        found = feasible_o.any(axis=0)
        pick = (jnp.arange(len(minors.order))[col] == first[None]) & found[None]
        V_o = V[minors.order]
        z_num = jnp.where(pick[:, None], V_o, 0.0).sum(axis=0)
        dsel = jnp.where(pick, absdet[minors.order, 0], 0.0).sum(axis=0)
        msel = jnp.where(pick, minors.masks[col], 0).sum(axis=0)
        z = jnp.maximum(z_num / jnp.where(found, dsel, 1.0)[None], 0.0)
        bits = ((msel[None] >> np.arange(n, dtype=np.int32)[col]) & 1).astype(bool)
        lam = jnp.where(bits, z, 0.0)
        y = jnp.where(bits, 0.0, z)

        finite = is_finite(F, q)
        pattern_ok = state["pattern_ok"]
        # Nothing feasible: no solution exists if every basis was usable (guard passed);
        # otherwise one may sit at a basis the guard rejected.
        every_basis = ok.all(axis=0) if minors.all_bases_possible else False
        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        failed = jnp.where(every_basis, code(RESULTS.secondary_ray), code(RESULTS.singular))  # type: ignore[arg-type]
        codes = jnp.where(found, code(RESULTS.successful), failed)  # type: ignore[arg-type]
        codes = jnp.where(pattern_ok, codes, code(RESULTS.wrong_structure))  # type: ignore[arg-type]
        codes = jnp.where(finite, codes, code(RESULTS.nonfinite_input))  # type: ignore[arg-type]
        # Where nothing is feasible the empty basis (lambda = 0, y = q) is returned as is.
        good = (found & finite & pattern_ok)[None]
        lam = jnp.where(good, lam, jnp.where(finite[None], 0.0, jnp.nan))
        y = jnp.where(good, y, jnp.where(finite[None], q, jnp.nan))

        if self.count:
            w = np.where(minors.is_lam, _projection_weights(n)[None], 0.0)
            p = (V * w[(...,) + (None,) * len(batch)]).sum(axis=1) / jnp.where(
                ok, absdet[:, 0], 1.0
            )
            num_sol = _count_distinct(
                feasible[minors.order], p[minors.order], _COUNT_TOL * qs / state["f_scale"]
            )
            num_sol = jnp.where(finite & pattern_ok, num_sol, 0)
        else:
            num_sol = jnp.full(batch, -1, jnp.int32)
        stats = dict(steps=jnp.full(batch, 2**n, jnp.int32), num_solutions=num_sol)
        return Solution(
            jnp.broadcast_to(lam, (n, *batch)),
            jnp.broadcast_to(y, (n, *batch)),
            results_from_codes(jnp.broadcast_to(codes, batch)),
            stats,
        )


def _count_distinct(feasible: Array, p: Array, atol: Array) -> Array:
    """How many feasible bases have a solution unlike every feasible basis before them."""
    nb = p.shape[0]
    seen = jnp.zeros_like(feasible)
    # Compare basis b with basis b - k for every offset k: half of the pairs, by slices.
    for k in range(1, nb):
        same = (jnp.abs(p[k:] - p[:-k]) <= atol[None]) & feasible[:-k]
        seen = seen.at[k:].set(seen[k:] | same)
    return (feasible & ~seen).sum(axis=0).astype(jnp.int32)
