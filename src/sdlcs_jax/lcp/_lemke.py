r"""Lemke's complementary pivoting, batched: one revised-simplex basis inverse per problem.

The tableau is $I y - F\lambda - \mathbf 1 z_0 = q$ (covering vector $\mathbf 1$).
Variables are numbered $y_j \to j$, $\lambda_j \to n + j$, $z_0 \to 2n$. Each problem keeps
the basis inverse $B^{-1}$ (the tableau's $y$ columns), the basic values and the basis; a
column is $B^{-1} a_e$, so a pivot costs $O(n^2)$ and no gather. Every lane of a batch runs
the same pivot loop, masked once it has finished; the loop stops when every lane has.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
from jax import lax

from .._types import Array, Float
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import AbstractLCPSolver, batch_shape, is_finite, matvec

_RUNNING, _SOLVED, _RAY = 0, 1, 2
#: Relative tolerance of a tie in the ratio test and in each lexicographic comparison.
_TIE = 1e-12


def _within(v: Array, low: Array) -> Array:
    return v <= low + _TIE * jnp.maximum(1.0, jnp.abs(low))


class Lemke(AbstractLCPSolver):
    r"""Lemke's method with covering vector $\mathbf 1$ and an anti-degeneracy rule.

    Ratio-test ties go first to the row where $z_0$ is basic (so it leaves as soon as it
    can; without this, degenerate friction LCPs end in false rays), then to the
    lexicographically smallest row of $[\,b,\ B^{-1}]/d$, which prevents cycling. Solves
    every LCP with a P-matrix and every solvable one with a copositive-plus $F$ (e.g. PSD
    matrices), and it is tested against brute-force enumeration on the degenerate friction
    LCPs of the benchmarks; it ends on a secondary ray when it finds no solution.

    Arguments:
        max_steps: pivot limit per problem (default $50(n + 1)$), then
            `RESULTS.max_steps_reached`.
        tol: a column entry takes part in the ratio test if it exceeds `tol` (absolute, as
            in `numpy_lemke`: rescale $F$ whose entries are far from 1).
        chunk: lanes per chunk in `solve_lcp_batch`: a batch loops until its slowest lane
            is done, so smaller chunks waste fewer masked pivots.
    """

    max_steps: int | None = eqx.field(static=True, default=None)
    tol: float = eqx.field(static=True, default=1e-12)
    chunk: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"Lemke.max_steps: expected at least 1, got {self.max_steps}")
        if not self.tol > 0:
            raise ValueError(f"Lemke.tol: expected a positive tolerance, got {self.tol}")

    def chunk_size(self, n: int) -> int | None:
        return 256 if self.chunk is None else self.chunk

    def init(self, F: Float[Array, " n n *batch"]) -> dict[str, Any]:
        return dict(F=F)

    def compute(self, state: dict[str, Any], q: Float[Array, " n *batch"]) -> Solution:
        F = state["F"]
        n = F.shape[0]
        batch = batch_shape(F, q)
        max_steps = 50 * (n + 1) if self.max_steps is None else self.max_steps
        finite = is_finite(F, q)
        # Non-finite lanes are frozen from the start; zeros keep NaN out of the shared loop.
        q0 = jnp.where(finite[None], q, 0.0)
        z0 = 2 * n

        extra = (None,) * len(batch)
        rows = jnp.arange(n, dtype=jnp.int32)[(...,) + extra]

        def pivot(Binv, rhs, basis, pick, d, entering):
            # `pick` is one row's one-hot, or all false (then `d` is zero): a lane that does
            # not pivot stays put.
            p = jnp.where(pick.any(axis=0), jnp.where(pick, d, 0.0).sum(axis=0), 1.0)
            prow = jnp.where(pick[:, None], Binv, 0.0).sum(axis=0) / p[None]
            prhs = jnp.where(pick, rhs, 0.0).sum(axis=0) / p
            Binv = jnp.where(pick[:, None], prow[None], Binv - d[:, None] * prow[None])
            rhs = jnp.where(pick, prhs[None], rhs - d * prhs[None])
            leaving = jnp.where(pick, basis, 0).sum(axis=0)
            basis = jnp.where(pick, entering, basis)
            return Binv, rhs, basis, leaving

        def first(mask, reverse=False):
            # One-hot of the first (last) true row of `mask`, all false if none.
            seen = jnp.cumsum(mask[::-1] if reverse else mask, axis=0)
            one = mask & ((seen[::-1] if reverse else seen) == 1)
            return one

        # First pivot: z0 enters in the row of the most negative q (the last of exact ties,
        # as numpy_lemke), which makes every basic value non-negative.
        low = q0.min(axis=0)
        start = finite & (low < 0)
        tied = (q0 <= (low + 1e-15 * jnp.maximum(1.0, jnp.abs(low)))[None]) & start[None]
        eye = jnp.eye(n, dtype=q.dtype)[(...,) + extra]
        # Built on zeros_like(q): under shard_map every carry must vary across devices as q.
        lanes = jnp.broadcast_to(jnp.zeros_like(q0), (n, *batch))
        Binv = eye + lanes[None]
        basis = rows + lanes.astype(jnp.int32)
        d = jnp.broadcast_to(jnp.where(start, -1.0, 0.0)[None], (n, *batch))
        Binv, rhs, basis, leaving = pivot(Binv, q0, basis, first(tied, True), d, jnp.int32(z0))
        entering = (leaving + n).astype(jnp.int32)
        status = jnp.where(start, _RUNNING, _SOLVED).astype(jnp.int32)
        steps = start.astype(jnp.int32)
        # The columns of every variable: [I, -F, -1] (y, lambda, z0).
        columns = jnp.concatenate(
            [
                jnp.broadcast_to(eye, (n, n, *F.shape[2:])),
                -F,
                -jnp.ones((n, 1, *F.shape[2:]), F.dtype),
            ],
            axis=1,
        )
        variables = jnp.arange(2 * n + 1, dtype=jnp.int32)[(None, slice(None)) + extra]

        def cond(carry):
            *_, status, _, it = carry
            return jnp.any(status == _RUNNING) & (it < max_steps)

        def body(carry):
            Binv, rhs, basis, entering, status, steps, it = carry
            active = status == _RUNNING
            a = jnp.where(variables == entering[None, None], columns, 0.0).sum(axis=1)
            d = (Binv * a[None]).sum(axis=1)
            cand = d > self.tol
            inv = 1.0 / jnp.where(cand, d, 1.0)
            ratio = jnp.where(cand, rhs * inv, jnp.inf)
            tie = cand & _within(ratio, ratio.min(axis=0, keepdims=True))
            z0_row = tie & (basis == z0)
            for k in range(n):  # the lexicographic rule on the rows of B^-1, column by column
                v = jnp.where(tie, Binv[:, k] * inv, jnp.inf)
                tie = tie & _within(v, v.min(axis=0, keepdims=True))
            pick = jnp.where(z0_row.any(axis=0, keepdims=True), z0_row, first(tie))
            ray = ~cand.any(axis=0)
            go = active & ~ray
            pick = pick & go[None]
            d = jnp.where(go[None], d, 0.0)
            Binv, rhs, basis, leaving = pivot(Binv, rhs, basis, pick, d, entering)
            status = jnp.where(active & ray, _RAY, status)
            status = jnp.where(go & (leaving == z0), _SOLVED, status)
            complement = jnp.where(leaving < n, leaving + n, leaving - n)
            entering = jnp.where(go, complement, entering).astype(jnp.int32)
            return Binv, rhs, basis, entering, status, steps + go.astype(jnp.int32), it + 1

        carry = (Binv, rhs, basis, entering, status, steps, jnp.asarray(1, jnp.int32))
        Binv, rhs, basis, entering, status, steps, _ = lax.while_loop(cond, body, carry)

        # lambda_j and y_j are the basic values where they are basic, else 0.
        lam = jnp.where(basis[None] == (n + rows)[:, None], rhs[None], 0.0).sum(axis=1)
        y_basic = jnp.where(basis[None] == rows[:, None], rhs[None], 0.0).sum(axis=1)
        lam = jnp.maximum(lam, 0.0)
        solved = status == _SOLVED
        # A failed lane returns its last lambda with the y it implies.
        y = jnp.where(solved[None], jnp.maximum(y_basic, 0.0), jnp.stack(matvec(F, lam)) + q0)

        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        codes = jnp.where(solved, code(RESULTS.successful), code(RESULTS.max_steps_reached))  # type: ignore[arg-type]
        codes = jnp.where(status == _RAY, code(RESULTS.secondary_ray), codes)  # type: ignore[arg-type]
        codes = jnp.where(finite, codes, code(RESULTS.nonfinite_input))  # type: ignore[arg-type]
        lam = jnp.where(finite[None], lam, jnp.nan)
        y = jnp.where(finite[None], y, jnp.nan)
        stats = dict(steps=steps, num_solutions=jnp.full(batch, -1, jnp.int32))
        return Solution(lam, y, results_from_codes(codes), stats)
