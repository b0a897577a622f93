"""One MIQP problem as plain data (numbers, arrays as nested lists, option strings) and back.

`race_miqp` (`_race.py`) hands each of its child processes the problem in this form, as one
JSON document: no pickle, no callable, no plan file. A benchmark system is named (the child
takes the registry's model, checked against the nominal matrices); any other system travels
as its nominal matrices and sensitivities (`AffineModel`), which is all the planner reads of
a model (the paper's linearisation), so both ends solve the same MIQP.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from ..._allocation import RiskAllocation
from ..._lcs import LCS_FIELDS, SDLCS, AffineModel
from ..._options import WHEN, When, check_choice
from ..._task import StateConstraint, Task

__all__ = [
    "allocation_data",
    "allocation_from_data",
    "system_data",
    "system_from_data",
    "task_data",
    "task_from_data",
]


def _list(a) -> Any:
    return np.asarray(a, dtype=np.float64).tolist()


def system_data(system: SDLCS) -> dict[str, Any]:
    """`system` as plain data (`system_from_data` rebuilds it)."""
    from ... import systems

    benchmark = (
        system.name in systems.names() and system.model is systems.benchmark(system.name).model
    )
    return {
        "kind": "benchmark" if benchmark else "affine",
        "name": system.name,
        "params": system.params,
        "param_std": system.param_std,
        "W": _list(system.W),
        "V": _list(system.V),
        "state_names": list(system.state_names),
        "input_names": list(system.input_names),
        "contact_names": list(system.contact_names),
        "matrices": {f: _list(m) for f, m in system.nominal.as_dict().items()},
        "sensitivities": {
            p: {f: _list(getattr(d, f)) for f in LCS_FIELDS}
            for p, d in system.sensitivities().items()
        },
    }


def system_from_data(data: dict[str, Any]) -> SDLCS:
    """The `SDLCS` of `system_data`; `ValueError` where the rebuilt nominal matrices differ
    from the data's (a benchmark model that is not the sender's)."""
    from ... import systems

    mats = {f: np.asarray(data["matrices"][f], dtype=np.float64) for f in LCS_FIELDS}
    if data["kind"] == "benchmark":
        model = systems.benchmark(data["name"]).model
    else:
        sens = {
            p: {f: np.asarray(m, dtype=np.float64) for f, m in fields.items()}
            for p, fields in data["sensitivities"].items()
        }
        model = AffineModel(mats, sens, data["params"])
    system = SDLCS(
        model,
        data["params"],
        data["param_std"],
        np.asarray(data["W"], dtype=np.float64),
        np.asarray(data["V"], dtype=np.float64),
        name=data["name"],
        state_names=tuple(data["state_names"]),
        input_names=tuple(data["input_names"]),
        contact_names=tuple(data["contact_names"]),
    )
    got = system.nominal.as_dict()
    for f in LCS_FIELDS:
        if not np.array_equal(np.asarray(got[f]), mats[f]):
            raise ValueError(f"system_from_data: the rebuilt nominal {f} differs from the data")
    return system


def _bound(v: float) -> float | str:
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def task_data(task: Task) -> dict[str, Any]:
    """`task` as plain data (`task_from_data` rebuilds it; infinite bounds as "inf")."""
    return {
        "horizon": task.horizon,
        "dt": task.dt,
        "x0": _list(task.x0),
        "Sigma0": _list(task.Sigma0),
        "Q": _list(task.Q),
        "R": _list(task.R),
        "u_min": [_bound(v) for v in np.asarray(task.u_min).tolist()],
        "u_max": [_bound(v) for v in np.asarray(task.u_max).tolist()],
        "constraints": [
            {
                "a": list(c.a),
                "b": c.b,
                "risk": c.risk,
                "when": c.when if isinstance(c.when, str) else list(c.when),
                "name": c.name,
            }
            for c in task.constraints
        ],
        "epsilon": task.epsilon,
        "big_m": task.big_m,
        "lambda_u": _list(task.lambda_u),
        "delta": task.delta,
        "sigma_y": task.sigma_y,
    }


def task_from_data(data: dict[str, Any]) -> Task:
    """The `Task` of `task_data`."""
    constraints = []
    for c in data["constraints"]:
        when: When | tuple[int, ...]
        if isinstance(c["when"], str):
            check_choice("when", c["when"], WHEN)
            when = cast(When, c["when"])
        else:
            when = tuple(int(k) for k in c["when"])
        constraints.append(
            StateConstraint(
                a=tuple(float(v) for v in c["a"]),
                b=float(c["b"]),
                risk=float(c["risk"]),
                when=when,
                name=c["name"],
            )
        )
    return Task(
        horizon=int(data["horizon"]),
        dt=float(data["dt"]),
        x0=np.asarray(data["x0"], dtype=np.float64),
        Sigma0=np.asarray(data["Sigma0"], dtype=np.float64),
        Q=np.asarray(data["Q"], dtype=np.float64),
        R=np.asarray(data["R"], dtype=np.float64),
        u_min=np.asarray([float(v) for v in data["u_min"]]),
        u_max=np.asarray([float(v) for v in data["u_max"]]),
        constraints=constraints,
        epsilon=float(data["epsilon"]),
        big_m=float(data["big_m"]),
        lambda_u=np.asarray(data["lambda_u"], dtype=np.float64),
        delta=float(data["delta"]),
        sigma_y=data["sigma_y"],
    )


def allocation_data(allocation: RiskAllocation | None) -> dict[str, Any] | None:
    return None if allocation is None else allocation.to_dict()


def allocation_from_data(data: dict[str, Any] | None) -> RiskAllocation | None:
    if data is None:
        return None
    backoffs = data.get("backoffs")
    return RiskAllocation(
        state=np.asarray(data["state"], dtype=np.float64),
        comp=np.asarray(data["comp"], dtype=np.float64),
        backoffs=None if backoffs is None else np.asarray(backoffs, dtype=np.float64),
    )
