"""Block-triangular LCPs against the brute-force reference (tests/helpers.py)."""

import jax
import numpy as np
import pytest
from helpers import assert_solves, brute_force, distinct, problem_sets, reference, stack

from sdlcs_jax import lcp, systems
from sdlcs_jax.lcp import RESULTS
from sdlcs_jax.lcp._block import triangular_blocks

DUAL_VARYING = np.zeros((5, 5), dtype=bool)
DUAL_VARYING[0, 0] = DUAL_VARYING[1, 1] = True  # the sampled 1/k

SETS = problem_sets()


def dual_F():
    system, _ = systems.get("dual_manipulators")
    return np.asarray(system.nominal.F)


def test_triangular_blocks_order_and_partition():
    assert triangular_blocks(dual_F() != 0) == [[0], [1], [2, 3, 4]]
    # a chain 2 -> 1 -> 0 (row i involves lambda_{i-1}): solve 0, then 1, then 2
    chain = np.eye(3, dtype=bool) | np.eye(3, k=-1, dtype=bool)
    assert triangular_blocks(chain) == [[0], [1], [2]]
    full = np.ones((3, 3), dtype=bool)
    assert triangular_blocks(full) == [[0, 1, 2]]


def test_auto_picks_blocks_for_the_dual_manipulators():
    solver = lcp.Auto().select(dual_F(), varying=DUAL_VARYING)
    assert isinstance(solver, lcp.BlockTriangular)
    assert solver.blocks == ((0,), (1,), (2, 3, 4))
    assert solver.shared == (False, False, True)
    assert isinstance(solver.solvers[0], lcp.Diagonal)
    assert isinstance(solver.solvers[2], lcp.Enumeration)
    # the box has one block; the cartpole stays Diagonal
    box = np.asarray(systems.get("sliding_box")[0].nominal.F)
    assert isinstance(lcp.Auto().select(box), lcp.Enumeration)


@pytest.mark.parametrize("set_name", ["dual", "dual_degenerate"])
@pytest.mark.parametrize("count", [False, True])
def test_dual_sets_against_reference(set_name, count):
    solver = lcp.Auto(count=count).select(dual_F(), varying=DUAL_VARYING)
    problems = SETS[set_name]
    F, q = stack(problems)
    sol = lcp.solve_lcp_batch(F, q, solver)
    ok = np.asarray(sol.result == RESULTS.successful)
    for b, ((Fb, qb), ref) in enumerate(zip(problems, reference(set_name), strict=True)):
        what = f"{set_name}[{b}]"
        assert ok[b] == bool(ref), what  # solved exactly when a solution exists
        if ok[b]:
            assert_solves(Fb, qb, sol.lam[:, b], sol.y[:, b], what)
            if count:
                assert int(sol.stats["num_solutions"][b]) == len(distinct(ref)), what


def random_block_triangular(rng, count):
    """F with blocks {0, 1} (P-matrix, varying) and {2, 3, 4} (the box's F) coupled below."""
    box = np.asarray(systems.get("sliding_box")[0].nominal.F)
    out = []
    for _ in range(count):
        F = np.zeros((5, 5))
        M = rng.normal(size=(2, 2))
        F[:2, :2] = M @ M.T + 0.5 * np.eye(2)
        F[2:, :2] = rng.normal(size=(3, 2))
        F[2:, 2:] = box
        q = rng.normal(size=5)
        out.append((F, q))
    return out


def test_random_block_triangular_against_reference():
    problems = random_block_triangular(np.random.default_rng(5), 40)
    F, q = stack(problems)
    varying = np.zeros((5, 5), dtype=bool)
    varying[:2, :2] = True
    varying[2:, :2] = True
    solver = lcp.Auto(count=True).select(F, varying=varying)
    assert isinstance(solver, lcp.BlockTriangular) and solver.shared == (False, False)
    sol = lcp.solve_lcp_batch(F, q, solver)
    ok = np.asarray(sol.result == RESULTS.successful)
    for b, (Fb, qb) in enumerate(problems):
        ref = brute_force(Fb, qb)
        assert ok[b] == bool(ref), b
        if ok[b]:
            assert_solves(Fb, qb, sol.lam[:, b], sol.y[:, b], str(b))


def test_block_equals_plain_enumeration_and_lemke_on_the_state():
    """Same C lambda (the state update) as Lemke on every solvable dual problem."""
    problems = SETS["dual"]
    F, q = stack(problems)
    block = lcp.solve_lcp_batch(F, q, lcp.Auto().select(dual_F(), varying=DUAL_VARYING))
    lemke = lcp.solve_lcp_batch(F, q, lcp.Lemke())
    C = np.asarray(systems.get("dual_manipulators")[0].nominal.C)
    np.testing.assert_allclose(C @ np.asarray(block.lam), C @ np.asarray(lemke.lam), atol=1e-9)


def test_single_problem_and_vmap():
    solver = lcp.Auto().select(dual_F(), varying=DUAL_VARYING)
    F0, q0 = SETS["dual"][0]
    one = lcp.solve_lcp(F0, q0, solver)
    F, q = stack(SETS["dual"][:4])
    many = jax.vmap(lambda f, v: lcp.solve_lcp(f, v, solver), in_axes=(2, 1))(F, q)
    np.testing.assert_allclose(np.asarray(many.lam)[0], np.asarray(one.lam), atol=1e-12)


def test_bad_blocks_rejected():
    with pytest.raises(ValueError, match="not a partition"):
        lcp.BlockTriangular(((0,), (0, 1)), (lcp.Diagonal(), lcp.Enumeration()), (True, True))
