r"""Block-triangular LCPs: solve the blocks of a structurally triangular $F$ one after another.

Order the indices into blocks $I_1, \dots, I_m$ such that the rows of block $b$ involve only
$\lambda$ of blocks $1..b$ ($F_{I_b I_c} = 0$ for $c > b$). Complementarity of block $b$ then
involves $\lambda_{I_b}$ alone once the earlier blocks are solved:

$$0 \le \lambda_{I_b} \perp q_{I_b} + \sum_{c < b} F_{I_b I_c}\lambda_{I_c}
+ F_{I_b I_b}\lambda_{I_b} \ge 0,$$

so the LCP is exactly a sequence of smaller LCPs, each with its own solver. The dual
manipulators' $F$ is of this kind: the two soft arm contacts ($y_i = \text{gap}_i +
\lambda_i / k$) do not involve the friction forces, and the friction block (the sliding box's
$F$) sees the arm forces only through $q$. Their $1/k$ varies per sample, the friction block
does not: `Auto.select(F, varying=...)` finds the blocks (strongly connected components of
the pattern, in dependency order) and marks which are the same for every problem, so that
each gets its fastest solver (a closed form and a shared-$F$ enumeration instead of a
per-sample $5\times5$ enumeration or Lemke).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._types import Array, Float
from ._solution import RESULTS, Solution, code, results_from_codes
from ._solver import AbstractLCPSolver, batch_shape, materialise, opaque_one


def triangular_blocks(pattern: np.ndarray) -> list[list[int]]:
    """Blocks of indices in solving order for the non-zero `pattern` (n, n) of F.

    The blocks are the strongly connected components of the graph "row i involves
    lambda_j", ordered so that every block depends only on itself and earlier blocks
    (Tarjan's algorithm emits the components in exactly this order).
    """
    n = pattern.shape[0]
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    order: list[list[int]] = []

    def visit(v: int) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in map(int, np.flatnonzero(pattern[v])):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            block = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                block.append(w)
                if w == v:
                    break
            order.append(sorted(block))

    for v in range(n):
        if v not in index:
            visit(v)
    return order


def _take(M, rows: tuple[int, ...], cols: tuple[int, ...]):
    """The sub-matrix M[rows][:, cols] with static indices (batch axes kept)."""
    return jnp.stack([jnp.stack([M[i, j] for j in cols]) for i in rows])


class BlockTriangular(AbstractLCPSolver):
    r"""Solve a block-triangular LCP block by block (see the module docstring).

    Arguments:
        blocks: the index blocks in solving order.
        solvers: one solver per block.
        shared: per block, whether its rows of $F$ (the diagonal block and the coupling to
            earlier blocks) are the same for every problem of a batch; such a block is
            solved with the first problem's $F$, i.e. as a shared $F$.

        coupling: optional, per block, the concrete coupling $F_{I_b, I_{<b}}$ (rows of
            Python floats) or None: baked in as constants (a zero term dropped, $\pm 1$ a
            sign; the same numbers), `Auto(bake=True)`'s choice for constant blocks. A
            problem whose $F$ differs there gets `RESULTS.wrong_structure`. An earlier
            $\lambda_j$ whose every term in the block is zero still enters its first row as
            $0 \cdot \lambda_j$, so that a non-finite $\lambda_j$ makes the block non-finite
            (NaN), as without baking.
        fused: materialise the earlier blocks' $\lambda$ once (`materialise`) before the
            later blocks read them: inside a rollout XLA would otherwise recompute each
            block's solve in every consumer of the solution. The same numbers (a division by
            an exact 1); `Auto(bake=True)`'s choice.

    `num_solutions` is the product of the blocks' counts where every block before the last
    with a count has a unique solution (exact then), and -1 otherwise.
    """

    blocks: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    solvers: tuple[AbstractLCPSolver, ...]
    shared: tuple[bool, ...] = eqx.field(static=True)
    coupling: tuple[tuple[tuple[float, ...], ...] | None, ...] | None = eqx.field(
        static=True, default=None
    )
    fused: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        flat = sorted(i for b in self.blocks for i in b)
        if flat != list(range(len(flat))):
            raise ValueError(f"BlockTriangular.blocks: not a partition of 0..n-1: {self.blocks}")
        if not (len(self.solvers) == len(self.shared) == len(self.blocks)):
            raise ValueError("BlockTriangular: one solver and one shared flag per block")

    def chunk_size(self, n: int) -> int | None:
        sizes = [s.chunk_size(len(b)) for s, b in zip(self.solvers, self.blocks, strict=True)]
        known = [s for s in sizes if s is not None]
        return min(known) if known else None

    @property
    def description(self) -> str:
        return f"BlockTriangular({', '.join(s.description for s in self.solvers)})"

    @property
    def counts_solutions(self) -> bool:
        return all(s.counts_solutions for s in self.solvers)

    def init(self, F: Float[Array, " n n *batch"]) -> Any:
        states, couplings = [], []
        same = jnp.ones(F.shape[2:], bool)
        earlier: tuple[int, ...] = ()
        for b, (block, solver, shared) in enumerate(
            zip(self.blocks, self.solvers, self.shared, strict=True)
        ):
            baked = None if self.coupling is None else self.coupling[b]
            for r, i in enumerate(block if baked is not None else ()):
                for c, j in enumerate(earlier):
                    same = same & (F[i, j] == baked[r][c])  # type: ignore[index]
            Fb = _take(F, block, block)
            C = _take(F, block, earlier) if earlier else None
            if shared and F.ndim > 2:
                Fb = Fb[..., :1]
                C = None if C is None else C[..., :1]
            states.append(solver.init(Fb))
            couplings.append(C)
            earlier = earlier + block
        one = opaque_one(F) if self.fused else None
        return dict(F=F, states=states, couplings=couplings, same=same, one=one)

    def compute(self, state: Any, q: Float[Array, " n *batch"]) -> Solution:
        n = q.shape[0]
        batch = batch_shape(state["F"], q)
        lam: list = [None] * n
        y: list = [None] * n
        # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
        codes = jnp.full(batch, code(RESULTS.successful), jnp.int32)  # type: ignore[arg-type]
        steps = jnp.zeros(batch, jnp.int32)
        num = jnp.ones(batch, jnp.int32)
        unique_so_far = jnp.ones(batch, bool)
        earlier: tuple[int, ...] = ()
        for b, (block, solver) in enumerate(zip(self.blocks, self.solvers, strict=True)):
            qb = []
            baked = None if self.coupling is None else self.coupling[b]
            for r, i in enumerate(block):
                acc = q[i]
                C = state["couplings"][b]
                for c, j in enumerate(earlier):
                    if baked is not None and r == 0 and not any(row[c] for row in baked):
                        acc = acc + 0.0 * lam[j]  # NaN propagates as without baking
                    elif baked is None:
                        acc = acc + C[r, c] * lam[j]
                    elif baked[r][c] == 1.0:  # the same bits as the product, without it
                        acc = acc + lam[j]
                    elif baked[r][c] == -1.0:
                        acc = acc - lam[j]
                    elif baked[r][c] != 0.0:  # a zero term: q + 0 * lam is q (or -0 for +0)
                        acc = acc + baked[r][c] * lam[j]
                qb.append(acc)
            sol = solver.compute(state["states"][b], jnp.stack(qb))
            last = b == len(self.blocks) - 1
            for r, i in enumerate(block):
                # later blocks read lam: computed once (y, read by the caller only, is not)
                lam[i] = (
                    sol.lam[r] if last or not self.fused else materialise(sol.lam[r], state["one"])
                )
                y[i] = sol.y[r]
            # mypy reads eqx.Enumeration members as str (pyright: as items), hence the ignores
            ok = codes == code(RESULTS.successful)  # type: ignore[arg-type]
            codes = jnp.where(ok, sol.result._value, codes)
            steps = steps + sol.stats["steps"]
            nb = sol.stats["num_solutions"]
            known = unique_so_far & (nb >= 1) & (num >= 1)
            num = jnp.where(known, num * nb, -1)
            unique_so_far = unique_so_far & (nb == 1)
            earlier = earlier + block
        if self.coupling is not None:
            codes = jnp.where(state["same"], codes, code(RESULTS.wrong_structure))  # type: ignore[arg-type]
        lam_arr = jnp.broadcast_to(jnp.stack(lam), (n, *batch))
        y_arr = jnp.broadcast_to(jnp.stack(y), (n, *batch))
        stats = dict(steps=steps, num_solutions=num.astype(jnp.int32))
        return Solution(lam_arr, y_arr, results_from_codes(codes), stats)
