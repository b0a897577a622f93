"""The counting rollout's unrolled scan (`RolloutSpec.unroll`, two steps per iteration for a
block-triangular LCP) counts exactly what the recording rollout (one step per iteration)
counts, block for block."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from sdlcs_jax import lcp
from sdlcs_jax._plan_io import load_plan
from sdlcs_jax._rollout import chunk_counter, make_spec, plan_arrays, record_block, scan_unroll
from sdlcs_jax._verify import sample_key

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"


def test_unrolled_counts_equal_the_recording_rollouts():
    """Catches: an unrolled iteration that drops or repeats a step, the barrier handing back
    lam, y or the result codes in the wrong places (a swap moves the contact modes, the
    dynamics or the failure counts), or the per-step outputs misaligned with their steps."""
    plan = load_plan(PLANS / "dual_manipulators_miqpcc_d0.2.json")
    spec = make_spec(plan.system, plan.task, "all", count=False)
    assert isinstance(spec.solver, lcp.BlockTriangular) and spec.unroll == 2
    key, dyn = sample_key(plan, 0), plan_arrays(plan.task, plan.u, plan.z)
    run, blocks = chunk_counter(spec, 1)
    got = run(key, jnp.int64(0), dyn, jnp.int64(2**62))
    want = None
    for b in range(blocks):  # the recording rollout: one step per scan iteration
        counts, _ = record_block(spec, key, b, dyn)
        want = counts if want is None else want.plus(counts)
    assert want is not None and int(want.violations) > 0  # the comparison is not vacuous
    assert int(want.mode_agree) < int(want.valid)
    for name, a, b in zip(got._fields, got, want, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b)), name


def test_scan_unroll_only_for_block_triangular_solves():
    """Catches: the cartpole's closed-form solve unrolled (measured 0.8-0.9x)."""
    assert scan_unroll(lcp.Diagonal()) == 1
    block = lcp.BlockTriangular(
        blocks=((0,), (1,)), solvers=(lcp.Diagonal(), lcp.Diagonal()), shared=(False, False)
    )
    assert scan_unroll(block) == 2
