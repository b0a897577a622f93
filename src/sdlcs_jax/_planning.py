"""One entry point over every planning method: `make_plan(system, task, method, ...)`."""

from __future__ import annotations

from ._lcs import SDLCS
from ._plan import Plan
from ._task import Task

PLANNING_METHODS = ("miqpcc", "nominal", "erm", "ccc")


def make_plan(
    system: SDLCS,
    task: Task,
    method: str = "miqpcc",
    *,
    solver: str = "SCIP",
    time_limit: float | None = None,
    mip_gap: float = 1e-4,
    beta: float = 1e3,
    delta_z: float = 0.5,
    contact: str = "paper",
    sigma_x: str = "paper",
    verbose: bool = False,
) -> Plan:
    """Plan with `method`: "miqpcc" (the paper's), "nominal", "erm" or "ccc".

    Arguments:
        system, task: what to plan for.
        method: the planning method.
        solver, time_limit, mip_gap: MIQP settings (miqpcc, nominal; and the nominal warm
            start of the baselines).
        beta: the ERM weight (erm, ccc).
        delta_z: the CCC risk (ccc).
        contact: "paper" (the paper's epsilon band in contact) or "lcp" (y-bar = 0 in
            contact: the plan is what the exact LCP does; miqpcc, nominal).
        sigma_x: "paper" (the paper's state covariance) or "modes" (along the plan's own
            contact modes, re-planned to a fixed point; miqpcc only).
        verbose: print solver progress.
    """
    if method not in PLANNING_METHODS:
        raise ValueError(f"method: expected one of {PLANNING_METHODS}, got {method!r}")
    if method in ("miqpcc", "nominal"):
        from .plan import plan_miqpcc, plan_nominal

        if method == "nominal" and sigma_x != "paper":
            raise ValueError("sigma_x: the nominal plan is noise-free; it has no covariance")
        extra = {"sigma_x": sigma_x} if method == "miqpcc" else {}
        fn = plan_miqpcc if method == "miqpcc" else plan_nominal
        return fn(
            system,
            task,
            solver=solver,
            time_limit=time_limit,
            mip_gap=mip_gap,
            contact=contact,
            verbose=verbose,
            **extra,
        )
    from .baselines import plan_ccc, plan_erm

    if method == "erm":
        return plan_erm(system, task, beta=beta)
    return plan_ccc(system, task, delta_z=delta_z, beta=beta)
