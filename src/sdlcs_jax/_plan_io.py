"""Plan files: versioned, self-contained JSON, validated strictly, written atomically.

A plan file is data: it is parsed as JSON (NaN, Infinity and numbers beyond float64 rejected,
naming the field), checked field by field, and never executed or unpickled. The format is
``"sdlcs-plan/1"``:

- ``system``: ``kind`` ("benchmark": rebuilt from the registered model at the stored physical
  parameters, and checked against the stored matrices; "affine": a user's system, nominal
  matrices plus one sensitivity per uncertain parameter), ``name``, ``params``, ``param_std``,
  ``W``, ``V``, the label lists, ``matrices`` (nominal) and ``sensitivities``.
- ``task``: horizon, dt, x0, Sigma0, Q, R, u_min/u_max (``null`` = unbounded), constraints
  (name, a, b, risk, when), epsilon, big_m, lambda_u, delta, sigma_y.
- ``plan``: method, solver, status, gap, objective, solve_time, settings.
- ``arrays``: u, x, lam, z, Sigma_x, psi.

Format ``"sdlcs-plan/2"`` is written only for a plan that uses a newer field at a non-default
value; a plan without them is written as ``"sdlcs-plan/1"``, byte for byte as before. Both are
read. The /2 fields (each optional in a /2 file, its absence the default; a /2 file without
any reads as the /1 plan it is):

- ``arrays.K``: feedback gains (N, nu, nx) of the policy
  ``u_k = clip(u[k] + K[k] (x_k - x[k]), u_min, u_max)``; a /1 file is read with K = 0.

- ``risk_allocation``: ``state`` (L, N+1), ``comp`` (N, nc) and optionally ``backoffs``
  (L, N+1): the MIQPCC's risks per (row, step) and (channel, step) where they are not the
  paper's uniform split (`sdlcs_jax.RiskAllocation`; checked: shapes, ranges, sum <= Delta).
- ``certificate``: the Monte Carlo certificate (`sdlcs_jax.Certificate`: method, samples,
  seed, violations, interval, confidence, delta, verdict, calibration_seeds,
  calibration_samples, iterations, stop_reason, budget); its interval is recomputed from its
  counts and its verdict from its interval, and its seed must not be a calibration seed.

Floats are written with Python's shortest round-trip repr, so a file round-trips exactly.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar, overload

import numpy as np

from ._allocation import RiskAllocation
from ._atomic import write_json_atomic
from ._certificate import CERTIFICATE_FIELDS, CERTIFICATE_METHODS, Certificate
from ._errors import PlanFileError
from ._lcs import LCS_FIELDS, SDLCS, AffineModel, lcs_shapes
from ._options import PLAN_METHODS, SIGMA_Y_MODES, WHEN
from ._plan import Plan
from ._task import MAX_HORIZON, StateConstraint, Task, lambda_u_within

FORMAT = "sdlcs-plan/1"
FORMAT_2 = "sdlcs-plan/2"  # a plan with gains, a risk allocation or a certificate (docstring)

_TOP = ("format", "system", "task", "plan", "arrays")
_TOP_2_OPTIONAL = ("risk_allocation", "certificate")
_SYSTEM = (
    "kind",
    "name",
    "params",
    "param_std",
    "W",
    "V",
    "state_names",
    "input_names",
    "contact_names",
    "matrices",
    "sensitivities",
)
_TASK = (
    "horizon",
    "dt",
    "x0",
    "Sigma0",
    "Q",
    "R",
    "u_min",
    "u_max",
    "constraints",
    "epsilon",
    "big_m",
    "lambda_u",
    "delta",
    "sigma_y",
)
_CONSTRAINT = ("name", "a", "b", "risk", "when")
_PLAN = ("method", "solver", "status", "gap", "objective", "solve_time", "settings")
_ARRAYS = ("u", "x", "lam", "z", "Sigma_x", "psi")
_SETTINGS_DEPTH = 32  # plan.settings nests a few levels; deeper is a corrupted file


# --- writing -------------------------------------------------------------------------------


def _list(a) -> Any:
    return np.asarray(a).tolist()


def _bounds(a) -> list:
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(a).tolist()]


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The JSON-compatible dictionary of `plan` (format sdlcs-plan/1; sdlcs-plan/2 where it
    has gains, a risk allocation or a certificate)."""
    out = _plan_to_dict_1(plan)
    if plan.risk_allocation is None and plan.certificate is None:
        return out
    out["format"] = FORMAT_2
    if plan.risk_allocation is not None:
        out["risk_allocation"] = plan.risk_allocation.to_dict()
    if plan.certificate is not None:
        out["certificate"] = plan.certificate.to_dict()
    return out


def _plan_to_dict_1(plan: Plan) -> dict[str, Any]:
    from . import systems

    s, t = plan.system, plan.task
    kind = "benchmark" if s.name in systems.names() and _is_benchmark_model(s) else "affine"
    sens = {
        p: {f: _list(getattr(d, f)) for f in LCS_FIELDS if np.any(np.asarray(getattr(d, f)))}
        for p, d in s.sensitivities().items()
    }
    return {
        "format": FORMAT,
        "system": {
            "kind": kind,
            "name": s.name,
            "params": s.params,
            "param_std": s.param_std,
            "W": _list(s.W),
            "V": _list(s.V),
            "state_names": list(s.state_names),
            "input_names": list(s.input_names),
            "contact_names": list(s.contact_names),
            "matrices": {f: _list(m) for f, m in s.nominal.as_dict().items()},
            "sensitivities": sens,
        },
        "task": {
            "horizon": t.horizon,
            "dt": t.dt,
            "x0": _list(t.x0),
            "Sigma0": _list(t.Sigma0),
            "Q": _list(t.Q),
            "R": _list(t.R),
            "u_min": _bounds(t.u_min),
            "u_max": _bounds(t.u_max),
            "constraints": [
                {
                    "name": c.name,
                    "a": list(c.a),
                    "b": c.b,
                    "risk": c.risk,
                    "when": c.when if isinstance(c.when, str) else list(c.when),
                }
                for c in t.constraints
            ],
            "epsilon": t.epsilon,
            "big_m": t.big_m,
            "lambda_u": _list(t.lambda_u),
            "delta": t.delta,
            "sigma_y": t.sigma_y,
        },
        "plan": {
            "method": plan.method,
            "solver": plan.solver,
            "status": plan.status,
            "gap": plan.gap if math.isfinite(plan.gap) else None,
            "objective": plan.objective,
            "solve_time": plan.solve_time,
            "settings": _jsonable(plan.settings),
        },
        "arrays": {
            "u": _list(plan.u),
            "x": _list(plan.x),
            "lam": _list(plan.lam),
            "z": np.asarray(plan.z, dtype=bool).tolist(),
            "Sigma_x": _list(plan.Sigma_x),
            "psi": _list(plan.psi),
            **({"K": _list(plan.K)} if plan.has_feedback else {}),
        },
    } | ({"format": FORMAT_2} if plan.has_feedback else {})


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _is_benchmark_model(system: SDLCS) -> bool:
    from . import systems

    return system.model is systems.benchmark(system.name).model


def save_plan(plan: Plan, path: str | os.PathLike) -> None:
    """Write `plan` to `path` (JSON, format sdlcs-plan/1, or /2 for a plan with gains, a risk
    allocation or a certificate; atomic)."""
    write_json_atomic(path, plan_to_dict(plan))


# --- reading -------------------------------------------------------------------------------

_Choice = TypeVar("_Choice", bound=str)  # one of an option's Literal values


class _Reader:
    """Field-by-field validation with messages `file: path.to.field: expected ..., got ...`."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> NoReturn:
        raise PlanFileError(f"{self.source}: {where}: {message}")

    def obj(self, value, where: str, keys: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            self.fail(where or "top level", f"expected an object, got {_kind(value)}")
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
            self.fail(where, f"expected a number, got {_kind(value)}")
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
            self.fail(where, f"expected a string, got {_kind(value)}")
        if choices is not None and value not in choices:
            self.fail(where, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, value, where: str, n: int) -> tuple[str, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(where, f"expected a list of {n} strings, got {_kind(value)}")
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
                        self.fail(path, f"expected true or false, got {_kind(v)}")
                    return v
                return self.number(v, path)
            if not isinstance(v, list):
                self.fail(path, f"expected a {ndim - depth}-d array, got {_kind(v)}")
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


def _kind(value) -> str:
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


def load_plan(path: str | os.PathLike) -> Plan:
    """Read and validate a plan file; raises `PlanFileError` naming the file and the field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFileError(f"{path}: cannot read: {exc}") from None
    return plan_from_dict(parse_json(text, str(path)), str(path))


def plan_from_dict(data: Any, source: str = "<plan>") -> Plan:
    """Validate a parsed plan file and build the `Plan` (see the module docstring)."""
    r = _Reader(source)
    version = data.get("format") if isinstance(data, dict) else None
    optional = tuple(k for k in _TOP_2_OPTIONAL if k in data) if version == FORMAT_2 else ()
    top = r.obj(data, "", _TOP + optional)
    if top["format"] not in (FORMAT, FORMAT_2):
        r.fail(
            "format",
            f"unsupported format {top['format']!r}; this version reads {FORMAT!r} and {FORMAT_2!r}",
        )
    system = _read_system(r, top["system"])
    task = _read_task(r, top["task"], system)
    plan = _read_plan(r, top["plan"], top["arrays"], system, task, version=top["format"])
    if version == FORMAT_2:
        extra: dict[str, Any] = {}
        if "risk_allocation" in top:
            extra["risk_allocation"] = _read_allocation(r, top["risk_allocation"], task, system.nc)
        if "certificate" in top:
            extra["certificate"] = _read_certificate(r, top["certificate"], task)
        plan = plan.replace(**extra)
    return plan


def _read_allocation(r: _Reader, raw, task: Task, nc: int) -> RiskAllocation:
    L, N = len(task.constraints), task.horizon
    keys = (
        ("state", "comp", "backoffs")
        if isinstance(raw, dict) and "backoffs" in raw
        else (
            "state",
            "comp",
        )
    )
    a = r.obj(raw, "risk_allocation", keys)
    alloc = RiskAllocation(
        state=r.array(a["state"], "risk_allocation.state", (L, N + 1)),
        comp=r.array(a["comp"], "risk_allocation.comp", (N, nc)),
        backoffs=(
            r.array(a["backoffs"], "risk_allocation.backoffs", (L, N + 1))
            if "backoffs" in a
            else None
        ),
    )
    try:
        alloc.check(task, nc, "risk_allocation")
    except ValueError as exc:
        raise PlanFileError(f"{r.source}: {exc}") from None
    if alloc.is_uniform(task, nc):
        r.fail("risk_allocation", "the paper's uniform split is the default: omit the field")
    return alloc


def _read_certificate(r: _Reader, raw, task: Task) -> Certificate:
    c = r.obj(raw, "certificate", CERTIFICATE_FIELDS)
    where = "certificate"
    interval = r.vector(c["interval"], f"{where}.interval")
    if interval.shape != (2,):
        r.fail(f"{where}.interval", f"expected [lower, upper], got {interval.shape[0]} numbers")
    seeds = c["calibration_seeds"]
    if not isinstance(seeds, list):
        r.fail(f"{where}.calibration_seeds", f"expected a list of integers, got {_kind(seeds)}")
    budget = c["budget"]
    cert = Certificate(
        method=r.string(c["method"], f"{where}.method", CERTIFICATE_METHODS),
        samples=r.integer(c["samples"], f"{where}.samples", positive=True),
        seed=r.integer(c["seed"], f"{where}.seed"),
        violations=r.integer(c["violations"], f"{where}.violations"),
        interval=(float(interval[0]), float(interval[1])),
        confidence=r.number(c["confidence"], f"{where}.confidence"),
        delta=r.number(c["delta"], f"{where}.delta"),
        verdict=r.string(c["verdict"], f"{where}.verdict", ("PASS", "FAIL", "INCONCLUSIVE")),
        calibration_seeds=tuple(
            r.integer(s, f"{where}.calibration_seeds[{i}]") for i, s in enumerate(seeds)
        ),
        calibration_samples=r.integer(c["calibration_samples"], f"{where}.calibration_samples"),
        iterations=r.integer(c["iterations"], f"{where}.iterations"),
        stop_reason=r.string(c["stop_reason"], f"{where}.stop_reason"),
        budget=None if budget is None else r.integer(budget, f"{where}.budget", positive=True),
    )
    try:
        cert.check(task.delta, "certificate")
    except ValueError as exc:
        raise PlanFileError(f"{r.source}: {exc}") from None
    return cert


def _read_system(r: _Reader, raw) -> SDLCS:
    from . import systems

    s = r.obj(raw, "system", _SYSTEM)
    kind = r.string(s["kind"], "system.kind", ("benchmark", "affine"))
    name = r.string(s["name"], "system.name")
    params = _float_map(r, s["params"], "system.params")
    std = _float_map(r, s["param_std"], "system.param_std")
    for p, v in std.items():
        if p not in params:
            r.fail(f"system.param_std.{p}", "not one of system.params")
        if not v > 0:
            r.fail(f"system.param_std.{p}", f"expected a positive std, got {v!r}")
    mats_raw = r.obj(s["matrices"], "system.matrices", LCS_FIELDS)
    h = r.vector(mats_raw["h"], "system.matrices.h")
    g = r.vector(mats_raw["g"], "system.matrices.g")
    nc, nx = h.shape[0], g.shape[0]
    B_rows = mats_raw["B"]
    nu = (
        len(B_rows[0]) if isinstance(B_rows, list) and B_rows and isinstance(B_rows[0], list) else 0
    )
    shapes = lcs_shapes(nx, nu, nc)
    mats = {f: r.array(mats_raw[f], f"system.matrices.{f}", shapes[f]) for f in LCS_FIELDS}
    sens_raw = s["sensitivities"]
    if not isinstance(sens_raw, dict):
        r.fail("system.sensitivities", f"expected an object, got {_kind(sens_raw)}")
    sens = {}
    for p, fields in sens_raw.items():
        where = f"system.sensitivities.{p}"
        if p not in std:
            r.fail(where, "sensitivity of a parameter that is not uncertain")
        if not isinstance(fields, dict):
            r.fail(where, f"expected an object, got {_kind(fields)}")
        for f in fields:
            if f not in shapes:
                r.fail(f"{where}.{f}", f"expected one of {', '.join(LCS_FIELDS)}")
        sens[p] = {f: r.array(m, f"{where}.{f}", shapes[f]) for f, m in fields.items()}
    W = r.covariance(s["W"], "system.W", nx)
    V = r.covariance(s["V"], "system.V", nc)
    labels = dict(
        state_names=r.strings(s["state_names"], "system.state_names", nx),
        input_names=r.strings(s["input_names"], "system.input_names", nu),
        contact_names=r.strings(s["contact_names"], "system.contact_names", nc),
    )
    if kind == "benchmark":
        if name not in systems.names():
            r.fail("system.name", f"unknown benchmark {name!r}; expected one of {systems.names()}")
        bench = systems.benchmark(name)
        if set(params) != set(bench.params):
            r.fail("system.params", f"expected the parameters {sorted(bench.params)}")
        model = bench.model
    else:
        model = AffineModel(mats, sens, params)
    try:
        system = SDLCS(model, params, std, W, V, name=name, **labels)
    except (ValueError, TypeError) as exc:
        r.fail("system", str(exc))
    got = system.nominal.as_dict()
    for f in LCS_FIELDS:
        if not np.allclose(got[f], mats[f], rtol=1e-12, atol=1e-14):
            r.fail(
                f"system.matrices.{f}",
                "does not match the model at the stored parameters (edited by hand?)",
            )
    return system


def _float_map(r: _Reader, raw, where: str) -> dict[str, float]:
    if not isinstance(raw, dict):
        r.fail(where, f"expected an object, got {_kind(raw)}")
    return {str(k): r.number(v, f"{where}.{k}") for k, v in raw.items()}


def _read_task(r: _Reader, raw, system: SDLCS) -> Task:
    t = r.obj(raw, "task", _TASK)
    nx, nu, nc = system.nx, system.nu, system.nc
    horizon = r.integer(t["horizon"], "task.horizon", positive=True, maximum=MAX_HORIZON)
    constraints = []
    if not isinstance(t["constraints"], list):
        r.fail("task.constraints", f"expected a list, got {_kind(t['constraints'])}")
    for i, c in enumerate(t["constraints"]):
        where = f"task.constraints[{i}]"
        c = r.obj(c, where, _CONSTRAINT)
        when = c["when"]
        if isinstance(when, list):
            when = tuple(r.integer(k, f"{where}.when[{j}]") for j, k in enumerate(when))
            if any(not 0 <= k <= horizon for k in when):
                r.fail(f"{where}.when", f"steps must lie in 0..{horizon}")
        else:
            when = r.string(when, f"{where}.when", WHEN)
        constraints.append(
            StateConstraint(
                a=tuple(r.array(c["a"], f"{where}.a", (nx,)).tolist()),
                b=r.number(c["b"], f"{where}.b"),
                risk=r.probability(c["risk"], f"{where}.risk"),
                when=when,
                name=r.string(c["name"], f"{where}.name"),
            )
        )
    u_min = r.array(t["u_min"], "task.u_min", (nu,), allow_null=True)
    u_max = r.array(t["u_max"], "task.u_max", (nu,), allow_null=True)
    big_m = r.number(t["big_m"], "task.big_m", positive=True)
    lambda_u = r.array(t["lambda_u"], "task.lambda_u", (nc,))
    if not lambda_u_within(lambda_u, big_m):
        r.fail("task.lambda_u", f"expected bounds in (0, big_m = {big_m}]")
    try:
        return Task(
            horizon=horizon,
            dt=r.number(t["dt"], "task.dt", positive=True),
            x0=r.array(t["x0"], "task.x0", (nx,)),
            Sigma0=r.covariance(t["Sigma0"], "task.Sigma0", nx),
            Q=r.covariance(t["Q"], "task.Q", nx),
            R=r.covariance(t["R"], "task.R", nu),
            u_min=np.where(np.isnan(u_min), -np.inf, u_min),
            u_max=np.where(np.isnan(u_max), np.inf, u_max),
            constraints=constraints,
            epsilon=r.number(t["epsilon"], "task.epsilon", positive=True),
            big_m=big_m,
            lambda_u=lambda_u,
            delta=r.probability(t["delta"], "task.delta"),
            sigma_y=r.string(t["sigma_y"], "task.sigma_y", SIGMA_Y_MODES),
        )
    except PlanFileError:
        raise
    except (ValueError, TypeError) as exc:
        r.fail("task", str(exc))


def _read_plan(
    r: _Reader, raw_plan, raw_arrays, system: SDLCS, task: Task, version: str = FORMAT
) -> Plan:
    p = r.obj(raw_plan, "plan", _PLAN)
    # /2: the optional arrays present in the file (a /1 file has none: K is an unknown field)
    optional = ("K",) if version == FORMAT_2 else ()
    present = tuple(k for k in optional if isinstance(raw_arrays, dict) and k in raw_arrays)
    a = r.obj(raw_arrays, "arrays", _ARRAYS + present)
    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    gap = p["gap"]
    settings = p["settings"]
    if not isinstance(settings, dict):
        r.fail("plan.settings", f"expected an object, got {_kind(settings)}")
    r.settings(settings, "plan.settings")
    x = r.array(a["x"], "arrays.x", (N + 1, nx))
    # x[0] = x0 is an equality constraint of the MIQP, met to the solver's feasibility
    # tolerance (stored plans: up to 5e-8); more than 1e-6 means an edited or mismatched file
    r.matches(x[0], task.x0, "arrays.x[0]", "task.x0", rtol=1e-6)
    Sigma_x = r.array(a["Sigma_x"], "arrays.Sigma_x", (N + 1, nx, nx))
    for k, S in enumerate(Sigma_x):
        r.psd(S, f"arrays.Sigma_x[{k}]")
    # Sigma_x[0] is the task's Sigma0 by construction (every planner copies it)
    r.matches(Sigma_x[0], task.Sigma0, "arrays.Sigma_x[0]", "task.Sigma0", rtol=1e-12)
    try:
        return Plan(
            system=system,
            task=task,
            method=r.string(p["method"], "plan.method", PLAN_METHODS),
            u=r.array(a["u"], "arrays.u", (N, nu)),
            x=x,
            lam=r.array(a["lam"], "arrays.lam", (N, nc)),
            z=r.array(a["z"], "arrays.z", (N, nc), dtype=bool),
            Sigma_x=Sigma_x,
            psi=r.array(a["psi"], "arrays.psi", (N, nc)),
            objective=r.number(p["objective"], "plan.objective"),
            status=r.string(p["status"], "plan.status"),
            gap=math.inf if gap is None else r.number(gap, "plan.gap", nonneg=True),
            solve_time=r.number(p["solve_time"], "plan.solve_time", nonneg=True),
            solver=r.string(p["solver"], "plan.solver"),
            settings=settings,
            K=r.array(a["K"], "arrays.K", (N, nu, nx)) if "K" in a else None,
        )
    except PlanFileError:
        raise
    except (ValueError, TypeError) as exc:
        r.fail("plan", str(exc))
