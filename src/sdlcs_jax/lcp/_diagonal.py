r"""The closed form for a positive diagonal $F$ (decoupled contacts, e.g. the cartpole's walls)."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._types import Array, Float
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import AbstractLCPSolver, batch_shape, is_finite


class Diagonal(AbstractLCPSolver):
    r"""$\lambda_i = \max(0, -q_i / F_{ii})$, $y_i = \max(0, q_i)$: exact, no iteration.

    Valid when $F$ is diagonal with a positive diagonal (then the solution is unique, and
    `num_solutions` is 1). Problems whose $F$ has a non-zero off-diagonal entry or a
    non-positive diagonal entry get `RESULTS.wrong_structure`.
    """

    chunk: int | None = eqx.field(static=True, default=None)

    def chunk_size(self, n: int) -> int | None:
        return self.chunk

    @property
    def counts_solutions(self) -> bool:
        return True  # a positive diagonal has exactly one solution

    def init(self, F: Float[Array, " n n *batch"]) -> dict[str, Any]:
        n = F.shape[0]
        d = jnp.stack([F[i, i] for i in range(n)])
        off_diagonal = ~np.eye(n, dtype=bool).reshape((n, n) + (1,) * (F.ndim - 2))
        ok = (d > 0).all(axis=0) & ~jnp.where(off_diagonal, F != 0, False).any(axis=(0, 1))
        return dict(F=F, inv_d=1.0 / jnp.where(d > 0, d, 1.0), ok=ok)

    def compute(self, state: dict[str, Any], q: Float[Array, " n *batch"]) -> Solution:
        F = state["F"]
        n = F.shape[0]
        batch = batch_shape(F, q)
        finite = is_finite(F, q)
        lam = jnp.maximum(-q * state["inv_d"], 0.0)
        y = jnp.maximum(q, 0.0)
        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        codes = jnp.where(state["ok"], code(RESULTS.successful), code(RESULTS.wrong_structure))  # type: ignore[arg-type]
        codes = jnp.where(finite, codes, code(RESULTS.nonfinite_input))  # type: ignore[arg-type]
        lam = jnp.where(finite[None], lam, jnp.nan)
        y = jnp.where(finite[None], y, jnp.nan)
        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        num = jnp.where(codes == code(RESULTS.successful), 1, -1).astype(jnp.int32)  # type: ignore[arg-type]
        stats = dict(steps=jnp.zeros(batch, jnp.int32), num_solutions=num)
        return Solution(
            jnp.broadcast_to(lam, (n, *batch)),
            jnp.broadcast_to(y, (n, *batch)),
            results_from_codes(jnp.broadcast_to(codes, batch)),
            stats,
        )
