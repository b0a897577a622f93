"""What a plan records of one MIQP solve: its solver stages (`Stage`, `SolveStats`) and the
settings record of the plan file (`settings_record`, JSON-compatible)."""

from __future__ import annotations

import json
from typing import Any

import equinox as eqx
import numpy as np

from ..._plan import Plan
from ..._task import Task
from .._miqpcc import MIQPSettings
from ._coefficients import Coefficients
from ._solvers import SolveInfo

__all__ = ["SolveStats", "Stage", "settings_record"]


class Stage(eqx.Module):
    """One solver run: its seconds, status, gap (None where infinite), and whether it started
    from an incumbent."""

    time: float
    status: str
    gap: float | None
    warm: bool

    def record(self) -> dict[str, Any]:
        return {"time": self.time, "status": self.status, "gap": self.gap, "warm": self.warm}


class SolveStats(eqx.Module):
    """What one MIQP solve spent: the tightening LPs and the solver stages, in order."""

    tighten_lps: int = 0
    stages: tuple[Stage, ...] = ()

    @property
    def solver_time(self) -> float:
        return sum(s.time for s in self.stages)

    def with_lps(self, count: int) -> SolveStats:
        return SolveStats(self.tighten_lps + count, self.stages)

    def with_stage(self, stage: Stage) -> SolveStats:
        return SolveStats(self.tighten_lps, self.stages + (stage,))


def settings_record(
    task: Task,
    s: MIQPSettings,
    coef: Coefficients,
    info: SolveInfo,
    stats: SolveStats,
    *,
    method: str,
    given_sigma_x: bool,
    used_plan: bool,
    seconds: float,
) -> dict[str, Any]:
    """What the plan file records of the settings and the solve (JSON-compatible)."""
    return {
        "sigma_y": task.sigma_y,
        "sigma_x": "given" if given_sigma_x else "paper",
        "big_m": "tightened" if s.tighten else "constant",
        "big_m_value": task.big_m,
        "tighten": bool(s.tighten),
        "tighten_rounds": int(s.tighten_rounds) if s.tighten else 0,
        "tighten_lps": int(stats.tighten_lps),
        "forced_modes": int(np.count_nonzero(coef.forced >= 0)),
        "warm_start": "plan" if isinstance(s.warm_start, Plan) else bool(s.warm_start),
        "warm_start_used": bool(used_plan or len(stats.stages) > 1),
        "warm_start_time": float(s.warm_start_time),
        "cost_cutoff": coef.cost_cutoff,
        "contact": s.contact,
        "polish": s.polish,
        "time_limit": None if s.time_limit is None else float(s.time_limit),
        "mip_gap": float(s.mip_gap),
        "solver_options": json.loads(json.dumps(s.options, default=str)),
        "stages": [stage.record() for stage in stats.stages],
        "nodes": info.nodes,
        "dual_bound": None if info.dual_bound is None else float(info.dual_bound),
        "planner_time": float(seconds),
        "uncertainty": "removed" if method == "nominal" else "as modelled",
    }
