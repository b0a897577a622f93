"""Plan files' strict JSON and their field-by-field checks (`Reader`): every message names
the file and the field (`plans/x.json: task.horizon: expected a positive integer, got -3`)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, NoReturn, TypeVar, overload

import numpy as np

from ._errors import PlanFileError

_SETTINGS_DEPTH = 32  # plan.settings nests a few levels; deeper is a corrupted file

_Choice = TypeVar("_Choice", bound=str)  # one of an option's Literal values


class Reader:
    """Field-by-field validation with messages `file: path.to.field: expected ..., got ...`."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> NoReturn:
        raise PlanFileError(f"{self.source}: {where}: {message}")

    def obj(self, value, where: str, keys: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            self.fail(where or "top level", f"expected an object, got {describe(value)}")
        missing = [k for k in keys if k not in value]
        if missing:
            self.fail(where or "top level", f"missing field(s) {', '.join(missing)}")
        extra = sorted(set(value) - set(keys))
        if extra:
            self.fail(where or "top level", f"unknown field(s) {', '.join(extra)}")
        return value

    def number(self, value, where: str, *, positive=False, nonneg=False) -> float:
        if isinstance(value, _NonFinite):
            self.fail(where, f"expected a finite number, got {value}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {describe(value)}")
        try:
            value = float(value)
        except OverflowError:
            self.fail(where, f"expected a finite number, got {_short(value)} (beyond float64)")
        if not math.isfinite(value):
            self.fail(where, f"expected a finite number, got {value}")
        if positive and not value > 0:
            self.fail(where, f"expected a positive number, got {value!r}")
        if nonneg and value < 0:
            self.fail(where, f"expected a non-negative number, got {value!r}")
        return value

    def integer(self, value, where: str, *, positive=False, maximum: int | None = None) -> int:
        what = "a positive integer" if positive else "an integer"
        if isinstance(value, bool) or not isinstance(value, int) or (positive and value < 1):
            self.fail(where, f"expected {what}, got {_short(value)}")
        if maximum is not None and value > maximum:
            self.fail(where, f"expected {what} at most {maximum}, got {_short(value)}")
        return value

    @overload
    def string(self, value, where: str) -> str: ...

    @overload
    def string(self, value, where: str, choices: Sequence[_Choice]) -> _Choice: ...

    def string(self, value, where: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {describe(value)}")
        if choices is not None and value not in choices:
            self.fail(where, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, value, where: str, n: int) -> tuple[str, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(where, f"expected a list of {n} strings, got {describe(value)}")
        return tuple(self.string(v, f"{where}[{i}]") for i, v in enumerate(value))

    def array(self, value, where: str, shape: tuple[int, ...], *, allow_null=False, dtype=float):
        arr = self._nested(value, where, len(shape), allow_null, dtype)
        if arr.shape != shape:
            self.fail(where, f"expected shape {shape}, got {arr.shape}")
        return arr

    def vector(self, value, where: str, *, dtype=float) -> np.ndarray:
        return self._nested(value, where, 1, False, dtype)

    def _nested(self, value, where, ndim, allow_null, dtype):
        def walk(v, depth, path):
            if depth == ndim:
                if v is None and allow_null:
                    return np.nan
                if dtype is bool:
                    if not isinstance(v, bool):
                        self.fail(path, f"expected true or false, got {describe(v)}")
                    return v
                return self.number(v, path)
            if not isinstance(v, list):
                self.fail(path, f"expected a {ndim - depth}-d array, got {describe(v)}")
            return [walk(e, depth + 1, f"{path}[{i}]") for i, e in enumerate(v)]

        nested = walk(value, 0, where)
        try:
            return np.array(nested, dtype=np.float64 if dtype is float else bool)
        except ValueError:
            self.fail(where, "ragged array (rows of different lengths)")

    def covariance(self, value, where: str, n: int) -> np.ndarray:
        M = self.array(value, where, (n, n))
        self.psd(M, where)
        return M

    def matches(self, value, reference, where: str, name: str, *, rtol: float) -> None:
        """`value` equals the task's `reference` (called `name`) to `rtol` (1 + |reference|)."""
        value, reference = np.asarray(value), np.asarray(reference)
        if not np.all(np.abs(value - reference) <= rtol * (1.0 + np.abs(reference))):
            self.fail(where, f"expected {name} = {reference.tolist()}, got {value.tolist()}")

    def psd(self, M: np.ndarray, where: str) -> None:
        """`M` (n, n) is a covariance: symmetric and positive semidefinite (to rounding)."""
        if not np.allclose(M, M.T, rtol=1e-10, atol=1e-300):
            self.fail(where, "covariance must be symmetric")
        scale = max(float(np.max(np.abs(M))), 1e-300) if M.size else 1.0
        if M.size and np.linalg.eigvalsh(M).min() < -1e-12 * scale:
            self.fail(where, "covariance must be positive semidefinite")

    def settings(self, value, where: str, depth: int = 0) -> None:
        """Free-form planner settings: any JSON with finite numbers, nested a few levels."""
        if depth > _SETTINGS_DEPTH:
            self.fail(where, f"nested deeper than {_SETTINGS_DEPTH} levels")
        if isinstance(value, dict):
            for k, v in value.items():
                self.settings(v, f"{where}.{k}", depth + 1)
        elif isinstance(value, list):
            for i, v in enumerate(value):
                self.settings(v, f"{where}[{i}]", depth + 1)
        elif isinstance(value, _NonFinite):
            self.fail(where, f"expected a finite number, got {value}")

    def probability(self, value, where: str) -> float:
        p = self.number(value, where)
        if not 0 < p <= 0.5:
            self.fail(where, f"expected a probability in (0, 0.5], got {p!r}")
        return p


def describe(value) -> str:
    """How a JSON value reads in a message: "null", "number 3", "a list of 2", ..."""
    if value is None:
        return "null"
    if isinstance(value, _NonFinite):
        return f"number {value}"
    if isinstance(value, bool):
        return f"boolean {value}"
    if isinstance(value, int) and abs(value) >= 10**20:
        return _short(value)
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return type(value).__name__


def _short(value) -> str:
    """`repr(value)`, except that an integer of hundreds of digits is not printed in full."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20:
        sign = "a negative" if value < 0 else "an"
        return f"{sign} integer of {len(str(abs(value)))} digits"
    return repr(value)


class _NonFinite:
    """A NaN or Infinity token of the file, kept so that validation can name its field."""

    __slots__ = ("token",)

    def __init__(self, token: str):
        self.token = token

    def __repr__(self) -> str:
        return self.token


def parse_json(text: str, source: str) -> Any:
    """Strict JSON: duplicate keys are errors; NaN and Infinity (not JSON) are parsed as
    markers that every field check rejects, so that the message names the field."""

    def no_duplicates(pairs):
        keys = [k for k, _ in pairs]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"duplicate key(s) {', '.join(dup)}")
        return dict(pairs)

    try:
        return json.loads(text, parse_constant=_NonFinite, object_pairs_hook=no_duplicates)
    except (ValueError, RecursionError) as exc:
        raise PlanFileError(f"{source}: not valid JSON: {exc}") from None
