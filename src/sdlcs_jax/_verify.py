r"""`verify` and `check`: what an open-loop plan really does, by Monte Carlo.

A *sample* draws the uncertain physical parameters, $x_0 \sim N(\bar x_0, \Sigma_0)$ and the
noise $w_k \sim N(0, W)$, $v_k \sim N(0, V)$; then for $k = 0..N-1$ it solves the exact LCP at
the sampled matrices and state and steps the dynamics with the plan's $u_k$. A sample
*violates* when a counted state constraint fails at a step where it applies (`events="all"`:
every state and terminal constraint; `events="terminal"`: the terminal set alone, as the paper
judges its baselines) or when any of its LCPs fails (a failure is a violation, and reported).

A plan with feedback gains (`Plan.K`, see docs/feedback.md) is run as its policy: the input of
a sample is $\mathrm{clip}(\bar u_k + K_k(x_k - \bar x_k), u_{min}, u_{max})$, and the report
gives the rate at which the clip acted, per step and input (`Report.saturation`).
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
import time
from typing import Any

import jax
import numpy as np

from . import _rollout
from ._lcs import model_digest
from ._options import EVENTS, UNPROMISED_METHODS, check_choice
from ._plan import Plan
from ._probability import clopper_pearson, wilson
from ._progress import Progress as _Progress
from ._sequential import FAIL, INCONCLUSIVE, PASS, SequentialTest, look_schedule
from .contact import AbstractContactModel
from .contact import parse as parse_contact_model

#: The verdict of a report whose plan promises no Delta.
NO_DELTA = "NO_DELTA"


def planned_delta(plan: Plan) -> float | None:
    """The violation probability `plan` promises: its task's Delta, or None (see above)."""
    return None if plan.method in UNPROMISED_METHODS else plan.task.delta


#: Blocks of `_rollout.BLOCK` samples per device in one compiled call: 65,536 samples per call
#: on 2 devices. Memory does not grow with it (blocks are mapped one at a time); the sequential
#: check looks at the counts after every call. Measured on the 2-core machine, cartpole, with
#: one call in flight ahead: 2.0 / 2.27 / 2.37 M rollouts/s at 16 / 32 / 64 blocks.
DEFAULT_BLOCKS_PER_CALL = 32


@dataclasses.dataclass(eq=False)
class _CompiledRunner:
    """The spec, the chunk runner and the replay of one plan structure; `executable` once
    compiled."""

    spec: _rollout.RolloutSpec
    run: Any  # jitted (key, first_block, dyn, n_total) -> Counts
    blocks: int  # blocks per call, over all devices
    replay: Any  # jitted dyn -> (x (N+1, nx), violates): the noise-free rollout
    executable: Any = None
    replay_executable: Any = None


_COMPILED: dict[tuple, _CompiledRunner] = {}


@dataclasses.dataclass(frozen=True)
class Report:
    r"""The verifier's findings for one plan (all rates are fractions of `samples`).

    Modes: a channel counts as "in contact" at a step when its realised $y \le \epsilon$, the
    plan's own definition ($z_0$ keeps $\bar y \le \epsilon - \zeta\psi$, $z_1$ keeps
    $\bar y \ge \epsilon + \eta\psi$). Where an LCP has several solutions (a sticking
    friction cone: $\lambda_+ = \lambda_-$ is free), the realised $y$ of the slack channels
    depends on the solver's choice among equivalent solutions, so a disagreement on those
    channels can be one of representation, not of motion: read `mode_agreement_per_channel`,
    or `mode_agreement_acting`, which leaves out every channel whose force does not enter the
    dynamics (a zero column of C: the slack, whose mode a sticking LCP leaves free).
    """

    samples: int
    violations: int
    # samples violating a terminal-set constraint or failing an LCP, counted in the same pass:
    # the `violations` of events="terminal" (what the paper judges ERM and CCC plans by)
    terminal_violations: int
    probability: float
    ci: tuple[float, float]  # Clopper-Pearson, two-sided at `confidence`
    wilson: tuple[float, float]
    confidence: float
    events: str
    planned_delta: float | None  # None: the plan's method promises no Delta (NO_DELTA)
    per_constraint: dict[str, float]  # counted constraints: violated at any step it applies
    per_step: np.ndarray  # (N+1,) a counted constraint violated at step k
    per_constraint_step: np.ndarray  # (counted constraints, N+1), rows as `per_constraint`
    lcp_failures: int  # samples with at least one failed LCP (counted as violations)
    failed_solves: int  # failed LCPs in all
    mode_agreement: float  # samples whose realised modes equal the plan's z at every step
    mode_agreement_per_channel: dict[str, float]  # the same, one channel at a time
    multiple_solution_lcps: int | None  # LCPs with more than one solution (None: unknown)
    replay_max_dev: float  # noise-free replay vs planned x-bar, max abs over steps/states
    replay_dev: np.ndarray  # (nx,) per state
    replay_violates: bool  # does the noise-free replay itself violate a counted constraint?
    seed: int
    solver: str
    devices: int
    wall_s: float
    compile_s: float  # XLA compilation in this call (runner, replay); 0.0: compiled before
    rollouts_per_s: float
    trajectories: np.ndarray | None = None  # (keep, N+1, nx)
    bands: dict[float, tuple[np.ndarray, np.ndarray]] | None = None
    # (N, nu) fraction of samples whose policy input was clipped at the bounds; None for an
    # open-loop plan (its inputs lie within the bounds: nothing to clip)
    saturation: np.ndarray | None = None
    contact_model: str = "exact"  # the simulator's contact model (`sdlcs_jax.contact`)
    # as mode_agreement, jointly over the channels whose force acts on the state only
    mode_agreement_acting: float | None = None
    mode_channels_left_out: tuple[str, ...] = ()  # the slacks left out of it

    @property
    def verdict(self) -> str:
        """PASS if the interval lies below the planned Delta, FAIL if above, else INCONCLUSIVE.

        NO_DELTA for a plan whose method promises no violation probability (nominal, ERM,
        CCC): judge its estimate against your own bound, e.g. with `check(plan, delta=...)`.
        """
        if self.planned_delta is None:
            return NO_DELTA
        if self.ci[1] <= self.planned_delta:
            return PASS
        if self.ci[0] > self.planned_delta:
            return FAIL
        return INCONCLUSIVE

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible summary (no trajectories)."""
        return {
            "samples": self.samples,
            "violations": self.violations,
            "violation_probability": self.probability,
            "ci": list(self.ci),
            "wilson": list(self.wilson),
            "confidence": self.confidence,
            "events": self.events,
            "delta": self.planned_delta,
            "verdict": self.verdict,
            "per_constraint": dict(self.per_constraint),
            "per_step": self.per_step.tolist(),
            "lcp_failures": self.lcp_failures,
            "failed_solves": self.failed_solves,
            "mode_agreement": self.mode_agreement,
            "mode_agreement_per_channel": dict(self.mode_agreement_per_channel),
            "mode_agreement_acting": self.mode_agreement_acting,
            "mode_channels_left_out": list(self.mode_channels_left_out),
            "multiple_solution_lcps": self.multiple_solution_lcps,
            "nominal_replay_max_dev": self.replay_max_dev,
            "nominal_replay_dev": self.replay_dev.tolist(),
            "nominal_replay_violates": self.replay_violates,
            "seed": self.seed,
            "solver": self.solver,
            "devices": self.devices,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "rollouts_per_s": self.rollouts_per_s,
            # a feedback plan only: an open-loop plan's summary is as it always was
            **({} if self.saturation is None else {"saturation": self.saturation.tolist()}),
            # a non-exact contact model only: an exact-model summary is as it always was
            **({} if self.contact_model == "exact" else {"contact_model": self.contact_model}),
        }


@dataclasses.dataclass(frozen=True)
class CheckResult:
    r"""Outcome of the sequential test of $P(\text{violation}) \le \Delta$.

    `ci` is the confidence sequence's interval at the stopping time (`SequentialTest.interval`):
    each end is a one-sided bound at `confidence`, valid although the test stopped when it had
    decided; `probability` is k/n at that time, which the stopping biases away from `delta`.
    """

    verdict: str  # PASS, FAIL or INCONCLUSIVE (budget spent without a decision)
    delta: float
    confidence: float
    samples: int
    violations: int
    probability: float
    ci: tuple[float, float]
    looks: int  # looks taken, at the sample counts of `look_schedule(budget)`
    log_evidence: float
    threshold: float
    budget: int
    seed: int
    events: str
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["ci"] = list(self.ci)
        return out


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def sample_key(plan: Plan, seed: int):
    """The random key of `plan`'s samples: the seed folded with a digest of the plan's content.

    Two plans never share random numbers by accident (their errors are independent), and a plan
    gets the same numbers for the same seed wherever it is verified (in any process: the digest
    is of values, never of object identities). It covers what the samples depend on: the
    system's name, parameters, their spread and nominal matrices, the noise, the task's start,
    constraints and horizon, the inputs and the planned modes.
    """
    s, t = plan.system, plan.task
    G, b, _, active = t.constraint_arrays()
    nominal = s.nominal.as_dict()
    digest = _digest(
        np.frombuffer(repr((s.name, s.param_items, s.std_items)).encode(), dtype=np.uint8),
        *(nominal[f] for f in sorted(nominal)),
        s.W,
        s.V,
        t.x0,
        t.Sigma0,
        G,
        b,
        active,
        np.float64(t.epsilon),
        plan.u,
        plan.z,
        # a feedback policy's gains and reference (absent for an open-loop plan, whose key is
        # as it always was)
        *((plan.K, plan.x) if plan.has_feedback else ()),
    )
    return jax.random.fold_in(jax.random.key(int(seed)), int(digest[:8], 16))


def _structure_key(plan: Plan, events: str, solver, count: bool, contact=None) -> tuple:
    s, t = plan.system, plan.task
    G, _, _, active = t.constraint_arrays()
    return (
        model_digest(s),  # by value: equal models loaded from two files share one compile
        s.param_items,
        s.std_items,
        _digest(s.W, s.V, t.Sigma0, G, active),
        t.horizon,
        t.epsilon,
        events,
        repr(solver),
        count,
        plan.has_feedback,  # the policy's rollout is another compilation
        repr(contact),
    )


def compiled_runner(
    plan: Plan,
    events: str,
    solver,
    count: bool,
    blocks_per_device: int,
    contact: AbstractContactModel | None = None,
) -> _CompiledRunner:
    """Spec, replay and chunk runner for this plan's structure (cached across plans)."""
    key = _structure_key(plan, events, solver, count, contact) + (blocks_per_device,)
    if key not in _COMPILED:
        spec = _rollout.make_spec(
            plan.system, plan.task, events, solver, count=count, contact=contact
        )
        run, blocks = _rollout.chunk_counter(spec, blocks_per_device)
        _COMPILED[key] = _CompiledRunner(spec, run, blocks, _rollout.replayer(spec))
    return _COMPILED[key]


def _validate(samples, confidence, events):
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    if not (0 < confidence < 1):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    check_choice("events", events, EVENTS)


def _blocks_per_device(chunk_size: int | None) -> int:
    if chunk_size is None:
        return DEFAULT_BLOCKS_PER_CALL
    if chunk_size < 1:
        raise ValueError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
    per_device = chunk_size / (_rollout.BLOCK * len(jax.devices()))
    return max(1, math.ceil(per_device))


class _Runner:
    """Streams chunks of samples for one plan and accumulates the counts (exact integers).

    `stops` are the sample counts at which the caller reads the counts (the looks of the
    sequential check; for `verify`, the sample count alone): no chunk runs past a stop, so the
    counts at a stop are those of exactly its first samples, whatever the chunk size or the
    device count. Dispatch is asynchronous: while the counts of one chunk are read back, the next
    `lookahead` chunks are already running. The counts are taken in chunk order, so the numbers
    do not depend on the lookahead; a stopped sequential check discards the chunks in flight.
    """

    def __init__(
        self,
        plan,
        seed,
        events,
        solver,
        chunk_size,
        stops,
        count=False,
        lookahead=1,
        contact=None,
        first_block=0,
    ):
        bpd = _blocks_per_device(chunk_size)
        self.entry = compiled_runner(plan, events, solver, count, bpd, contact)
        self.spec = self.entry.spec
        self.dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z, *_policy(plan))
        self.key = sample_key(plan, seed)
        self.stops = tuple(int(n) for n in stops)
        self.lookahead = lookahead
        self.next_block = int(first_block)  # `done` counts from here (a block range: _cluster)
        self.pending: collections.deque = collections.deque()
        self.counts: _rollout.Counts | None = None
        self.compile_s = 0.0
        self.sampling_s = 0.0  # wall time since the first compiled chunk started
        self._t_start: float | None = None

    def _next_stop(self) -> int | None:
        for n in self.stops:
            if self.next_block * _rollout.BLOCK < n:
                return n
        return None

    def _dispatch(self, stop: int) -> None:
        import jax.numpy as jnp

        args = (self.key, jnp.int64(self.next_block), self.dyn, jnp.int64(stop))
        if self.entry.executable is None:
            t = time.perf_counter()
            self.entry.executable = self.entry.run.lower(*args).compile()
            self.compile_s = time.perf_counter() - t
        if self._t_start is None:
            self._t_start = time.perf_counter()
        self.pending.append(self.entry.executable(*args))
        last = -(-stop // _rollout.BLOCK)  # the chunk counts no sample at or past `stop`
        self.next_block = min(self.next_block + self.entry.blocks, last)

    def run_chunk(self) -> None:
        """Add the next chunk's counts."""
        while len(self.pending) <= self.lookahead and (stop := self._next_stop()) is not None:
            self._dispatch(stop)
        out = jax.tree.map(lambda v: np.asarray(v, dtype=np.int64), self.pending.popleft())
        if self._t_start is None:  # set by the first `_dispatch`
            raise AssertionError("_Runner.run_chunk: counts without a dispatched chunk")
        self.sampling_s = time.perf_counter() - self._t_start
        self.counts = out if self.counts is None else self.counts.plus(out)

    @property
    def done(self) -> int:
        return int(self.counts.valid) if self.counts is not None else 0


def _policy(plan: Plan) -> tuple:
    """`(K, xbar)` of a feedback plan for `plan_arrays`; `()` for an open-loop plan."""
    return (plan.K, plan.x) if plan.has_feedback else ()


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
        _runner: internal (`sdlcs_jax._cluster`): a `_Runner` subclass whose chunks are
            counted elsewhere, e.g. on a Dask cluster.

    Returns:
        A `Report` (its `contact_model` names the model).
    """
    _validate(samples, confidence, events)
    contact = parse_contact_model(contact_model)
    contact.validate(plan.system.nc, "verify: contact_model")
    t0 = time.perf_counter()
    runner = (_runner or _Runner)(
        plan, seed, events, solver, chunk_size, (samples,), count_solutions, contact=contact
    )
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
        solver=type(spec.solver).__name__,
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
    )


def _replay(runner: _Runner) -> tuple[bool, np.ndarray]:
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
) -> dict:
    """The first `samples` Monte Carlo trajectories of `verify(plan, seed=seed)` (under
    `contact_model`, as for `verify`; `y` is the physical gap).

    Returns:
        dict with `x` (S, N+1, nx), `lam` (S, N, nc), `y` (S, N, nc), `violated` (S,) for
        `events="all"`.
    """
    _validate(samples, 0.5, "all")
    contact = parse_contact_model(contact_model)
    contact.validate(plan.system.nc, "trajectories: contact_model")
    runner = _Runner(plan, seed, "all", solver, None, (samples,), contact=contact)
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
        seed, events, chunk_size, solver, progress, _runner: as for `verify` (the same seed
            gives the same samples as `verify`: a check's samples are the first of verify's).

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
    _validate(max_samples, confidence, events)
    test = SequentialTest(delta, confidence)
    looks = look_schedule(int(max_samples))
    t0 = time.perf_counter()
    runner = (_runner or _Runner)(plan, seed, events, solver, chunk_size, looks, count=False)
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
