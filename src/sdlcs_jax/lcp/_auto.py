r"""`Auto`: choose a solver from the structure of $F$."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import numpy as np

from .._types import Array, Float
from ._baked import bake
from ._block import BlockTriangular, triangular_blocks
from ._diagonal import Diagonal
from ._enumeration import Enumeration
from ._lemke import Lemke
from ._solution import Solution
from ._solver import AbstractLCPSolver

#: Largest n for which Enumeration beats Lemke (measured, benchmarks/lcp_throughput.py);
#: at this n only with F shared by the batch.
ENUMERATION_MAX_N = 5
#: Largest n at which `Auto(count=True)` still enumerates (the trace grows as 4^n).
ENUMERATION_COUNT_MAX_N = 8


class Auto(AbstractLCPSolver):
    r"""Pick a solver from the structure of $F$.

    With a concrete $F$ (a numpy array, or a JAX array outside `jit`), `select(F)` decides:

    * diagonal with a positive diagonal (the cartpole's soft walls): `Diagonal()`;
    * block triangular (the pattern's strongly connected components, e.g. the dual
      manipulators' arm contacts before their friction block): `BlockTriangular`, with the
      rules below applied to each block, and blocks whose entries do not vary solved as a
      shared $F$;
    * otherwise, for $n \le 5$ (the friction LCPs) and one $F$ shared by the batch:
      `Enumeration(zeros=...)` with the exact zeros of `F` as its static sparsity pattern (a
      problem whose $F$ is non-zero there gets `RESULTS.wrong_structure`, never a wrong
      answer);
    * otherwise `Lemke()`: for $n > 5$, and for $n = 5$ with $F$ varying per problem,
      where it is measured faster than enumeration (which then recomputes every minor of
      $F$ per problem).

    With `count=True` it is `Enumeration(count=True)` for every non-diagonal $F$ up to
    $n = 8$ (only enumeration counts solutions).

    With a traced $F$ (inside `jit`, or batched by `vmap`) the structure is unknown, and the
    safe default is `Enumeration` for $n \le 5$ and `Lemke` above: both are exact on every
    matrix class of the benchmarks. A per-sample $F$ in the verifier is traced, so it passes
    the nominal $F$ to `select` once (with `per_lane=True`) and uses the returned solver; the
    samples share the nominal's zero pattern and matrix class.

    With `bake=True` (the verifier's choice), a block of $F$ that no problem changes (the
    dual manipulators' friction block, inside `BlockTriangular`) gets
    `Enumeration(matrix=<its entries>)` where its baked constants are exact (integer
    minors, power-of-two coefficients): the same results bit for bit, its minors compiled in
    as constants (faster in a rollout; a new compilation for each distinct matrix, so not
    the default for `solve_lcp` on changing concrete matrices).

    Arguments:
        count: count distinct solutions (`stats["num_solutions"]`).
        bake: bake the entries of constant blocks into the solver (see above; not with
            `count`).
    """

    count: bool = eqx.field(static=True, default=False)
    bake: bool = eqx.field(static=True, default=False)

    def select(
        self, F_example: Any, *, per_lane: bool | None = None, varying: Any = None
    ) -> AbstractLCPSolver:
        """The solver for a representative, concrete `F_example`.

        Arguments:
            F_example: shape (n, n), or (n, n, B) (then every problem must have the
                structure).
            per_lane: whether F will differ between the problems of a batch (default: True
                for an (n, n, B) example whose problems differ, else False).
            varying: optional (n, n) booleans, the entries that may differ between problems
                (default: all of them if `per_lane`, else none). Entries that vary are never
                taken as structural zeros.
        """
        F = np.asarray(F_example, dtype=np.float64)
        if F.ndim not in (2, 3) or F.shape[0] != F.shape[1]:
            raise ValueError(f"Auto.select: F: expected shape (n, n) or (n, n, B), got {F.shape}")
        n = F.shape[0]
        F = F.reshape(n, n, -1)
        if varying is None:
            if per_lane is None:
                per_lane = bool(np.any(F != F[..., :1]))
            varying = np.full((n, n), bool(per_lane))
        varying = np.asarray(varying, dtype=bool)
        if varying.shape != (n, n):
            raise ValueError(
                f"Auto.select: varying: expected shape ({n}, {n}), got {varying.shape}"
            )
        pattern = np.any(F != 0, axis=-1) | varying
        if not _positive_diagonal(F, pattern):
            blocks = triangular_blocks(pattern)
            if len(blocks) > 1:
                return self._blocks(F, varying, pattern, blocks)
        return self._one(F, varying, pattern)

    def _one(self, F, varying, pattern) -> AbstractLCPSolver:
        """The solver for one block (no triangular structure left)."""
        n = F.shape[0]
        if _positive_diagonal(F, pattern):
            return Diagonal()
        rows, cols = np.nonzero(~pattern)
        zeros = tuple((int(i), int(j)) for i, j in zip(rows, cols, strict=True))
        if self.count and n <= ENUMERATION_COUNT_MAX_N:
            return Enumeration(count=True, zeros=zeros)
        if n < ENUMERATION_MAX_N or (n == ENUMERATION_MAX_N and not varying.any()):
            return Enumeration(zeros=zeros)
        return Lemke()

    def _blocks(self, F, varying, pattern, blocks) -> AbstractLCPSolver:
        """A `BlockTriangular` solver, one `_one` choice per block."""
        solvers, shared, coupling = [], [], []
        earlier: list[int] = []
        for block in blocks:
            ix = np.ix_(block, block)
            solver = self._one(F[ix], varying[ix], pattern[ix])
            shared.append(not varying[block].any())  # the block's rows, coupling included
            C = None
            if self.bake and shared[-1] and isinstance(solver, Enumeration):
                solver = _baked(solver, F[ix])
                if solver.matrix is not None and earlier:
                    C = F[np.ix_(block, earlier)]
                    C = tuple(tuple(float(v) for v in row) for row in C[..., 0])
            solvers.append(solver)
            coupling.append(C)
            earlier += list(block)
        return BlockTriangular(
            tuple(map(tuple, blocks)),
            tuple(solvers),
            tuple(shared),
            tuple(coupling) if any(c is not None for c in coupling) else None,
            fused=self.bake,
        )

    def default(self, n: int) -> AbstractLCPSolver:
        """The solver used when F is traced (its structure unknown)."""
        if self.count and n <= ENUMERATION_COUNT_MAX_N:
            return Enumeration(count=True)
        return Enumeration() if n <= ENUMERATION_MAX_N else Lemke()

    def resolve(self, F: Float[Array, " n n *batch"]) -> AbstractLCPSolver:
        """`select(F)` for a concrete `F`, `default(n)` for a traced one."""
        if isinstance(F, jax.core.Tracer):
            return self.default(F.shape[0])
        return self.select(F)

    @property
    def counts_solutions(self) -> bool:
        # unknown before F is seen: whether it resolves to a counting solver depends on n and F
        return False

    def init(self, F: Float[Array, " n n *batch"]) -> Any:
        solver = self.resolve(F)
        return solver, solver.init(F)

    def compute(self, state: Any, q: Float[Array, " n *batch"]) -> Solution:
        solver, inner = state
        return solver.compute(inner, q)


def _baked(solver: Enumeration, F: np.ndarray) -> Enumeration:
    """`solver` with the block's matrix baked in, where every lane of F (n, n, B) has it."""
    if solver.count or not np.all(F == F[..., :1]) or not np.all(np.isfinite(F)):
        return solver
    matrix = tuple(tuple(float(v) for v in row) for row in F[..., 0])
    if not bake(matrix, solver.pivot_tol, solver.tol).exact:
        return solver  # bit-identical results only with exact constants (`_baked.py`)
    return Enumeration(zeros=solver.zeros, matrix=matrix)


def _positive_diagonal(F: np.ndarray, pattern: np.ndarray) -> bool:
    """Whether F (n, n, B) is diagonal with a positive diagonal in every lane."""
    n = F.shape[0]
    diag = F[np.arange(n), np.arange(n)]
    off = pattern & ~np.eye(n, dtype=bool)
    return bool(np.all(np.isfinite(F)) and np.all(diag > 0) and not off.any())
