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

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import write_json_atomic
from ._errors import PlanFileError
from ._lcs import LCS_FIELDS, SDLCS
from ._plan import Plan
from ._plan_json import Reader, parse_json
from ._plan_read import (
    FORMAT,
    FORMAT_2,
    read_allocation,
    read_certificate,
    read_plan,
    read_system,
    read_task,
)

__all__ = [
    "FORMAT",
    "FORMAT_2",
    "load_plan",
    "parse_json",
    "plan_from_dict",
    "plan_to_dict",
    "save_plan",
]

_TOP = ("format", "system", "task", "plan", "arrays")
_TOP_2_OPTIONAL = ("risk_allocation", "certificate")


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


# --- reading (the sections: `_plan_read`; the field checks: `_plan_json`) ---------------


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
    r = Reader(source)
    version = data.get("format") if isinstance(data, dict) else None
    optional = tuple(k for k in _TOP_2_OPTIONAL if k in data) if version == FORMAT_2 else ()
    top = r.obj(data, "", _TOP + optional)
    if top["format"] not in (FORMAT, FORMAT_2):
        r.fail(
            "format",
            f"unsupported format {top['format']!r}; this version reads {FORMAT!r} and {FORMAT_2!r}",
        )
    system = read_system(r, top["system"])
    task = read_task(r, top["task"], system)
    plan = read_plan(r, top["plan"], top["arrays"], system, task, version=top["format"])
    if version == FORMAT_2:
        extra: dict[str, Any] = {}
        if "risk_allocation" in top:
            extra["risk_allocation"] = read_allocation(r, top["risk_allocation"], task, system.nc)
        if "certificate" in top:
            extra["certificate"] = read_certificate(r, top["certificate"], task)
        plan = plan.replace(**extra)
    return plan
