"""Every plan of the paper's tables: MIQPCC at every Delta (chained), the nominal plan and
the baselines; planned one by one or written to a folder (how verify/plans is made)."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from .. import systems
from .._options import CONTACT_FORMS, METHODS, Contact, Method
from .._plan import Plan
from .._plan_io import save_plan
from ..planners import make_plan, plan_miqpcc
from ..planners.miqp import raise_if_interrupted
from ._tables import LCP_VARIANT_TASK, paper_settings, plan_filename

__all__ = ["make_paper_plan", "paper_plans", "write_paper_plans"]

_TASK_KEYS = ("lambda_u", "u_bound", "sigma_y", "big_m", "horizon", "epsilon")


def paper_plans(
    names: Iterable[str] | None = None,
    *,
    time_limit: float | None = 60.0,
    chain: bool = True,
    **options,
) -> Iterator[tuple[str, float, Plan]]:
    r"""Plan every registered benchmark at each of the paper's Delta values (MIQPCC, SCIP).

    With `chain` the Delta values of one benchmark are solved from the smallest up, and each
    solve starts from the previous plan: a smaller $\Delta$ only tightens the constraints
    (larger $\alpha$, $\zeta$, $\eta$; $\Sigma_x$ and $\psi$ do not depend on $\Delta$), so that
    plan is feasible at the next $\Delta$, its cost bounds the inputs of the next optimum, and
    the solver skips the search for a first good point (the dual manipulators' bottleneck).
    The result is the same optimum as an independent solve.

    Arguments:
        names: benchmark names (default: all, in the paper's table order).
        time_limit: solver seconds per plan; a plan stopped at the limit keeps its gap.
        chain: warm-start each Delta from the plan of the next smaller one.
        options: passed to `plan_miqpcc` (e.g. `tighten=False`, `mip_gap=1e-3`) and, for the
            task settings `lambda_u`, `u_bound`, `sigma_y`, `big_m`, `horizon`, `epsilon`, to
            `systems.get`.

    Yields:
        `(name, delta, plan)` in the paper's table order (per benchmark, largest Delta first;
        with `chain` a benchmark's plans are all computed before its first is yielded).

    Example:
        >>> from sdlcs_jax import save_plan
        >>> for name, delta, plan in paper_plans():
        ...     save_plan(plan, f"verify/plans/{name}_miqpcc_d{delta:g}.json")
    """
    task_options = {k: options.pop(k) for k in _TASK_KEYS if k in options}
    for name in names or systems.names():
        deltas = systems.benchmark(name).paper_deltas
        if not chain:
            for delta in deltas:
                system, task = systems.get(name, delta, **task_options)
                plan = plan_miqpcc(system, task, time_limit=time_limit, **options)
                yield name, delta, raise_if_interrupted(plan, "paper_plans")
            continue
        plans: dict[float, Plan] = {}
        previous = None
        for delta in sorted(deltas):
            system, task = systems.get(name, delta, **task_options)
            start = previous if previous is not None else options.get("warm_start", True)
            kwargs = {**options, "warm_start": start}
            plan = plan_miqpcc(system, task, time_limit=time_limit, **kwargs)
            previous = plans[delta] = raise_if_interrupted(plan, "paper_plans")
        for delta in deltas:
            yield name, delta, plans[delta]


def make_paper_plan(
    system_name: str,
    method: Method,
    value: float | None,
    *,
    time_limit=None,
    contact: Contact = "paper",
) -> Plan:
    """Plan one entry of the paper's table (the nominal plan and the baselines at the task of
    the paper's largest Delta; the nominal plan does not depend on Delta). A solve interrupted
    (SIGINT) raises `KeyboardInterrupt`, so that the next entry's solve does not start."""
    options: dict[str, Any] = LCP_VARIANT_TASK.get(system_name, {}) if contact == "lcp" else {}
    if method == "miqpcc":
        system, task = systems.get(system_name, value, **options)
        plan = make_plan(system, task, "miqpcc", time_limit=time_limit, contact=contact)
        return raise_if_interrupted(plan, "make_paper_plan")
    if method == "nominal":
        system, task = systems.get(system_name, **options)
        plan = make_plan(system, task, "nominal", time_limit=time_limit, contact=contact)
        return raise_if_interrupted(plan, "make_paper_plan")
    system, task = systems.get(system_name)
    if method == "erm":
        return make_plan(system, task, "erm", beta=value)
    return make_plan(system, task, "ccc", delta_z=value)


def write_paper_plans(
    out_dir: str | Path,
    system_names: Iterable[str] | None = None,
    methods: Iterable[Method] = METHODS,
    *,
    contacts: Iterable[Contact] = CONTACT_FORMS,
    time_limit: float | None = 60.0,
    log=print,
) -> list[Path]:
    """Plan every benchmark at the paper's settings and write the plan files to `out_dir`.

    MIQPCC and nominal plans are made in each contact form of `contacts` ("paper": the
    paper's epsilon band; "lcp": y-bar = 0 in contact). MIQPCC plans are chained
    (`paper_plans`): the smallest Delta is solved first and warm-starts the
    next, reaching the same optima faster. The nominal plan is one per contact form (it is
    noise-free: Delta does not change it).
    """
    methods, contacts = tuple(methods), tuple(contacts)
    written = []

    def store(name, method, value, plan, seconds, contact="paper"):
        path = Path(out_dir) / plan_filename(name, method, value, contact)
        save_plan(plan, path)
        written.append(path)
        log(
            f"{path}: status={plan.status} objective={plan.objective:.6g} gap={plan.gap:.2g} "
            f"({seconds:.1f} s)"
        )

    for name in system_names or systems.names():
        for contact in contacts if "miqpcc" in methods else ():
            options: dict[str, Any] = LCP_VARIANT_TASK.get(name, {}) if contact == "lcp" else {}
            t = time.perf_counter()
            chain = list(paper_plans([name], time_limit=time_limit, contact=contact, **options))
            log(f"{name} miqpcc contact={contact}: {time.perf_counter() - t:.1f} s for the chain")
            for _, delta, plan in chain:
                store(name, "miqpcc", delta, plan, plan.solve_time, contact)
        others = [m for m in methods if m != "miqpcc"]
        for method, value, contact in paper_settings(name, others, contacts):
            t = time.perf_counter()
            plan = make_paper_plan(name, method, value, time_limit=time_limit, contact=contact)
            store(name, method, value, plan, time.perf_counter() - t, contact)
    return written
