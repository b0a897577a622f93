r"""`verify` and `check`: what an open-loop plan really does, by Monte Carlo.

A *sample* draws the uncertain physical parameters, $x_0 \sim N(\bar x_0, \Sigma_0)$ and the
noise $w_k \sim N(0, W)$, $v_k \sim N(0, V)$; then for $k = 0..N-1$ it solves the exact LCP at
the sampled matrices and state and steps the dynamics with the plan's $u_k$. A sample
*violates* when a counted state constraint fails at a step where it applies (`events="all"`:
every state and terminal constraint; `events="terminal"`: the terminal set alone, as the paper
judges its baselines) or when any of its LCPs fails (a failure is a violation, and reported).

A plan with feedback gains (`Plan.K`, see docs/feedback.md) is run as its policy: the input of
a sample is $\mathrm{clip}(\bar u_k + K_k(x_k - \bar x_k), u_{min}, u_{max})$, and the report
gives the rate at which the clip acted, per step and input (`Report.saturation`). A NaN input
(a sample whose state went NaN) is no saturation: the sample's LCP gets a NaN q and fails
(`Report.lcp_failures`, a violation).
"""

from __future__ import annotations

import time

import jax
import numpy as np

from . import _rollout
from ._options import EVENTS, RNGS, Rng, check_choice
from ._plan import Plan
from ._probability import clopper_pearson, wilson
from ._progress import Progress as _Progress
from ._results import NO_DELTA, CheckResult, Report, planned_delta
from ._runner import Runner, sample_key
from ._sequential import FAIL, INCONCLUSIVE, PASS, SequentialTest, look_schedule
from .contact import AbstractContactModel
from .contact import parse as parse_contact_model

__all__ = [
    "NO_DELTA",
    "CheckResult",
    "Report",
    "check",
    "planned_delta",
    "sample_key",
    "trajectories",
    "verify",
]


def validate_arguments(samples, confidence, events) -> None:
    """The checks of `verify`'s, `check`'s and `verify_many`'s common arguments (ValueError
    naming the argument and the expected form)."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    if not (0 < confidence < 1):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    check_choice("events", events, EVENTS)


def verify(
    plan: Plan,
    samples: int = 100_000,
    seed: int = 0,
    *,
    confidence: float = 0.95,
    events: str = "all",
    chunk_size: int | None = None,
    solver=None,
    count_solutions: bool = False,
    keep: int = 0,
    band_levels: tuple[float, ...] = (0.99, 0.999),
    progress: bool | None = None,
    contact_model: str | AbstractContactModel | None = None,
    rng: Rng = "threefry",
    _runner=None,
) -> Report:
    r"""Estimate the probability that `plan` violates its task when the real system runs it.

    Arguments:
        plan: the plan (its system and task say everything about the uncertainty).
        samples: number of Monte Carlo rollouts.
        seed: the same seed gives the same numbers, whatever `chunk_size` or device count.
        confidence: level of the two-sided intervals.
        events: "all" (every state and terminal constraint) or "terminal" (terminal set).
        chunk_size: samples per compiled call (rounded up to whole blocks); memory is
            O(chunk_size) however many samples are asked for.
        solver: an `sdlcs_jax.lcp` solver; default `lcp.Auto` for the system's F.
        count_solutions: count the LCPs with more than one solution (forces enumeration:
            about 6x slower on the dual manipulators, whose sticking friction LCPs all have a
            continuum of equivalent solutions). Off (default): `multiple_solution_lcps` is
            None unless the solver proves uniqueness (Diagonal: 0).
        keep: keep the first `keep` sampled trajectories (and quantile bands over them).
        band_levels: central probability mass of each band, e.g. 0.99 -> 0.5 % .. 99.5 %.
        progress: show a progress bar (default: when stderr is a terminal).
        contact_model: how the simulated system resolves contact: "exact" (default, the
            paper's exact LCP; the verdict CI checks), "margin:M" (contact within M of the
            surface) or "regularised:CFM" (F + CFM I), or a model object (`Exact`,
            `Margin`, `Regularised`). The samples are the same under every model (common
            random numbers); the noise-free replay uses the model too.
        rng: the random-number generator: "threefry" (default: JAX's threefry keys, one per
            block; every stored number), "splitmix64" (SplitMix64 counters, faster on the
            CPU, other numbers of the same distribution) or "threefry_fast" (threefry's bits,
            a faster inversion: the default's normals to a few ulp); docs/generators.md.
            Whichever, the numbers depend only on the seed and the sample, never on chunking
            or devices.
        _runner: internal (`sdlcs_jax._cluster`): a `Runner` subclass whose chunks are
            counted elsewhere, e.g. on a Dask cluster.

    Returns:
        A `Report` (its `contact_model` names the model).
    """
    validate_arguments(samples, confidence, events)
    check_choice("rng", rng, RNGS)
    contact = parse_contact_model(contact_model)
    contact.validate(plan.system.nc, "verify: contact_model")
    t0 = time.perf_counter()
    runner = (_runner or Runner)(
        plan, seed, events, solver, chunk_size, (samples,), count_solutions, contact=contact,
        rng=rng,
    )  # fmt: skip
    spec = runner.spec
    bar = _Progress(samples, f"verify {plan.system.name}", progress)
    while runner.done < samples:
        runner.run_chunk()
        bar.update(runner.done)
    bar.close()
    c = runner.counts
    if c is None:  # samples >= 1: at least one chunk ran
        raise AssertionError("verify: no chunk was counted")
    n, k = int(c.valid), int(c.violations)
    assert n == samples, (n, samples)
    # Throughput of the sampling itself: samples over the wall time from the start of the
    # first compiled chunk to the last chunk's counts (no compilation, no set-up, no replay;
    # blocks past the last sample are skipped).
    rate = n / max(runner.sampling_s, 1e-9)

    replay_violates, X = _replay(runner)
    dev = np.max(np.abs(X - np.asarray(plan.x)), axis=0)
    trajectories, bands = (None, None)
    if keep:
        trajectories = _collect(spec, runner, keep)
        bands = {
            lvl: (
                np.quantile(trajectories, (1 - lvl) / 2, axis=0),
                np.quantile(trajectories, 1 - (1 - lvl) / 2, axis=0),
            )
            for lvl in band_levels
        }
    multi = int(c.multi_solution)
    return Report(
        samples=n,
        violations=k,
        terminal_violations=int(c.terminal_violations),
        probability=k / n,
        ci=clopper_pearson(k, n, confidence),
        wilson=wilson(k, n, confidence),
        confidence=confidence,
        events=events,
        planned_delta=planned_delta(plan),
        per_constraint={
            name: float(v) / n
            for name, v, counted in zip(
                plan.task.constraint_names, c.per_constraint, spec.events, strict=True
            )
            if counted
        },
        per_step=np.asarray(c.per_step) / n,
        per_constraint_step=np.asarray(c.per_constraint_step).T[spec.events] / n,
        lcp_failures=int(c.lcp_failures),
        failed_solves=int(c.failed_solves),
        mode_agreement=float(c.mode_agree) / n,
        mode_agreement_per_channel={
            name: float(v) / n
            for name, v in zip(plan.system.contact_names, c.mode_agree_channel, strict=True)
        },
        multiple_solution_lcps=multi if spec.solver.counts_solutions else None,
        replay_max_dev=float(dev.max()),
        replay_dev=dev,
        replay_violates=replay_violates,
        seed=int(seed),
        solver=spec.solver.description,  # e.g. BlockTriangular(Diagonal, ..., Enumeration(baked))
        devices=len(jax.devices()),
        wall_s=time.perf_counter() - t0,
        compile_s=runner.compile_s,
        rollouts_per_s=float(rate),
        trajectories=trajectories,
        bands=bands,
        saturation=np.asarray(c.saturated) / n if plan.has_feedback else None,
        contact_model=contact.name,
        mode_agreement_acting=float(c.mode_agree_acting) / n,
        mode_channels_left_out=tuple(
            name for name, a in zip(plan.system.contact_names, spec.acting, strict=True) if not a
        ),
        rng=rng,
    )


def _replay(runner: Runner) -> tuple[bool, np.ndarray]:
    """The noise-free replay at the nominal parameters: the verifier's own rollout without
    noise (`_rollout.nominal_spec`). Whether it violates a counted constraint (or an LCP
    fails), and its states (N+1, nx)."""
    entry = runner.entry
    if entry.replay_executable is None:
        t = time.perf_counter()
        entry.replay_executable = entry.replay.lower(runner.dyn).compile()
        runner.compile_s += time.perf_counter() - t
    X, violates = entry.replay_executable(runner.dyn)
    return bool(violates), np.asarray(X)


def _collect(spec, runner, keep: int) -> np.ndarray:
    """The first `keep` sampled trajectories (the same draws as the counted samples)."""
    out: list[np.ndarray] = []
    block = 0
    while sum(x.shape[0] for x in out) < keep:
        _, rec = _rollout.record_block(spec, runner.key, block, runner.dyn)
        out.append(np.moveaxis(np.asarray(rec[0]), -1, 0))  # (S, N+1, nx)
        block += 1
    return np.concatenate(out)[:keep]


def trajectories(
    plan: Plan,
    samples: int = 1000,
    seed: int = 0,
    *,
    solver=None,
    contact_model: str | AbstractContactModel | None = None,
    rng: Rng = "threefry",
) -> dict:
    """The first `samples` Monte Carlo trajectories of `verify(plan, seed=seed)` (under
    `contact_model` and from the generator `rng`, as for `verify`; `y` is the physical gap).

    Returns:
        dict with `x` (S, N+1, nx), `lam` (S, N, nc), `y` (S, N, nc), `violated` (S,) for
        `events="all"`.
    """
    validate_arguments(samples, 0.5, "all")
    contact = parse_contact_model(contact_model)
    contact.validate(plan.system.nc, "trajectories: contact_model")
    runner = Runner(plan, seed, "all", solver, None, (samples,), contact=contact, rng=rng)
    parts: dict[str, list] = {"x": [], "lam": [], "y": [], "violated": []}
    block = 0
    while sum(p.shape[0] for p in parts["x"]) < samples:
        _, (X, lam, y, joint) = _rollout.record_block(runner.spec, runner.key, block, runner.dyn)
        parts["x"].append(np.moveaxis(np.asarray(X), -1, 0))
        parts["lam"].append(np.moveaxis(np.asarray(lam), -1, 0))
        parts["y"].append(np.moveaxis(np.asarray(y), -1, 0))
        parts["violated"].append(np.asarray(joint))
        block += 1
    return {k: np.concatenate(v)[:samples] for k, v in parts.items()}


def check(
    plan: Plan,
    delta: float | None = None,
    *,
    confidence: float = 0.95,
    max_samples: int = 1_000_000,
    seed: int = 0,
    events: str = "all",
    chunk_size: int | None = None,
    solver=None,
    progress: bool | None = None,
    _runner=None,
    rng: Rng = "threefry",
) -> CheckResult:
    r"""Sequentially test $P(\text{violation}) \le \Delta$; stop as soon as it is decided.

    The test (`sdlcs_jax.SequentialTest`, whose docstring proves the guarantee) is a pair of
    one-sided beta-mixture confidence sequences, consulted at the sample counts of
    `look_schedule(max_samples)`: about 19 % apart, then `max_samples`. PASS when the upper
    bound falls below `delta`, FAIL when the lower bound rises above it. Guarantee: whatever
    the true probability, a PASS or FAIL verdict is wrong with probability at most
    `1 - confidence`, at any budget. The samples, the counts and the verdict depend only on the
    plan, the seed and these settings, never on the device count or the chunk size. If
    `max_samples` are spent first, the verdict is INCONCLUSIVE (the truth is close to `delta`):
    re-running with the same seed and a larger budget continues the same test (valid);
    re-running with new seeds until a PASS appears voids the guarantee.

    Arguments:
        plan: the plan to test.
        delta: the bound to test against (default: the plan's own Delta; required for the
            methods in `UNPROMISED_METHODS`).
        confidence: 1 - the error probability of a decision.
        max_samples: the sample budget.
        seed, events, chunk_size, solver, progress, _runner, rng: as for `verify` (the same
            seed and rng give the same samples as `verify`: a check's samples are the first
            of verify's).

    Returns:
        A `CheckResult` with the verdict, the interval at the stopping time, the looks taken
        and the samples used.
    """
    if delta is None:
        delta = planned_delta(plan)
        if delta is None:
            raise ValueError(
                f"delta: a {plan.method!r} plan promises no violation probability; "
                "pass the bound to test, e.g. delta=0.1"
            )
    if isinstance(delta, bool) or not isinstance(delta, (int, float, np.floating)):
        raise ValueError(f"delta: expected a probability in (0, 1), got {delta!r}")
    delta = float(delta)
    if not (0 < delta < 1):
        raise ValueError(f"delta: expected a probability in (0, 1), got {delta!r}")
    validate_arguments(max_samples, confidence, events)
    check_choice("rng", rng, RNGS)
    test = SequentialTest(delta, confidence)
    looks = look_schedule(int(max_samples))
    t0 = time.perf_counter()
    runner = (_runner or Runner)(
        plan, seed, events, solver, chunk_size, looks, count=False, rng=rng
    )
    bar = _Progress(max_samples, f"check {plan.system.name}", progress)
    decision, taken = None, 0
    while taken < len(looks):
        runner.run_chunk()
        bar.update(runner.done)
        if runner.done != looks[taken]:
            continue
        taken += 1
        if runner.counts is None:  # a chunk has just run
            raise AssertionError("check: no chunk was counted")
        decision = test.decide(int(runner.counts.violations), runner.done)
        if decision.verdict != INCONCLUSIVE:
            break
    bar.close()
    if decision is None or runner.counts is None:  # looks is never empty
        raise AssertionError("check: no look was taken")
    n, k = runner.done, int(runner.counts.violations)
    return CheckResult(
        verdict=decision.verdict,
        delta=delta,
        confidence=confidence,
        samples=n,
        violations=k,
        probability=k / n,
        ci=test.interval(k, n),
        looks=taken,
        log_evidence=decision.log_evidence,
        threshold=decision.threshold,
        budget=int(max_samples),
        seed=int(seed),
        events=events,
        wall_s=time.perf_counter() - t0,
        rng=rng,
    )


__all__ = [
    "Report",
    "CheckResult",
    "verify",
    "check",
    "trajectories",
    "planned_delta",
    "sample_key",
    "PASS",
    "FAIL",
    "NO_DELTA",
]
