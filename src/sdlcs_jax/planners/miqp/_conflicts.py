r"""Conflict (clique) inequalities between contact modes (`conflict_cuts=True`).

Two mode assignments $z_{k,i} = v$ and $z_{k',j} = w$ whose LP relaxation with both fixed
is infeasible cannot hold together in any feasible point of the MIQPCC, so
$\ell_a + \ell_b \le 1$ is valid, with the literal $\ell = z$ for $v = 1$ and $1 - z$ for
$v = 0$ (a clique inequality of the conflict graph). The LPs are the tightening's
(`_tighten.Relaxation`, SoPlex, about 0.3 ms each): every pair of channels at one step, and
every channel with itself at the next step. A pair is a conflict only where the LP is
proven infeasible; an undecided LP gives no inequality.
"""

from __future__ import annotations

import dataclasses

from ..._lcs import SDLCS
from ..._task import Task
from ._coefficients import Coefficients
from ._tighten import Relaxation

__all__ = ["Conflicts", "conflicts"]

#: one literal: (step, channel, mode value 0/1)
Literal = tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class Conflicts:
    """The conflicting pairs found and the LPs solved for them."""

    pairs: tuple[tuple[Literal, Literal], ...]
    lp_count: int


def conflicts(system: SDLCS, task: Task, coef: Coefficients) -> Conflicts:
    """The pairs of mode assignments that the LP relaxation proves incompatible."""
    import numpy as np

    relax = Relaxation(system, task, coef)
    zero = np.zeros(relax.n)
    N, nc = task.horizon, system.nc
    free = coef.forced < 0
    candidates: list[tuple[tuple[int, int], tuple[int, int]]] = []
    for k in range(N):
        for i in range(nc):
            for j in range(i + 1, nc):
                candidates.append(((k, i), (k, j)))
            if k + 1 < N:
                candidates.append(((k, i), (k + 1, i)))
    pairs: list[tuple[Literal, Literal]] = []
    for (k, i), (l, j) in candidates:
        if not (free[k, i] and free[l, j]):
            continue
        for v in (0, 1):
            for w in (0, 1):
                fix = {relax.z_col(k, i): float(v), relax.z_col(l, j): float(w)}
                if relax.maximise(zero, fix) is None:
                    pairs.append(((k, i, v), (l, j, w)))
    return Conflicts(tuple(pairs), relax.lp_count)
