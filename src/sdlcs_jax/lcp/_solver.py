r"""`AbstractLCPSolver` and the elementwise conventions every solver shares.

A solver sees $F$ with shape `(n, n, *batch_F)` and $q$ with shape `(n, *batch_q)`; the
leading axes are the matrix and vector indices, the trailing ones any batch, of equal rank
and broadcast together (a size-1 axis stands for "shared"). Each algorithm is written once,
with static Python loops over the indices and array operations over the batch: a single
problem is the case `batch = ()`, and the batch-last layout of `solve_lcp_batch` (batch
`(B,)`, a shared $F$ as `(n, n, 1)`) vectorises across lanes. A shared $F$ makes every
$F$-only quantity a scalar that XLA computes once.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax.numpy as jnp

from .._types import Array, Bool, Float
from ._solution import Solution

#: The stats every solver returns, so that a `Solution` has one tree structure.
STATS = ("steps", "num_solutions")


class AbstractLCPSolver(eqx.Module):
    r"""A solver of $\lambda \ge 0,\ y = q + F\lambda \ge 0,\ \lambda^\top y = 0$.

    Solving is split in two, like lineax's `init` / `compute`: `init` does the work that
    depends on $F$ alone (it runs once when $F$ is shared by a batch), `compute` the work for
    each $q$. Every field of a solver is static configuration.
    """

    @abc.abstractmethod
    def init(self, F: Float[Array, " n n *batch"]) -> Any:
        """The $F$-only part of the solve (a pytree whose leaves end in F's batch shape)."""

    @abc.abstractmethod
    def compute(self, state: Any, q: Float[Array, " n *batch"]) -> Solution:
        """Solve for `q`, elementwise over the batch, given `state = init(F)`."""

    @property
    def counts_solutions(self) -> bool:
        """Whether `stats["num_solutions"]` is a true count (or a proof of uniqueness) rather
        than -1, "cannot tell"."""
        return False

    @property
    def description(self) -> str:
        """A short name for reports: the class name, with what it was configured to do where
        that matters (`Enumeration(baked)`, a `BlockTriangular`'s blocks)."""
        return type(self).__name__

    def chunk_size(self, n: int) -> int | None:
        """Lanes per chunk that `solve_lcp_batch` uses for problems of size `n` (None: one
        chunk)."""
        return None


def batch_shape(F: Array, q: Array) -> tuple[int, ...]:
    """The broadcast batch shape of `F` (n, n, ...) and `q` (n, ...)."""
    return tuple(jnp.broadcast_shapes(F.shape[2:], q.shape[1:]))


def is_finite(F: Float[Array, " n n *batch"], q: Float[Array, " n *batch"]) -> Bool[Array, "*b"]:
    """Whether every entry of `F` and `q` is finite, per problem."""
    return jnp.isfinite(F).all(axis=(0, 1)) & jnp.isfinite(q).all(axis=0)


def q_scale(q: Float[Array, " n *batch"]) -> Float[Array, "*batch"]:
    r"""$\|q\|_\infty$ per problem: the scale of $y$ in the tolerances."""
    return jnp.abs(q).max(axis=0)


def f_scale(F: Float[Array, " n n *batch"]) -> Float[Array, "*batch"]:
    r"""$\max_{ij} |F_{ij}|$ per problem, at least the smallest normal number."""
    return jnp.maximum(jnp.abs(F).max(axis=(0, 1)), jnp.finfo(F.dtype).tiny)


def matvec(F: Float[Array, " n n *batch"], lam: Float[Array, " n *batch"]) -> list[Array]:
    r"""$F\lambda$ as a list of rows, by static loops (no batched dot)."""
    n = F.shape[0]
    rows = []
    for i in range(n):
        acc = F[i, 0] * lam[0]
        for j in range(1, n):
            acc = acc + F[i, j] * lam[j]
        rows.append(acc)
    return rows


def opaque_one(F: Float[Array, " n n *batch"]) -> Float[Array, "*batch"]:
    """Exactly 1.0 per problem of F's batch, computed from F's entries so that XLA cannot fold
    it to a constant where F varies per problem (the divisor of `materialise`)."""
    s = F.sum(axis=(0, 1))
    return jnp.where(jnp.isfinite(s), 1.0 + 0.0 * s, 1.0)


def materialise(x: Float[Array, "*batch"], one: Float[Array, "*batch"]) -> Float[Array, "*batch"]:
    r"""`x` itself, computed once: XLA copies cheap elementwise producers into each of their
    consumers, but not a division, which it counts as expensive. `x / 1` is exact (NaN,
    infinities and the sign of zero included; XLA's CPU code flushes subnormals to zero, here
    as in the arithmetic that made `x`). With `one` from `opaque_one` of a per-problem
    $F$ the division survives compilation; with a constant $F$ XLA folds it away."""
    return x / one
