r"""Projected Gauss-Seidel: cheap sweeps for well-conditioned, diagonally dominant $F$."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
from jax import lax

from .._types import Array, Float
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import AbstractLCPSolver, batch_shape, is_finite, matvec, q_scale


class PGS(AbstractLCPSolver):
    r"""Projected Gauss-Seidel sweeps $\lambda_i \leftarrow \max(0, \lambda_i - y_i / F_{ii})$.

    Converges for symmetric positive definite $F$ and for (row) diagonally dominant $F$
    with a positive diagonal; elsewhere it may not, and says so. A sweep stops a problem
    once every update of the sweep was small: $F_{ii} |\Delta\lambda_i| \le
    \text{tol}\,\|q\|_\infty$ (that is $|\min(F_{ii}\lambda_i, y_i)|$, the natural residual
    at the update).

    Arguments:
        tol: relative convergence tolerance.
        max_sweeps: sweeps before `RESULTS.pgs_not_converged`.
        chunk: lanes per chunk in `solve_lcp_batch`.

    A non-positive diagonal entry gets `RESULTS.wrong_structure` (the sweep divides by it).
    """

    tol: float = eqx.field(static=True, default=1e-12)
    max_sweeps: int = eqx.field(static=True, default=500)
    chunk: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if not self.tol > 0:
            raise ValueError(f"PGS.tol: expected a positive tolerance, got {self.tol}")
        if self.max_sweeps < 1:
            raise ValueError(f"PGS.max_sweeps: expected at least 1, got {self.max_sweeps}")

    def chunk_size(self, n: int) -> int | None:
        return 512 if self.chunk is None else self.chunk

    def init(self, F: Float[Array, " n n *batch"]) -> dict[str, Any]:
        n = F.shape[0]
        d = jnp.stack([F[i, i] for i in range(n)])
        ok = (d > 0).all(axis=0)
        return dict(F=F, d=d, inv_d=1.0 / jnp.where(d > 0, d, 1.0), ok=ok)

    def compute(self, state: dict[str, Any], q: Float[Array, " n *batch"]) -> Solution:
        F, d, inv_d = state["F"], state["d"], state["inv_d"]
        n = F.shape[0]
        batch = batch_shape(F, q)
        finite = is_finite(F, q)
        usable = finite & state["ok"]
        thr = self.tol * q_scale(q)

        def cond(carry):
            _, active, _, it = carry
            return jnp.any(active) & (it < self.max_sweeps)

        def body(carry):
            lam, active, sweeps, it = carry
            rows = [lam[i] for i in range(n)]
            worst = jnp.zeros(batch, q.dtype)
            for i in range(n):
                y_i = q[i] + sum(F[i, j] * rows[j] for j in range(n))
                new = jnp.maximum(rows[i] - y_i * inv_d[i], 0.0)
                worst = jnp.maximum(worst, d[i] * jnp.abs(new - rows[i]))
                rows[i] = new
            new_lam = jnp.stack(rows)
            lam = jnp.where(active[None], new_lam, lam)
            sweeps = sweeps + active.astype(jnp.int32)
            return lam, active & ~(worst <= thr), sweeps, it + 1

        # zeros_like(q), not zeros: under shard_map the carry must vary across devices as q.
        lam0 = jnp.broadcast_to(jnp.zeros_like(q), (n, *batch))
        sweeps0 = jnp.zeros_like(lam0[0], dtype=jnp.int32)
        lam, active, sweeps, _ = lax.while_loop(
            cond, body, (lam0, usable, sweeps0, jnp.asarray(0, jnp.int32))
        )

        y = jnp.maximum(jnp.stack(matvec(F, lam)) + q, 0.0)
        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        codes = jnp.where(active, code(RESULTS.pgs_not_converged), code(RESULTS.successful))  # type: ignore[arg-type]
        codes = jnp.where(state["ok"], codes, code(RESULTS.wrong_structure))  # type: ignore[arg-type]
        codes = jnp.where(finite, codes, code(RESULTS.nonfinite_input))  # type: ignore[arg-type]
        lam = jnp.where(finite[None], lam, jnp.nan)
        y = jnp.where(finite[None], y, jnp.nan)
        stats = dict(steps=sweeps, num_solutions=jnp.full(batch, -1, jnp.int32))
        return Solution(
            jnp.broadcast_to(lam, (n, *batch)),
            jnp.broadcast_to(y, (n, *batch)),
            results_from_codes(jnp.broadcast_to(codes, batch)),
            stats,
        )
