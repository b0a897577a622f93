r"""The MIQP planners' fixed points, each a loop of `solve_miqp` calls.

`solve_along_modes` is the `sigma_x="modes"` fixed point: re-plan with the covariance along
the last plan's modes until the modes repeat. `solve_with_feedback` is `feedback="lqr"`: the
same fixed point with TV-LQR gains along the modes, the closed-loop covariance and back-offs
on the now random inputs.
"""

from __future__ import annotations

import numpy as np

from ..._covariance import propagate_covariance_along_modes
from ..._errors import PlanningError
from ..._lcs import SDLCS
from ..._plan import Plan
from ..._task import Task
from .._miqpcc import MIQPSettings
from ._solvers import raise_if_interrupted
from ._strategy import solve_miqp

__all__ = ["solve_along_modes", "solve_with_feedback"]


def solve_along_modes(system: SDLCS, task: Task, settings: MIQPSettings, iterations: int) -> Plan:
    """`sigma_x="modes"`: the paper's plan, then re-plans with the covariance along the last
    plan's modes (`propagate_covariance_along_modes`) until the modes repeat.

    Raises:
        PlanningError: the modes have not settled in `iterations` re-plans.
        KeyboardInterrupt: a solve was interrupted (SIGINT): no further solve starts.
    """
    what = "sigma_x='modes'"
    plans = [raise_if_interrupted(solve_miqp(system, task, settings, method="miqpcc"), what)]
    for iteration in range(1, iterations + 1):
        Sx, fallback = propagate_covariance_along_modes(
            system, task, plans[-1].z, return_fallback=True
        )
        plan = solve_miqp(system, task, settings, method="miqpcc", Sigma_x=Sx)
        plans.append(raise_if_interrupted(plan, what))
        if np.array_equal(plans[-1].z, plans[-2].z):
            times = [float(p.solve_time) for p in plans]
            record = {
                **plans[-1].settings,
                "sigma_x": "modes",
                "sigma_x_iterations": iteration,
                "sigma_x_paper_steps": fallback,
                "sigma_x_solve_times": times,
            }
            return plans[-1].replace(solve_time=sum(times), settings=record)
    changed = [int(np.count_nonzero(b.z != a.z)) for a, b in zip(plans, plans[1:], strict=False)]
    raise PlanningError(
        f"sigma_x='modes': the plan's contact modes did not settle in {iterations} "
        f"re-plans (modes changed per re-plan: {changed}); raise sigma_x_iterations or use "
        "sigma_x='paper'"
    )


def solve_with_feedback(
    system: SDLCS,
    task: Task,
    settings: MIQPSettings,
    iterations: int,
    *,
    Q=None,
    R=None,
    input_risk: float | None = None,
    forces: str = "lambda_u",
) -> Plan:
    r"""`feedback="lqr"`: plan the inputs and TV-LQR gains together (docs/feedback.md).

    Starting from the paper's plan, repeat: gains $K$ = `lqr_gains` along the last plan's
    modes (weights `Q`, `R`); the closed-loop covariance `closed_loop_covariance` replaces
    $\Sigma_x$ (state chance constraints and $\psi$); each input bound becomes the chance
    constraint $P(\bar u_{k,j} + (K_k\delta x_k)_j > u_{max,j}) \le r$ (and the same below),
    whose deterministic equivalent backs the bound off by $\Phi^{-1}(1 - r)\sqrt{\Sigma_{u_k,jj}}$;
    re-plan. It stops when the modes repeat (then the gains repeat too: they are a function
    of the modes), or after `iterations` re-plans; `settings["feedback_stopped"]` says which
    ("modes repeated" or "iteration limit"; at the limit a `UserWarning` too: the stored
    covariance is that of the previous modes). The gains stored are those of the final modes.

    `input_risk` (r) defaults to $\Delta / (2 N n_u)$: by the union bound, every input stays
    within its bounds (no saturation) with probability at least $1 - \Delta$ under the
    linearised model. Saturation is not a violation (the verifier clips and counts it).

    `forces` ("lambda_u", the paper's worst case, or "planned": the last plan's own
    $\bar\lambda_k$) is where the closed-loop covariance evaluates the parametric spread
    of $C\lambda$ and $F\lambda$ (`closed_loop_covariance(forces=...)`). Under "planned" the
    loop stops when the modes repeat, so the returned plan's back-offs were computed at the
    previous plan's forces, not its own (the forces are not part of the fixed point).

    A solve interrupted (SIGINT) raises `KeyboardInterrupt`: no further solve starts.
    """
    import warnings

    from scipy.stats import norm

    from ..._feedback import closed_loop_covariance, lqr_gains

    N, nu = task.horizon, system.nu
    risk = task.delta / (2 * N * nu) if input_risk is None else float(input_risk)
    if not 0 < risk < 0.5:
        raise ValueError(f"feedback_input_risk: expected a probability in (0, 0.5), got {risk!r}")
    multiplier = float(norm.isf(risk))
    what = "feedback='lqr'"
    plans = [raise_if_interrupted(solve_miqp(system, task, settings, method="miqpcc"), what)]
    stopped = "iteration limit"
    cl = None
    for _ in range(iterations):
        K = lqr_gains(system, task, z=plans[-1].z, Q=Q, R=R)
        lam = np.asarray(plans[-1].lam) if forces == "planned" else None
        cl = closed_loop_covariance(system, task, plans[-1].z, K, forces=lam)
        sd_u = np.sqrt(np.clip(np.diagonal(cl.Sigma_u, axis1=1, axis2=2), 0.0, None))
        plan = solve_miqp(
            system,
            task,
            settings,
            method="miqpcc",
            Sigma_x=cl.Sigma_x,
            input_backoff=multiplier * sd_u,
        )
        plans.append(raise_if_interrupted(plan, what))
        if np.array_equal(plans[-1].z, plans[-2].z):
            stopped = "modes repeated"
            break
    if cl is None:
        raise ValueError(f"feedback_iterations: expected a positive integer, got {iterations!r}")
    if stopped == "iteration limit":
        changed = [
            int(np.count_nonzero(b.z != a.z)) for a, b in zip(plans, plans[1:], strict=False)
        ]
        warnings.warn(
            f"feedback='lqr': the contact modes did not repeat in {iterations} re-plans "
            f"(modes changed per re-plan: {changed}); the plan's covariance is that of the "
            "previous modes; raise feedback_iterations",
            stacklevel=3,
        )
    final = plans[-1]
    K = lqr_gains(system, task, z=final.z, Q=Q, R=R)
    times = [float(p.solve_time) for p in plans]
    record = {
        **final.settings,
        "sigma_x": "closed loop",
        "feedback": "lqr",
        "feedback_iterations": len(plans) - 1,
        "feedback_stopped": stopped,
        "feedback_input_risk": risk,
        "feedback_Q": None if Q is None else np.asarray(Q, dtype=np.float64).tolist(),
        "feedback_R": None if R is None else np.asarray(R, dtype=np.float64).tolist(),
        "feedback_paper_steps": cl.paper_steps,
        "feedback_uncontrollable_steps": [list(s) for s in cl.uncontrollable],
        "feedback_solve_times": times,
    }
    if forces != "lambda_u":  # recorded where it is not the paper's (default plans unchanged)
        record["feedback_forces"] = forces
    return final.replace(K=K, solve_time=sum(times), settings=record)
