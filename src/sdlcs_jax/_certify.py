r"""`certify`: the cheapest MIQPCC plan found whose violation probability on the exact-LCP
system is at most $\Delta$, with a certificate from samples never used to make it.

**The loop (calibration).** Start from the paper's plan (uniform Boole split, Gaussian
back-offs). Each iteration $j$ draws `calibration_samples` exact-LCP rollouts of the current
plan with the calibration seed $s_c + j$ (`trajectories`), reads the empirical margins
$d_{l,k} = a_l^\top(x_k - \bar x_k)$ of every (row, step) and the joint violation frequency
$\hat P_j$, and re-plans with **empirical-quantile back-offs**: the planned mean keeps
$a_l^\top\bar x_k \le b_l - q_{1 - \sigma r_{l,k}}(d_{l,k})$, the $(1 - \sigma r_{l,k})$
sample quantile of the margins in place of the Gaussian $\Phi^{-1}(1 - r_{l,k})\kappa_{l,k}$.
This absorbs whatever the planner's covariance gets wrong (the contact forces' response, the
plan / exact-LCP mismatch of the paper's contact form). $r_{l,k}$ is the uniform split; the
**global scale** $\sigma$ on it is found by bisection on the measured $\hat P_j$: a plan is
*accepted* when $\hat P_j$ is below the level at which the certificate is expected to pass,

$$\hat P_j + 1.96\sqrt{\Delta(1-\Delta)}\,(n_{cal}^{-1/2} + n_{cert}^{-1/2}) \le \Delta,$$

The next $\sigma$ is the one at which the current calibration samples predict
$\hat P$ = the acceptance level (each row keeping its slack beyond its back-off,
`predicted_scale`); once the bracket of measured scales is closed (accepted below, rejected
above), an interpolation of $\log\hat P$ against $\log\sigma$ between its ends; a
proportional step (level / $\hat P_j$) where the prediction leaves an open bracket. The loop
stops when an accepted plan's $\hat P_j$ is within 10 % of the acceptance level or the
bracket is narrower than a factor `scale_tolerance` ("converged"), when a re-plan repeats the
last modes at the same scale ("repeat"), or after `iterations` planner runs
("iteration_limit"). The cheapest accepted plan is kept (the uniform plan is a candidate
too: its own calibration is iteration 0).

**The re-plan** (`_calibration.Replanner`). The candidates are the mode sequences of the
cheapest accepted plan so far, of the current plan and of `starts`; each one's convex QP
under the new back-offs is solved (a sequence the back-offs make infeasible drops out).
`replan="modes"` (default) keeps the cheapest: a deterministic re-plan of a fraction of a
second whose cost falls as the back-offs shrink, so the scale search sees a monotone
problem. `replan="miqp"` starts a time-limited MIQP from it (from `first_point` where no
candidate is feasible, as it also does under "modes").

**Feedback** (`feedback="lqr"`). Every plan of the loop is a policy: TV-LQR gains along its
own modes (`lqr_gains`), re-derived at each re-plan. The calibration samples are the
closed-loop rollouts the verifier makes of that policy, so the empirical back-offs are the
closed loop's (the mode-linearised closed-loop covariance is not used); the input bounds are
moved in by the sample quantile of $|K_k\delta x_k|$ at the risk $\sigma\Delta/(2Nn_u)$.

**The certificate.** The kept plan is verified once on `certificate_samples` fresh rollouts
with the certificate seed (disjoint from every calibration seed; checked), by Clopper-Pearson
at `confidence` or by the sequential check (`Certificate`, whose docstring states the
theorem). A plan whose certificate does not PASS is returned uncertified (`plan.certificate`
None); the failed certificate is reported in `CertifyResult.certificate`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._allocation import RiskAllocation
from ._calibration import (
    SCALE_BRACKET,
    Replanner,
    backoffs_of,
    input_backoffs,
    margins,
    predicted_scale,
    quantile_backoffs,
    slack,
)
from ._calibration import calibration_samples as calibration_samples_of
from ._certificate import CERTIFICATE_METHODS, CertificateMethod
from ._certificate_run import issue_certificate
from ._certificate_run import recheck as recheck
from ._certify_result import CertifyResult as CertifyResult
from ._certify_result import Iteration as Iteration
from ._errors import InfeasibleError, NoIncumbentError
from ._lcs import SDLCS
from ._options import (
    CONTACT_FORMS,
    FEEDBACK_MODES,
    FIRST_POINTS,
    REPLANS,
    Contact,
    Feedback,
    FirstPoint,
    Replan,
    check_choice,
)
from ._plan import Plan
from ._task import Task

__all__ = ["CertifyResult", "Iteration", "certify", "margins", "recheck"]


def _accept_level(delta: float, n_cal: int, n_cert: int) -> float:
    spread = 1.96 * math.sqrt(delta * (1 - delta))
    return delta - spread * (n_cal**-0.5 + n_cert**-0.5)


def certify(
    system: SDLCS,
    task: Task,
    *,
    contact: Contact = "lcp",
    time_limit: float | None = 20.0,
    calibration_samples: int = 50_000,
    calibration_seed: int = 1,
    certificate_samples: int = 100_000,
    certificate_seed: int = 1_000_003,
    confidence: float = 0.95,
    method: CertificateMethod = "clopper_pearson",
    iterations: int = 6,
    scale_tolerance: float = 1.05,
    first_point: FirstPoint = "solver",
    replan: Replan = "modes",
    feedback: Feedback = "none",
    feedback_Q=None,
    feedback_R=None,
    starts: Sequence[Plan] = (),
    uniform: Plan | None = None,
    **planner_options: Any,
) -> CertifyResult:
    r"""Plan, calibrate on samples and certify on fresh ones (see the module docstring).

    Arguments:
        system, task: the problem (`task.delta` is the bound certified).
        contact: the MIQPCC's contact form ("lcp", default, or "paper").
        time_limit: solver seconds per planner run.
        calibration_samples: rollouts per calibration.
        calibration_seed: the first calibration seed; iteration j uses `calibration_seed + j`.
        certificate_samples: rollouts of the certificate (the sequential check's budget).
        certificate_seed: the certificate's seed; must not be a calibration seed.
        confidence: the certificate's level.
        method: "clopper_pearson" or "sequential".
        iterations: the most planner runs after the uniform plan.
        scale_tolerance: the bisection stops when the bracket on the scale is narrower.
        first_point: the MIQP's first incumbent where it has no start ("solver" or "erm",
            `MIQPSettings.first_point`): the uniform plan, and a re-plan none of whose
            candidate mode sequences is feasible.
        replan: "modes" (default: the convex QP of the cheapest candidate mode sequence
            that the new back-offs leave feasible; an MIQP only where none is) or "miqp" (a
            time-limited MIQP warm-started from that sequence's point). The candidates are
            the cheapest accepted plan so far, the current plan and `starts`.
        feedback: "none" (open-loop plans) or "lqr": every plan carries TV-LQR gains along
            its own modes (`lqr_gains` with `feedback_Q`, `feedback_R`), re-derived at each
            re-plan; the calibration samples are then the policy's closed-loop rollouts
            (as the verifier simulates it), their margins give the back-offs, and the
            input bounds are backed off by the sample quantile of $|K\delta x|$ at the
            risk $\Delta / (2 N n_u)$.
        starts: further plans (e.g. a neighbouring Delta's certified plan) whose modes are
            re-plan candidates.
        uniform: the paper's plan of this very problem where it is already made (e.g. by an
            open-loop `certify` run; its gains are replaced under `feedback="lqr"`); it is
            checked against `task` and `contact` and not planned again.
        planner_options: further `MIQPSettings` fields (e.g. `mip_gap`); `warm_start`
            applies to the uniform plan (`True`, `False` or a `Plan` to start from).

    Determinism: the same seeds give the same plan where every solve is deterministic.
    SCIP and the mode-fixed QPs are; a stage cut by a clock is not: the uniform plan's
    default warm start (a first solve of `warm_start_time` seconds), the "erm" local search's
    budget and any solve that reaches `time_limit`. The calibration samples follow the plan's
    content (`sample_key`), so a plan that differs in its last digits draws other samples.
    For a reproducible loop pass `warm_start=False` on problems solved to optimality within
    the limit (or `replan="modes"` with a reproducible uniform plan).

    Returns:
        A `CertifyResult`; `result.plan.certificate` is set only when it PASSes.
    """
    check_choice("contact", contact, CONTACT_FORMS)
    check_choice("method", method, CERTIFICATE_METHODS)
    check_choice("first_point", first_point, FIRST_POINTS)
    check_choice("replan", replan, REPLANS)
    check_choice("feedback", feedback, FEEDBACK_MODES)
    if planner_options.get("race") is not None:
        raise ValueError(
            "race: certify's re-plans start from a Plan (warm_start), which a race does not "
            "take; drop race (each MIQP runs in this process)"
        )
    for name, v in (
        ("calibration_samples", calibration_samples),
        ("certificate_samples", certificate_samples),
        ("iterations", iterations),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: expected a positive integer, got {v!r}")
    if not scale_tolerance > 1:
        raise ValueError(f"scale_tolerance: expected a number > 1, got {scale_tolerance!r}")
    seeds = [calibration_seed + j for j in range(iterations + 1)]
    if certificate_seed in seeds:
        raise ValueError(
            f"certificate_seed: {certificate_seed} is one of the calibration seeds "
            f"{seeds[0]}..{seeds[-1]}: the certificate needs samples never used in selection"
        )
    t0 = time.perf_counter()
    planner = Replanner(
        system,
        task,
        contact=contact,
        replan=replan,
        feedback=feedback,
        feedback_Q=feedback_Q,
        feedback_R=feedback_R,
        settings={"time_limit": time_limit, "first_point": first_point, **planner_options},
    )
    uniform_alloc = RiskAllocation.uniform(task, system.nc)
    _, _, _, active = task.constraint_arrays()
    level = _accept_level(task.delta, calibration_samples, certificate_samples)
    finite_u = np.isfinite(np.asarray(task.u_min)) | np.isfinite(np.asarray(task.u_max))
    input_risk = task.delta / (2 * task.horizon * system.nu)

    t = time.perf_counter()
    try:
        uniform = planner.uniform(uniform)
    except (InfeasibleError, NoIncumbentError) as exc:
        raise InfeasibleError(f"certify: the uniform (paper's) MIQPCC has no plan: {exc}") from exc
    seconds, how = time.perf_counter() - t, "uniform"
    history: list[Iteration] = []
    plan: Plan = uniform
    lo, hi = 0.0, math.inf
    measured: dict[float, float] = {}  # scale -> calibrated P of its plan
    made: dict[float, np.ndarray] = {}  # scale -> the back-offs its plan was made with

    def width() -> float:
        """How far apart the back-offs of the bracket's ends are (relative; 0 if unknown)."""
        if lo not in made or hi not in made:
            return 0.0
        a, b = made[lo][active], made[hi][active]
        return float(np.max(np.abs(b - a)) / max(float(np.max(np.abs(a))), 1e-300))

    best: Plan | None = None
    best_p = math.inf
    fallback, fallback_p = uniform, math.inf
    stop = "iteration_limit"
    used_seeds: list[int] = []
    prev_z: np.ndarray | None = None
    status, current_scale = "planned", None  # the uniform plan has Gaussian back-offs
    predicted: float | None = None
    capped = False  # a prediction at the bracket's top: no scale makes the samples bind
    for j in range(iterations + 1):
        seed = seeds[j]
        used_seeds.append(seed)
        d, violated, du = calibration_samples_of(plan, calibration_samples, seed)
        p_cal = float(np.mean(violated))
        ok = p_cal <= level
        changed = None if prev_z is None else int(np.count_nonzero(np.asarray(plan.z) != prev_z))
        history.append(
            Iteration(
                scale=-1.0 if current_scale is None else current_scale,
                seed=seed,
                objective=plan.objective,
                probability=p_cal,
                accepted=ok,
                modes_changed=changed,
                status=status,
                seconds=seconds,
                how=how,
                predicted_scale=predicted,
            )
        )
        if ok and plan.objective < (best.objective if best is not None else math.inf):
            best, best_p = plan, p_cal
        if p_cal < fallback_p:
            fallback, fallback_p = plan, p_cal
        if current_scale is not None:
            measured[current_scale] = p_cal
            made[current_scale] = backoffs_of(plan)
            if ok:
                lo = max(lo, current_scale)
            else:
                hi = min(hi, current_scale)
        if j == iterations:
            break
        narrow = lo > 0 and hi < math.inf and hi / lo <= scale_tolerance
        if (narrow and width() <= scale_tolerance - 1) or (
            ok and current_scale is not None and p_cal >= 0.9 * level
        ):
            stop = "converged"
            break
        # the next scale: the calibration's prediction where it lies inside the bracket of
        # measured scales; else a proportional step from the measured one
        frac: float | None = None
        new = predicted = predicted_scale(plan, d, uniform_alloc.state, level)
        capped = capped or predicted >= SCALE_BRACKET[1]
        if history[-1].objective is None or (len(history) > 1 and history[-2].objective is None):
            new = 2.0 * lo if hi == math.inf else math.sqrt(lo * hi)  # after a re-plan failed
        elif lo in measured and hi in measured and 0 < measured[lo] < measured[hi]:
            # a closed bracket: interpolate log P between its ends (regula falsi), aiming a
            # little below the level, kept off the ends; the back-offs are interpolated
            # between those the two ends were made with (below)
            frac = math.log(0.97 * level / measured[lo]) / math.log(measured[hi] / measured[lo])
            frac = min(max(frac, 0.1), 0.9)
            new = lo * (hi / lo) ** frac
        elif not lo < new < hi:
            step = level / max(p_cal, 0.25 / calibration_samples)
            base = 1.0 if current_scale is None else current_scale
            new = base * (min(step, 4.0) if ok else 0.97 * step)
            if not lo < new < hi:
                new = (
                    math.sqrt(lo * hi)
                    if lo > 0 and hi < math.inf
                    else (2.0 * lo if hi == math.inf else hi / 2.0)
                )
        levels = np.minimum(new * uniform_alloc.state, 0.5)
        if frac is not None and lo in made and hi in made:
            # the segment between the bracket's back-offs: where the samples' distribution
            # moves with the plan (the paper form's biased mean), the quantiles of the current
            # plan's samples would jump between two regimes; the segment is monotone
            backoffs = made[lo] + frac * (made[hi] - made[lo])
        else:
            backoffs = np.where(active, quantile_backoffs(d, levels, active), 0.0)
        ib = None
        if du is not None and np.any(finite_u):
            ib = input_backoffs(du, min(new * input_risk, 0.5), finite_u)
        candidates = [c for c in (best, plan, *starts) if c is not None]
        t = time.perf_counter()
        candidate, how = planner.plan(uniform_alloc.with_backoffs(backoffs), candidates, ib)
        seconds = time.perf_counter() - t
        prev_z = np.asarray(plan.z)
        if candidate is None:
            # no plan: these back-offs are too strict, the scale must grow
            lo = max(lo, new)
            history.append(
                Iteration(new, seed, None, None, False, None, how, seconds, how, predicted)
            )
            status, seconds, how = "recalibrated", 0.0, "same plan"
            continue
        if (
            current_scale is not None
            and math.isclose(new, current_scale, rel_tol=1e-12)
            and np.array_equal(backoffs, backoffs_of(plan))
            and np.array_equal(np.asarray(candidate.z), prev_z)
        ):
            stop = "repeat"
            break
        plan, current_scale, status = candidate, new, "planned"
    chosen = best if best is not None else fallback
    cert = issue_certificate(
        chosen,
        method,
        certificate_samples,
        certificate_seed,
        confidence,
        used_seeds,
        calibration_samples,
        len(history),
        stop,
    )
    record = {
        **chosen.settings,
        "certify": {
            "contact": contact,
            "replan": replan,
            "first_point": first_point,
            "feedback": feedback,
            "accept_level": level,
            "chosen_probability": best_p if best is not None else fallback_p,
            "binding_rows": int(np.count_nonzero(slack(chosen) <= 1e-9)),
            "scale_capped": bool(capped),
            "history": [h.record() for h in history],
        },
    }
    chosen = chosen.replace(settings=record, certificate=cert if cert.certified else None)
    return CertifyResult(
        plan=chosen,
        certificate=cert,
        uniform=uniform,
        history=tuple(history),
        stop_reason=stop,
        wall_s=time.perf_counter() - t0,
    )
