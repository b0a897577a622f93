"""The checks and the copy-with-changes that the model's immutable records share (`LCS`,
`SDLCS`, `Task`, `Plan`): one message format, one place."""

from __future__ import annotations

import inspect
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def shape_error(owner: str, field: str, expected: tuple[int, ...], got: tuple[int, ...]) -> str:
    """`"<owner>.<field>: expected shape <expected>, got <got>"`."""
    return f"{owner}.{field}: expected shape {expected}, got {got}"


def check_covariance(owner: str, name: str, M: np.ndarray, n: int) -> None:
    """Raise `ValueError` naming `<owner>.<name>` unless `M` is a finite symmetric PSD n x n."""
    if M.shape != (n, n):
        raise ValueError(shape_error(owner, name, (n, n), M.shape))
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{owner}.{name}: entries must be finite")
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{owner}.{name}: covariance must be symmetric")
    scale = max(float(np.max(np.abs(M))), 1e-300)
    lowest = float(np.min(np.linalg.eigvalsh(M))) if n else 0.0
    if lowest < -1e-12 * scale:
        raise ValueError(
            f"{owner}.{name}: covariance must be positive semidefinite "
            f"(smallest eigenvalue {lowest:.3g})"
        )


def replace(obj: T, **changes: Any) -> T:
    """A copy of `obj` with some constructor arguments changed, validated like a new one.

    Every constructor argument of `type(obj)` must be readable as an attribute of the same
    name (a field or a property); a change that names no argument is a `TypeError`.
    """
    cls = type(obj)
    names = [n for n in inspect.signature(cls.__init__).parameters if n != "self"]
    unknown = sorted(set(changes) - set(names))
    if unknown:
        raise TypeError(
            f"{cls.__name__}.replace: unknown field(s) {unknown}; expected {sorted(names)}"
        )
    return cls(**{**{n: getattr(obj, n) for n in names}, **changes})
