"""Every planning method by name, and `make_plan`, the one entry point over them."""

from __future__ import annotations

from typing import Any

from .._lcs import SDLCS
from .._options import METHODS, Method, check_choice
from .._plan import Plan
from .._task import Task
from ._baselines import CCC, ERM
from ._interface import AbstractPlanner
from ._miqpcc import MIQPCC, Nominal

#: The planner of each method (a new planner adds its class here and its name to `Method`).
PLANNERS: dict[Method, type[AbstractPlanner]] = {
    "miqpcc": MIQPCC,
    "nominal": Nominal,
    "erm": ERM,
    "ccc": CCC,
}

#: The options `planner_for` takes by name, and the methods each applies to (the others
#: ignore it, so that one set of command-line options serves every method).
_APPLIES: dict[str, tuple[Method, ...]] = {
    "solver": ("miqpcc", "nominal"),
    "time_limit": ("miqpcc", "nominal"),
    "mip_gap": ("miqpcc", "nominal"),
    "contact": ("miqpcc", "nominal"),
    "verbose": ("miqpcc", "nominal"),
    "progress": ("miqpcc", "nominal"),
    "sigma_x": ("miqpcc",),
    "feedback": ("miqpcc",),
    "feedback_forces": ("miqpcc",),
    "first_point": ("miqpcc", "nominal"),
    "threads": ("miqpcc", "nominal"),
    "race": ("miqpcc", "nominal"),
    "formulation": ("miqpcc", "nominal"),
    "mode_counts": ("miqpcc", "nominal"),
    "branching": ("miqpcc", "nominal"),
    "beta": ("erm", "ccc"),
    "delta_z": ("ccc",),
}


def planner_for(method: Method, **options: Any) -> AbstractPlanner:
    """The planner of `method` with the options that apply to it.

    Arguments:
        method: "miqpcc" (the paper's), "nominal", "erm" or "ccc".
        options: solver, time_limit, mip_gap (miqpcc, nominal); contact (miqpcc, nominal:
            "paper" or "lcp"); sigma_x (miqpcc: "paper" or "modes"); feedback (miqpcc:
            "none" or "lqr", docs/feedback.md); feedback_forces (miqpcc with feedback "lqr":
            "lambda_u" or "planned"); first_point, threads, race, formulation,
            mode_counts, branching (miqpcc, nominal: `MIQPSettings`); beta (erm, ccc);
            delta_z (ccc); verbose, progress (miqpcc, nominal). An option that does not apply to
            `method` is ignored, except a covariance model for the nominal plan.
    """
    check_choice("method", method, METHODS)
    unknown = sorted(set(options) - set(_APPLIES))
    if unknown:
        raise TypeError(f"planner_for: unknown option(s) {unknown}; expected {sorted(_APPLIES)}")
    if method == "nominal" and options.get("sigma_x", "paper") != "paper":
        raise ValueError("sigma_x: the nominal plan is noise-free; it has no covariance")
    if method != "miqpcc" and options.get("feedback", "none") != "none":
        raise ValueError(f"feedback: only the miqpcc plans a feedback policy, not {method!r}")
    return PLANNERS[method](**{k: v for k, v in options.items() if method in _APPLIES[k]})


def make_plan(
    system: SDLCS, task: Task, method: Method | AbstractPlanner = "miqpcc", **options: Any
) -> Plan:
    """Plan with `method`: a planner (`MIQPCC(...)`, `Nominal(...)`, `ERM(...)`, `CCC(...)`),
    or a method's name and its options (`planner_for`).

    Arguments:
        system, task: what to plan for.
        method: the planner, or "miqpcc" (the paper's), "nominal", "erm" or "ccc".
        options: with a name, as for `planner_for`: solver, time_limit, mip_gap (MIQP
            settings: miqpcc, nominal); beta (the ERM weight: erm, ccc); delta_z (the CCC
            risk: ccc); contact ("paper", the paper's epsilon band in contact, or "lcp",
            y-bar = 0 in contact: the plan is what the exact LCP does; miqpcc, nominal);
            sigma_x ("paper", the paper's state covariance, or "modes", along the plan's own
            contact modes, re-planned to a fixed point; miqpcc only); verbose (solver
            progress).
    """
    if isinstance(method, AbstractPlanner):
        if options:
            raise TypeError(
                f"make_plan: the planner holds its settings; got options {sorted(options)}"
            )
        return method.plan(system, task)
    return planner_for(method, **options).plan(system, task)
