"""The baseline plans of the paper's comparison (ERM at three betas, CCC at Delta_z = 0.5).

`benchmark_plans()` makes them for the three benchmarks; `replay_check` replays a plan's inputs
through the noise-free reference simulator and measures the terminal-set error. Run
`python -m sdlcs_jax.paper` for the table.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .. import systems
from .._plan import Plan
from .._simulate import Trajectory, simulate
from ..planners import plan_ccc, plan_erm
from ._tables import PAPER_BETAS


class ReplayCheck(NamedTuple):
    """A noise-free replay of a plan's inputs (nominal parameters, exact LCP each step)."""

    terminal_error: float  # max over terminal rows of (a^T x_N - b)_+ on the replay
    reached: bool  # terminal_error <= tol and every LCP solved
    plan_terminal_error: float  # the same on the plan's own mean x_N
    deviation: float  # max |x_replay - x_plan|
    trajectory: Trajectory


class BaselineRun(NamedTuple):
    """One baseline plan of the comparison and its replay."""

    system: str
    method: str
    beta: float
    delta_z: float | None
    plan: Plan
    replay: ReplayCheck


def replay_check(plan: Plan, *, tol: float = 1e-6) -> ReplayCheck:
    r"""Replay `plan.u` with `sdlcs_jax.simulate` from `task.x0`; measure the terminal error.

    Arguments:
        plan: any plan.
        tol: terminal error accepted as "reached" (round-off of a plan that sits on the
            boundary of the terminal set, as these plans do: they have no back-off).

    Returns:
        A `ReplayCheck`; the terminal error is $\max_l (a_l^\top x_N - b_l)_+$ over the task's
        terminal rows.
    """
    task = plan.task
    traj = simulate(plan.system, np.asarray(task.x0), np.asarray(plan.u))
    G, b, _, _ = task.constraint_arrays()
    term = task.terminal_mask()

    def err(xN):
        return float(np.max(G[term] @ xN - b[term], initial=0.0)) if term.any() else 0.0

    replay_err = err(traj.x[-1])
    return ReplayCheck(
        terminal_error=replay_err,
        reached=replay_err <= tol and traj.ok,
        plan_terminal_error=err(np.asarray(plan.x[-1])),
        deviation=float(np.max(np.abs(traj.x - np.asarray(plan.x)))),
        trajectory=traj,
    )


def benchmark_plans(
    names: Sequence[str] | None = None,
    *,
    betas: Sequence[float] = PAPER_BETAS,
    delta_z: float = 0.5,
    ccc_beta: float = 1e3,
    horizon: int | None = None,
    ccc_options: dict | None = None,
    **options,
) -> tuple[BaselineRun, ...]:
    r"""ERM at each beta and CCC at $\Delta_z$ for each benchmark, with their replays.

    Arguments:
        names: benchmark names (default: all three).
        betas: the ERM weights (default: the paper's 1e3, 1e4, 1e5).
        delta_z: CCC's $\Delta_z$ (the paper's 0.5).
        ccc_beta: the ERM weight inside CCC (the paper does not state it).
        horizon: override the benchmarks' N (default: the paper's 20).
        ccc_options: options for `plan_ccc` only (e.g. `ccc_relaxation`).
        options: passed to `plan_erm` and `plan_ccc` (e.g. `state_constraints`).

    Returns:
        One `BaselineRun` per (system, method, beta).
    """
    runs = []
    for name in names or systems.names():
        task_options: dict[str, Any] = {} if horizon is None else {"horizon": int(horizon)}
        system, task = systems.get(name, **task_options)
        for beta in betas:
            plan = plan_erm(system, task, beta=beta, **options)
            runs.append(BaselineRun(name, "erm", float(beta), None, plan, replay_check(plan)))
        plan = plan_ccc(
            system, task, delta_z=delta_z, beta=ccc_beta, **options, **(ccc_options or {})
        )
        runs.append(
            BaselineRun(name, "ccc", float(ccc_beta), float(delta_z), plan, replay_check(plan))
        )
    return tuple(runs)


def format_table(runs: Sequence[BaselineRun]) -> str:
    """A markdown table of the runs: status, objective, time, terminal errors.

    Arguments:
        runs: from `benchmark_plans`.

    Returns:
        The table as text.
    """
    lines = [
        "| system | method | beta | status | objective | solve s | plan term. err "
        "| replay term. err | replay reaches | max dev. |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        method = r.method if r.delta_z is None else f"{r.method} (Dz={r.delta_z:g})"
        lines.append(
            f"| {r.system} | {method} | {r.beta:.0e} | {r.plan.status} | "
            f"{r.plan.objective:.5g} | {r.plan.solve_time:.2f} | "
            f"{r.replay.plan_terminal_error:.2e} | {r.replay.terminal_error:.2e} | "
            f"{'yes' if r.replay.reached else 'no'} | {r.replay.deviation:.2e} |"
        )
    return "\n".join(lines)
