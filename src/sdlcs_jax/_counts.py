"""`Counts`: the verifier's integer counts of a block, a chunk or a whole run."""

from __future__ import annotations

from typing import NamedTuple

import jax

from ._types import Array


class Counts(NamedTuple):
    """Integer counts over the valid samples of a block, a chunk or a whole run.

    A pytree (sums over blocks and devices are `jax.tree.map`s); `plus` adds two of them.
    """

    valid: Array  # () samples counted
    violations: Array  # () samples violating a counted constraint, or with a failed LCP
    terminal_violations: Array  # () the same with the terminal set's constraints alone
    lcp_failures: Array  # () samples with at least one failed LCP
    failed_solves: Array  # () failed LCPs in all
    mode_agree: Array  # () samples whose realised modes equal the plan's at every step
    mode_agree_channel: Array  # (nc,) the same, per contact channel
    multi_solution: Array  # () LCPs with more than one solution (where the solver counts)
    per_constraint: Array  # (L,) samples violating constraint l at some step
    per_step: Array  # (N+1,) samples violating a counted constraint at step k
    per_constraint_step: Array  # (N+1, L)
    saturated: Array  # (N, nu) samples whose policy input was clipped (0 for open-loop)
    mode_agree_acting: Array  # () as mode_agree, over the acting channels (slacks left out)

    def plus(self, other: Counts) -> Counts:
        return jax.tree.map(lambda a, b: a + b, self, other)
