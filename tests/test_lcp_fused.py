"""The verifier's solve of the dual manipulators' LCP, `Auto(bake=True)`: `BlockTriangular`
with `fused=True` (the arm blocks' lambda materialised once) and the baked friction
enumeration. Bit for bit the unbaked, unfused solver's Solution; exact against the
brute-force reference; NaN propagating through a zero coupling as without baking; and the
report naming what was baked."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from helpers import assert_solves, brute_force, problem_sets, reference, stack

import sdlcs_jax as sj
from sdlcs_jax import lcp, systems
from sdlcs_jax.lcp import RESULTS
from sdlcs_jax.lcp._solver import materialise, opaque_one

DUAL_VARYING = np.zeros((5, 5), dtype=bool)
DUAL_VARYING[0, 0] = DUAL_VARYING[1, 1] = True  # the sampled 1/k
DUAL_PLAN = Path(__file__).resolve().parents[1] / "verify/plans/dual_manipulators_nominal.json"


def dual_F():
    return np.asarray(systems.get("dual_manipulators")[0].nominal.F)


def assert_same_solution(got, ref):
    """lam, y, result and stats equal bit for bit (NaN where NaN; a zero of either sign)."""
    for name in ("lam", "y"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert np.array_equal(a, b, equal_nan=True), name
    assert np.array_equal(np.asarray(got.result._value), np.asarray(ref.result._value))
    for k in ref.stats:
        assert np.array_equal(np.asarray(got.stats[k]), np.asarray(ref.stats[k])), k


def dual_problems(rng, count):
    """Per-lane 1/k; q at random states (contact and not, stick and slip), with the friction
    rows' exact zeros (degenerate: several solutions at zero push), integer q (ties), and
    non-finite entries in each block."""
    F0 = dual_F()
    F = np.repeat(F0[..., None], count, axis=-1)
    F[0, 0] = F0[0, 0] * (1.0 + 1e-2 * rng.normal(size=count))
    F[1, 1] = F0[1, 1] * (1.0 + 1e-2 * rng.normal(size=count))
    q = rng.normal(size=(5, count)) * np.array([[0.01], [0.01], [1.0], [1.0], [1.0]])
    q[2] = 0.981  # mu m g
    third = count // 3
    q[3:, :third] = 0.0  # zero push: the friction block has many solutions
    q[:, third : 2 * third] = rng.integers(-2, 3, size=(5, third))
    q[:, :6] = [
        [np.nan, 0.0, -np.inf, 0.0, 0.0, 0.0],
        [0.0, np.inf, 0.0, 0.0, 0.0, -0.01],
        [0.981, 0.981, 0.981, np.nan, 0.981, 0.981],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, np.inf, 0.0],
    ]
    return F, q


def test_fused_baked_equals_the_unbaked_solver_bit_for_bit():
    """Catches: a materialisation that is not exact (a multiplication by a rounded 1), the
    arm lambda read from the wrong block, a baked candidate's lam or y chain that skips a
    basis or takes another's value, a failure's fallback (lam = 0, y = q; NaN for non-finite
    input) or result code from the wrong table entry, the zero-push choice changed."""
    F, q = dual_problems(np.random.default_rng(0), 600)
    fused = lcp.Auto(bake=True).select(dual_F(), varying=DUAL_VARYING)
    assert isinstance(fused, lcp.BlockTriangular) and fused.fused
    assert fused.solvers[2].matrix is not None and fused.coupling is not None
    plain = lcp.Auto().select(dual_F(), varying=DUAL_VARYING)
    assert not plain.fused and plain.coupling is None
    got = lcp.solve_lcp_batch(jnp.asarray(F), jnp.asarray(q), fused)
    ref = lcp.solve_lcp_batch(jnp.asarray(F), jnp.asarray(q), plain)
    assert_same_solution(got, ref)
    nonfinite = np.asarray(got.result == RESULTS.nonfinite_input)
    assert nonfinite[:5].all() and not nonfinite[5:].any()
    assert np.isnan(np.asarray(got.lam)[2:, :5]).all()  # the friction block NaN with an arm
    # and the solutions are the reference's (not merely each other's)
    ok = np.asarray(got.result == RESULTS.successful)
    assert 300 < ok.sum() < 595  # mostly solvable; the integer q include unsolvable ones
    for b in range(5, 600, 5):
        Fb, qb = F[..., b], q[:, b]
        assert ok[b] == bool(brute_force(Fb, qb)), b  # solved exactly when solvable
        if ok[b]:
            assert_solves(Fb, qb, got.lam[:, b], got.y[:, b], str(b))


def test_fused_against_the_brute_force_reference_on_the_dual_sets():
    """Catches: any solution that is not one (complementarity, signs, y = q + F lam) on the
    shared test sets, degenerate states included."""
    sets = problem_sets()
    solver = lcp.Auto(bake=True).select(dual_F(), varying=DUAL_VARYING)
    for set_name in ("dual", "dual_degenerate"):
        problems = sets[set_name]
        F, q = stack(problems)
        sol = lcp.solve_lcp_batch(F, q, solver)
        ok = np.asarray(sol.result == RESULTS.successful)
        for b, ((Fb, qb), ref) in enumerate(zip(problems, reference(set_name), strict=True)):
            assert ok[b] == bool(ref), f"{set_name}[{b}]"
            if ok[b]:
                assert_solves(Fb, qb, sol.lam[:, b], sol.y[:, b], f"{set_name}[{b}]")


def test_nan_propagates_through_a_zero_baked_coupling():
    """A later block whose baked coupling to an earlier block is zero still turns NaN when the
    earlier block's lambda is NaN, as the unbaked `q + 0 * lam` does. Catches: the zero term
    dropped (the later block solved as if the earlier one were finite)."""
    box = np.asarray(systems.get("sliding_box")[0].nominal.F)
    F0 = np.zeros((5, 5))
    F0[0, 0] = 2.0  # an arm contact, varying per problem below
    F0[1, 1] = 3.0
    F0[2:, 2:] = box
    F0[3, 0], F0[4, 0] = 1.0, -1.0  # the friction block reads lam_0, never lam_1
    varying = np.zeros((5, 5), dtype=bool)
    varying[0, 0] = varying[1, 1] = True
    baked = lcp.Auto(bake=True).select(F0, varying=varying)
    assert baked.blocks == ((0,), (1,), (2, 3, 4)) and baked.coupling is not None
    assert baked.coupling[2] == ((0.0, 0.0), (1.0, 0.0), (-1.0, 0.0))
    plain = lcp.Auto().select(F0, varying=varying)
    B = 8
    F = np.repeat(F0[..., None], B, axis=-1)
    F[0, 0] *= 1.0 + 0.1 * np.arange(B)
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, B))
    q[2] = 0.981
    q[1, :3] = [np.nan, np.inf, -np.inf]  # lam_1 NaN (non-finite input of block 1)
    got = lcp.solve_lcp_batch(jnp.asarray(F), jnp.asarray(q), baked)
    ref = lcp.solve_lcp_batch(jnp.asarray(F), jnp.asarray(q), plain)
    assert_same_solution(got, ref)
    assert np.isnan(np.asarray(got.y)[2:, :3]).all()  # the friction block NaN too
    assert np.isfinite(np.asarray(got.y)[:, 3:]).all()


def test_materialise_is_exact_and_survives_compilation():
    """`materialise` returns x itself for every float a solver's arithmetic gives (NaN,
    infinities, zeros of both signs; XLA's CPU code flushes subnormal results to zero, so a
    lambda is never one), and the fused solve keeps its divisions in the compiled code.
    Catches: a divisor that is not exactly 1, an `opaque_one` that XLA folds to a constant
    (then the division vanishes and XLA copies the arm solves into every consumer again)."""
    x = jnp.asarray([np.nan, np.inf, -np.inf, 0.0, -0.0, 2.3e-308, -1.5, 1e308, 0.1])
    F = jnp.asarray(np.random.default_rng(1).normal(size=(2, 2, 9)))
    F = F.at[0, 0, 0].set(jnp.nan).at[1, 1, 1].set(jnp.inf)
    one = opaque_one(F)
    assert np.array_equal(np.asarray(one), np.ones(9))
    got = np.asarray(materialise(x, one))
    assert np.array_equal(got, np.asarray(x), equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(np.asarray(x)))
    solver = lcp.Auto(bake=True).select(dual_F(), varying=DUAL_VARYING)
    Fb, q = dual_problems(np.random.default_rng(2), 64)

    def solve(F, q):  # as in a rollout: init and compute in one compilation
        return solver.compute(solver.init(F), q).lam

    hlo = jax.jit(solve).lower(jnp.asarray(Fb), jnp.asarray(q)).compile().as_text()
    # per arm contact 1 / F_ii (Diagonal.init) and its materialised lambda; the friction
    # block's materialised basis index
    assert hlo.count(" divide(") == 5


def test_report_names_the_baked_solver():
    """Catches: a report whose solver says only "BlockTriangular" where the friction block was
    baked into the compiled code."""
    plan = sj.load_plan(DUAL_PLAN)
    report = sj.verify(plan, 2000, seed=0, progress=False)
    assert report.solver == "BlockTriangular(Diagonal, Diagonal, Enumeration(baked))"
    plain = lcp.Auto().select(dual_F(), varying=DUAL_VARYING)
    assert plain.description == "BlockTriangular(Diagonal, Diagonal, Enumeration)"
    assert lcp.Lemke().description == "Lemke"
