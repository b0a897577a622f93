"""The rollout's linear algebra, unrolled over the static sparsity of the model's matrices.

Vectors are lists of per-sample arrays (sample axis last); a matrix entry that does not vary
with the uncertain parameters is a Python float, so that a zero drops its term and a one its
multiplication (`RolloutSpec.varying`, `_rollout`'s module docstring).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:
    from ._rollout_spec import RolloutSpec


def entry(spec: RolloutSpec, mats, field: str, idx):
    """Entry `idx` of matrix `field`: per-sample array if it varies, else a Python float."""
    if idx in spec.varying[field]:
        return getattr(mats, field)[idx]
    return float(spec.const[field][idx])


def matvec(spec, mats, field: str, v: list) -> list:
    """Rows of `M @ v` for a (rows, len(v)) matrix, `v` a list of per-sample arrays."""
    M = spec.const[field]
    rows = []
    for i in range(M.shape[0]):
        acc = None
        for j in range(M.shape[1]):
            c = entry(spec, mats, field, (i, j))
            if isinstance(c, float) and c == 0.0:
                continue
            term = v[j] if (isinstance(c, float) and c == 1.0) else c * v[j]
            acc = term if acc is None else acc + term
        rows.append(acc)
    return rows


def dense_const(M: np.ndarray, v: list) -> list:
    """Rows of a constant matrix times a list of per-sample arrays (factor matrices)."""
    rows = []
    for i in range(M.shape[0]):
        acc = None
        for j in range(M.shape[1]):
            if M[i, j] != 0.0:
                term = float(M[i, j]) * v[j]
                acc = term if acc is None else acc + term
        rows.append(acc)
    return rows


def add(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def vector(spec, mats, field: str, like) -> list:
    out = []
    for i in range(spec.const[field].shape[0]):
        c = entry(spec, mats, field, (i,))
        out.append(c if not isinstance(c, float) else (None if c == 0.0 else c + 0 * like))
    return out


def lcp_matrix(spec: RolloutSpec, mats):
    """F for `solver.init`: constant (n, n, 1), or (n, n, S) with the varying entries."""
    if not spec.varying["F"]:
        return jnp.asarray(spec.const["F"])[..., None]
    n = spec.nc
    lanes = None
    for idx in spec.varying["F"]:
        lanes = mats.F[idx].shape[-1]
    rows = []
    for i in range(n):
        row = []
        for j in range(n):
            c = entry(spec, mats, "F", (i, j))
            row.append(jnp.full((lanes,), c) if isinstance(c, float) else c)
        rows.append(jnp.stack(row))
    return jnp.stack(rows)
