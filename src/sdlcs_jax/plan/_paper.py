"""Every benchmark at every Delta of the paper's tables: the plans the verifier checks."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from .. import systems
from .._plan import Plan
from ._miqpcc import plan_miqpcc

__all__ = ["paper_plans"]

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
                yield name, delta, plan_miqpcc(system, task, time_limit=time_limit, **options)
            continue
        plans: dict[float, Plan] = {}
        previous = None
        for delta in sorted(deltas):
            system, task = systems.get(name, delta, **task_options)
            start = previous if previous is not None else options.get("warm_start", True)
            kwargs = {**options, "warm_start": start}
            previous = plans[delta] = plan_miqpcc(system, task, time_limit=time_limit, **kwargs)
        for delta in deltas:
            yield name, delta, plans[delta]
