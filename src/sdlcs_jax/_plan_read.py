"""Reading the sections of a plan file (system, task, plan and arrays, and the /2 fields) into
`SDLCS`, `Task`, `Plan`, `RiskAllocation` and `Certificate`, through a `Reader` (the format:
`_plan_io`'s docstring)."""

from __future__ import annotations

import math

import numpy as np

from ._allocation import RiskAllocation
from ._certificate import CERTIFICATE_FIELDS, CERTIFICATE_METHODS, Certificate
from ._errors import PlanFileError
from ._lcs import LCS_FIELDS, SDLCS, AffineModel, lcs_shapes
from ._options import PLAN_METHODS, SIGMA_Y_MODES, WHEN
from ._plan import Plan
from ._plan_json import Reader, describe
from ._task import MAX_HORIZON, StateConstraint, Task, lambda_u_within

FORMAT = "sdlcs-plan/1"
FORMAT_2 = "sdlcs-plan/2"  # a plan with gains, a risk allocation or a certificate (docstring)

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


def read_allocation(r: Reader, raw, task: Task, nc: int) -> RiskAllocation:
    """`risk_allocation` (/2): shapes, ranges and Boole sum checked; the uniform split refused."""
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


def read_certificate(r: Reader, raw, task: Task) -> Certificate:
    """`certificate` (/2): its fields, and its interval and verdict recomputed (`check`)."""
    c = r.obj(raw, "certificate", CERTIFICATE_FIELDS)
    where = "certificate"
    interval = r.vector(c["interval"], f"{where}.interval")
    if interval.shape != (2,):
        r.fail(f"{where}.interval", f"expected [lower, upper], got {interval.shape[0]} numbers")
    seeds = c["calibration_seeds"]
    if not isinstance(seeds, list):
        r.fail(f"{where}.calibration_seeds", f"expected a list of integers, got {describe(seeds)}")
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


def read_system(r: Reader, raw) -> SDLCS:
    """`system`: a benchmark rebuilt from its model, or an affine one; matrices checked."""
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
        r.fail("system.sensitivities", f"expected an object, got {describe(sens_raw)}")
    sens = {}
    for p, fields in sens_raw.items():
        where = f"system.sensitivities.{p}"
        if p not in std:
            r.fail(where, "sensitivity of a parameter that is not uncertain")
        if not isinstance(fields, dict):
            r.fail(where, f"expected an object, got {describe(fields)}")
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


def _float_map(r: Reader, raw, where: str) -> dict[str, float]:
    if not isinstance(raw, dict):
        r.fail(where, f"expected an object, got {describe(raw)}")
    return {str(k): r.number(v, f"{where}.{k}") for k, v in raw.items()}


def read_task(r: Reader, raw, system: SDLCS) -> Task:
    """`task`, with shapes from `system`."""
    t = r.obj(raw, "task", _TASK)
    nx, nu, nc = system.nx, system.nu, system.nc
    horizon = r.integer(t["horizon"], "task.horizon", positive=True, maximum=MAX_HORIZON)
    constraints = []
    if not isinstance(t["constraints"], list):
        r.fail("task.constraints", f"expected a list, got {describe(t['constraints'])}")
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


def read_plan(
    r: Reader, raw_plan, raw_arrays, system: SDLCS, task: Task, version: str = FORMAT
) -> Plan:
    """`plan` and `arrays` (a /2 file's `arrays.K` too) into the `Plan` of `system`, `task`."""
    p = r.obj(raw_plan, "plan", _PLAN)
    # /2: the optional arrays present in the file (a /1 file has none: K is an unknown field)
    optional = ("K",) if version == FORMAT_2 else ()
    present = tuple(k for k in optional if isinstance(raw_arrays, dict) and k in raw_arrays)
    a = r.obj(raw_arrays, "arrays", _ARRAYS + present)
    N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
    gap = p["gap"]
    settings = p["settings"]
    if not isinstance(settings, dict):
        r.fail("plan.settings", f"expected an object, got {describe(settings)}")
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
