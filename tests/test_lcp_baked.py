"""`Enumeration(matrix=...)`, the baked enumeration: bit for bit the general solver's results
on exact matrices, exact against the brute-force reference, and the verifier's choice for the
dual manipulators' friction block with unchanged counts."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_solves, brute_force, problem_sets, reference, stack

import sdlcs_jax as sj
from sdlcs_jax import _rollout, lcp, systems
from sdlcs_jax.lcp import RESULTS
from sdlcs_jax.lcp._baked import bake

DUAL_PLAN = (
    Path(__file__).resolve().parents[1] / "verify/plans/dual_manipulators_miqpcc_lcp_d0.2.json"
)
DUAL_VARYING = np.zeros((5, 5), dtype=bool)
DUAL_VARYING[0, 0] = DUAL_VARYING[1, 1] = True  # the sampled 1/k


def _matrix(F):
    return tuple(tuple(float(v) for v in row) for row in np.asarray(F))


def friction_F():
    """The dual manipulators' friction block (= the sliding box's F)."""
    return np.asarray(systems.get("dual_manipulators")[0].nominal.F)[2:, 2:]


def friction_qs(rng, count):
    """q for the friction block: generic, integer-valued (ties and zeros), stick/slip at the
    boundary |s| = mu m g exactly and within the tolerance, and non-finite entries."""
    c = 0.981
    s = rng.normal(size=count)
    generic = rng.normal(size=(3, count))
    integer = rng.integers(-2, 3, size=(3, count)).astype(float)
    stick_slip = np.stack([np.full(count, c), s, -s])
    boundary = np.stack([np.full(count, c), np.full(count, c), np.full(count, -c)])
    boundary[1] *= 1.0 + rng.integers(-3, 4, size=count) * 1e-11  # inside / past the tolerance
    boundary[2] = -boundary[1]
    q = np.concatenate([generic, integer, stick_slip, boundary], axis=1)
    q[:, :4] = [[np.nan, np.inf, -np.inf, 0.0], [0.0, 1.0, 0.0, np.nan], [0.0, 0.0, 1.0, 0.0]]
    return q


def assert_bitwise_equal(got, ref):
    """lam, y and result equal (a zero of either sign; NaN where NaN)."""
    for name in ("lam", "y"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert np.array_equal(a, b, equal_nan=True), name
    assert np.array_equal(np.asarray(got.result._value), np.asarray(ref.result._value))


def test_baked_equals_general_bit_for_bit_on_the_friction_block():
    """Catches: a basis left out or tried out of order, a coefficient sign flipped, a failure
    code swapped (the boundary, integer and non-finite problems hit each of them)."""
    F = friction_F()
    q = friction_qs(np.random.default_rng(0), 4000)
    ref = lcp.solve_lcp_batch(F, q, lcp.Enumeration(zeros=((0, 0),)))
    got = lcp.solve_lcp_batch(F, q, lcp.Enumeration(matrix=_matrix(F)))
    assert_bitwise_equal(got, ref)
    codes = set(np.unique(np.asarray(ref.result._value)).tolist())
    assert {0, 3, 4} <= codes  # successful, singular (no solution), non-finite input all met
    # inside BlockTriangular with per-lane 1/k, as the verifier calls it
    F5 = np.asarray(systems.get("dual_manipulators")[0].nominal.F)
    rng = np.random.default_rng(1)
    q5 = np.concatenate([rng.normal(size=(2, q.shape[1])) * 0.01, q])
    F5b = np.repeat(F5[..., None], q.shape[1], axis=-1)
    F5b[0, 0] = F5b[1, 1] = 0.01 + 1e-4 * rng.normal(size=q.shape[1])
    baked = lcp.Auto(bake=True).select(F5, varying=DUAL_VARYING)
    plain = lcp.Auto().select(F5, varying=DUAL_VARYING)
    assert_bitwise_equal(lcp.solve_lcp_batch(F5b, q5, baked), lcp.solve_lcp_batch(F5b, q5, plain))


def test_baked_equals_general_on_random_integer_matrices():
    """Exact constants (integer minors, power-of-two coefficients): bit for bit, n = 3 and 4,
    including singular bases, problems without a solution and near ties. Catches: a
    guard-rejected basis kept (or a passing one dropped), the threshold not scaled by |det|,
    `exact` claimed for a rounding matrix."""
    rng = np.random.default_rng(7)
    tried = 0
    while tried < 8:
        n = 3 + tried % 2
        F = rng.integers(-1, 2, size=(n, n)).astype(float)
        if not bake(_matrix(F), 1e-10, 1e-10).exact:
            continue
        tried += 1
        integer = rng.integers(-2, 3, size=(n, 300)).astype(float)
        # near ties: offsets straddling the tolerance (1e-10 |q|) times 1, 2 and 4 (|det|)
        near = integer + rng.integers(-9, 10, size=(n, 300)) * 1e-10
        q = np.concatenate([rng.normal(size=(n, 300)), integer, near], 1)
        ref = lcp.solve_lcp_batch(F, q, lcp.Enumeration())  # one compilation per n
        solver = lcp.Enumeration(matrix=_matrix(F))
        got = solver.compute(solver.init(jnp.asarray(F)[..., None]), jnp.asarray(q))  # eager
        assert_bitwise_equal(got, ref)
    assert not bake(((2.0, 1.0), (1.0, 3.0)), 1e-10, 1e-10).exact  # coefficient 3: rounds


@pytest.mark.parametrize("set_name", ["box", "box_degenerate"])
def test_baked_against_the_brute_force_reference(set_name):
    """The friction LCPs of the test suite (the box's F, degenerate q included): solved exactly
    where a solution exists, and the least-friction solution of the rule. Catches: any wrong
    basic value (an independent numpy reference, not the general solver)."""
    problems = problem_sets()[set_name]
    F0 = problems[0][0]
    assert all(np.array_equal(F, F0) for F, _ in problems)
    _, q = stack(problems)
    sol = lcp.solve_lcp_batch(F0, q, lcp.Enumeration(matrix=_matrix(F0)))
    ok = np.asarray(sol.result == RESULTS.successful)
    for b, ((F, qb), ref) in enumerate(zip(problems, reference(set_name), strict=True)):
        assert ok[b] == bool(ref), b
        if ok[b]:
            assert_solves(F, qb, sol.lam[:, b], sol.y[:, b], f"{set_name}[{b}]")
            first = min(ref, key=lambda r: (len(r[0]), sum(1 << i for i in r[0])))
            np.testing.assert_allclose(sol.lam[:, b], first[1], atol=1e-9)


def test_another_F_is_wrong_structure_and_single_problems_work():
    """Catches: the matrix check skipped (a baked solver silently solving another F), in the
    block and in the baked coupling."""
    F = friction_F()
    solver = lcp.Enumeration(matrix=_matrix(F))
    q = np.array([0.981, 0.3, -0.3])
    one = lcp.solve_lcp(F, q, solver)  # batch () under jit
    assert one.result == RESULTS.successful
    ref = brute_force(F, q)
    assert ref and np.allclose(one.lam, min(ref, key=lambda r: len(r[0]))[1])
    other = F.copy()
    other[1, 1] = 2.0
    assert lcp.solve_lcp(other, q, solver).result == RESULTS.wrong_structure
    # the baked coupling of BlockTriangular (the arm forces in the friction rows) likewise
    F5 = np.asarray(systems.get("dual_manipulators")[0].nominal.F)
    blocks = lcp.Auto(bake=True).select(F5, varying=DUAL_VARYING)
    assert blocks.coupling[2] == ((0.0, 0.0), (1.0, -1.0), (-1.0, 1.0))
    q5 = np.array([-0.001, 0.002, 0.981, 0.0, 0.0])
    assert lcp.solve_lcp(F5, q5, blocks).result == RESULTS.successful
    moved = F5.copy()
    moved[3, 0] = 0.5
    assert lcp.solve_lcp(moved, q5, blocks).result == RESULTS.wrong_structure


def test_argument_errors():
    with pytest.raises(ValueError, match="square matrix of finite"):
        lcp.Enumeration(matrix=((1.0, np.nan), (0.0, 1.0)))
    with pytest.raises(ValueError, match="count"):
        lcp.Enumeration(matrix=((1.0,),), count=True)
    with pytest.raises(ValueError, match="not zeros of matrix"):
        lcp.Enumeration(matrix=((1.0, 2.0), (0.0, 1.0)), zeros=((0, 1),))
    with pytest.raises(ValueError, match="matrix"):
        lcp.solve_lcp(np.eye(3), np.ones(3), lcp.Enumeration(matrix=((1.0,),)))


def test_auto_bakes_only_exact_constant_blocks():
    """Catches: baking by default (a new compilation per concrete F for `solve_lcp`), baking a
    varying block, baking a matrix whose constants round (results would move in the last
    bit), baking a counting solver."""
    F5 = np.asarray(systems.get("dual_manipulators")[0].nominal.F)
    baked = lcp.Auto(bake=True).select(F5, varying=DUAL_VARYING)
    assert isinstance(baked, lcp.BlockTriangular)
    assert baked.solvers[2].matrix == _matrix(F5[2:, 2:])
    assert isinstance(baked.solvers[0], lcp.Diagonal)
    assert lcp.Auto().select(F5, varying=DUAL_VARYING).solvers[2].matrix is None
    assert (
        lcp.Auto(bake=True, count=True).select(F5, varying=DUAL_VARYING).solvers[2].matrix is None
    )
    rounding = F5.copy()
    rounding[2:, 2:] += 0.3 * np.eye(3)  # e.g. a regularised contact model's matrix
    assert lcp.Auto(bake=True).select(rounding, varying=DUAL_VARYING).solvers[2].matrix is None
    # the verifier's choice for the dual manipulators
    plan = sj.load_plan(DUAL_PLAN)
    spec = _rollout.make_spec(plan.system, plan.task, "all", count=False)
    assert spec.solver.solvers[2].matrix == _matrix(F5[2:, 2:])


def test_rollout_counts_unchanged_by_baking():
    """The verifier on a stored dual-manipulator plan with the baked solver and with the
    general one: every count equal (one chunk; every stored plan and both generators:
    benchmarks/lcp_rollout_ab.py --check-plans). Catches: the baked solver
    or the rollout's per-lane failure count moving any count."""
    plan = sj.load_plan(DUAL_PLAN)
    for rng in ("threefry",):
        spec = _rollout.make_spec(plan.system, plan.task, "all", count=False, rng=rng)
        mask = np.zeros((5, 5), dtype=bool)
        for idx in spec.varying["F"]:
            mask[idx] = True
        plain = dataclasses.replace(spec, solver=lcp.Auto().select(spec.const["F"], varying=mask))
        dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
        key = jax.random.key(3)
        got = []
        for s in (spec, plain):
            run, _ = _rollout.chunk_counter(s, 4)
            got.append(jax.tree.map(np.asarray, run(key, np.int64(0), dyn, np.int64(3000))))
        for a, b in zip(got[0], got[1], strict=True):
            assert np.array_equal(a, b)
        assert int(got[0].valid) == 3000 and 0 < int(got[0].violations) < 3000
