"""The verifier's runner: a plan's random key (`sample_key`), the compile cache by plan
structure (`compiled_runner`, `COMPILED`), and `Runner`, which streams chunks of samples and
accumulates exact counts up to fixed stops."""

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
from ._options import RNGS, check_choice
from ._plan import Plan
from .contact import AbstractContactModel

#: Blocks of `_rollout.BLOCK` samples per device in one compiled call: 65,536 samples per call
#: on 2 devices. Memory does not grow with it (blocks are mapped one at a time); the sequential
#: check looks at the counts after every call. Measured on the 2-core machine, cartpole, with
#: one call in flight ahead: 2.0 / 2.27 / 2.37 M rollouts/s at 16 / 32 / 64 blocks.
DEFAULT_BLOCKS_PER_CALL = 32


@dataclasses.dataclass(eq=False)
class CompiledRunner:
    """The spec, the chunk runner and the replay of one plan structure; `executable` once
    compiled."""

    spec: _rollout.RolloutSpec
    run: Any  # jitted (key, first_block, dyn, n_total) -> Counts
    blocks: int  # blocks per call, over all devices
    replay: Any  # jitted dyn -> (x (N+1, nx), violates): the noise-free rollout
    executable: Any = None
    replay_executable: Any = None


COMPILED: dict[tuple, CompiledRunner] = {}


def array_digest(*arrays) -> str:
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
    digest = array_digest(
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


def structure_key(
    plan: Plan, events: str, solver, count: bool, contact=None, rng: str = "threefry"
) -> tuple:
    s, t = plan.system, plan.task
    G, _, _, active = t.constraint_arrays()
    return (
        model_digest(s),  # by value: equal models loaded from two files share one compile
        s.param_items,
        s.std_items,
        array_digest(s.W, s.V, t.Sigma0, G, active),
        t.horizon,
        t.epsilon,
        events,
        repr(solver),
        count,
        plan.has_feedback,  # the policy's rollout is another compilation
        repr(contact),
        rng,
    )


def compiled_runner(
    plan: Plan,
    events: str,
    solver,
    count: bool,
    blocks_per_device: int,
    contact: AbstractContactModel | None = None,
    rng: str = "threefry",
) -> CompiledRunner:
    """Spec, replay and chunk runner for this plan's structure (cached across plans)."""
    key = structure_key(plan, events, solver, count, contact, rng) + (blocks_per_device,)
    if key not in COMPILED:
        spec = _rollout.make_spec(
            plan.system, plan.task, events, solver, count=count, contact=contact, rng=rng
        )
        run, blocks = _rollout.chunk_counter(spec, blocks_per_device)
        COMPILED[key] = CompiledRunner(spec, run, blocks, _rollout.replayer(spec))
    return COMPILED[key]


def blocks_per_device(chunk_size: int | None) -> int:
    if chunk_size is None:
        return DEFAULT_BLOCKS_PER_CALL
    if chunk_size < 1:
        raise ValueError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
    per_device = chunk_size / (_rollout.BLOCK * len(jax.devices()))
    return max(1, math.ceil(per_device))


class Runner:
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
        rng="threefry",
    ):
        check_choice("rng", rng, RNGS)
        bpd = blocks_per_device(chunk_size)
        self.entry = compiled_runner(plan, events, solver, count, bpd, contact, rng)
        self.spec = self.entry.spec
        check_counter_range(self.spec, max(int(n) for n in stops))
        self.dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z, *policy(plan))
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
            raise AssertionError("Runner.run_chunk: counts without a dispatched chunk")
        self.sampling_s = time.perf_counter() - self._t_start
        self.counts = out if self.counts is None else self.counts.plus(out)

    @property
    def done(self) -> int:
        return int(self.counts.valid) if self.counts is not None else 0


def check_counter_range(spec: _rollout.RolloutSpec, samples: int) -> None:
    """SplitMix64's counters of `samples` samples must stay below 2^64 (no block's range
    wraps onto another's); threefry keys every block apart (no limit)."""
    if spec.rng != "splitmix64":
        return
    blocks = -(-samples // _rollout.BLOCK)
    if blocks * _rollout.BLOCK * spec.normals_per_sample > 2**64:
        limit = 2**64 // (_rollout.BLOCK * spec.normals_per_sample) * _rollout.BLOCK
        raise ValueError(
            f"samples: rng='splitmix64' counts at most {limit} samples of this plan "
            f"({spec.normals_per_sample} normals each, 2^64 counters), got {samples}"
        )


def policy(plan: Plan) -> tuple:
    """`(K, xbar)` of a feedback plan for `plan_arrays`; `()` for an open-loop plan."""
    return (plan.K, plan.x) if plan.has_feedback else ()
