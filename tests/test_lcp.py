"""The LCP solvers against an independent numpy brute-force reference, and their API.

The reference (`brute_force`) solves every complementary basis with numpy and never imports
the package's solvers. One table of solvers x problem sets is checked: every returned
solution is a solution (or carries a non-success result), and where the reference finds a
solution Lemke and Enumeration never fail.
"""

import contextlib
import dataclasses
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    assert_solves,
    box,
    brute_force,
    cartpole,
    distinct,
    dual,
    p_matrices,
    problem_sets,
    reference,
    spd_dominant,
    stack,
)
from hypothesis import event, given, settings
from hypothesis import strategies as st

from sdlcs_jax import lcp, systems
from sdlcs_jax.lcp import RESULTS

# ----------------------------------------------------------------------------------------
# Independent reference


def preferred(solutions):
    """The documented rule: fewest basic lambda, then the lowest bitmask (lambda_1 = bit 0)."""

    def key(item):
        S = item[0]
        return (int(S.sum()), int(sum(1 << i for i in np.flatnonzero(S))))

    return min(solutions, key=key)[1]


def result_at(sol, b):
    """The result of problem `b` of a batched solution."""
    return jax.tree.map(lambda x: x[b], sol.result)


# ----------------------------------------------------------------------------------------
# Problem sets (fixed seeds): each is a list of (F, q) of one size n.


SETS = problem_sets()
#: Sets on which each solver is expected to solve every solvable problem.
SOLVERS = {
    "enumeration": (lcp.Enumeration(), set(SETS)),
    "lemke": (lcp.Lemke(), set(SETS)),
    "pgs": (lcp.PGS(), {"spd_dominant_3", "cartpole"}),
    "diagonal": (lcp.Diagonal(), {"cartpole"}),
    "auto": (lcp.Auto(), set(SETS)),
}


SYSTEM_SETS = ("box", "box_degenerate", "dual", "dual_degenerate", "cartpole")
CASES = [
    *((solver, name) for solver in ("enumeration", "lemke") for name in sorted(SETS)),
    *(("pgs", name) for name in ("spd_dominant_3", "cartpole", "p_matrix_3", "box")),
    *(("diagonal", name) for name in ("cartpole", "p_matrix_2")),
    *(("auto", name) for name in SYSTEM_SETS),
]


@pytest.mark.parametrize(("solver_name", "set_name"), CASES)
def test_solvers_against_reference(solver_name, set_name):
    solver, expected = SOLVERS[solver_name]
    problems = SETS[set_name]
    F, q = stack(problems)
    sol = lcp.solve_lcp_batch(F, q, solver)
    ok = np.asarray(sol.result == RESULTS.successful)
    lam, y = np.asarray(sol.lam), np.asarray(sol.y)
    for b, ((Fb, qb), ref) in enumerate(zip(problems, reference(set_name), strict=True)):
        what = f"{set_name}[{b}] with {solver_name}"
        if ok[b]:
            assert_solves(Fb, qb, lam[:, b], y[:, b], what)
            if set_name.startswith(("p_matrix", "spd", "cartpole")):
                # P-matrices: the solution is unique.
                np.testing.assert_allclose(lam[:, b], ref[0][1], atol=1e-7, err_msg=what)
        elif set_name in expected:
            assert not ref, f"{what} failed ({result_at(sol, b)}) on a solvable problem"


@pytest.mark.parametrize("name", ["box_degenerate", "dual_degenerate", "psd_3"])
def test_enumeration_rule_and_count(name):
    problems = SETS[name]
    F, q = stack(problems)
    sol = lcp.solve_lcp_batch(F, q, lcp.Enumeration(count=True))
    counts = np.asarray(sol.stats["num_solutions"])
    several = 0
    for b, ref in enumerate(reference(name)):
        if not ref:
            continue
        np.testing.assert_allclose(np.asarray(sol.lam[:, b]), preferred(ref), atol=1e-9)
        assert counts[b] == len(distinct(ref)), f"{name}[{b}]"
        several += counts[b] > 1
    if name != "psd_3":
        assert several > 0  # the degenerate sets do exercise non-unique solutions


def test_sticking_box_takes_the_least_friction_force():
    mu_m_g = 0.1 * 1.0 * 9.81
    F = systems.get("sliding_box")[0].nominal.F
    sol = lcp.solve_lcp(F, jnp.array([mu_m_g, 0.4, -0.4]), lcp.Enumeration(count=True))
    np.testing.assert_allclose(sol.lam, [0.0, 0.0, 0.4], atol=1e-12)
    assert int(sol.stats["num_solutions"]) == 2


def test_numpy_lemke_baseline_against_reference():
    for name in ("box_degenerate", "dual_degenerate", "p_matrix_5", "psd_5"):
        for F, q in SETS[name]:
            lam, y, status, _ = lcp.numpy_lemke(F, q)
            if brute_force(F, q):
                assert status == "success", name
                # numpy_lemke returns y = q + F lam unclipped: round-off may leave -1e-16.
                assert_solves(F, q, lam, y, name, sign_tol=1e-12)


def test_lemke_large_n():
    rng = np.random.default_rng(8)
    problems = p_matrices(rng, 8, 16)
    F, q = stack(problems)
    sol = lcp.solve_lcp_batch(F, q, lcp.Lemke())
    assert bool(jnp.all(sol.result == RESULTS.successful))
    for b, (Fb, qb) in enumerate(problems):
        np.testing.assert_allclose(sol.lam[:, b], brute_force(Fb, qb)[0][1], atol=1e-7)


# ----------------------------------------------------------------------------------------
# Hypothesis: small P-matrices (positive diagonal, dominant) with q that has exact zeros;
# PSD matrices (rank-deficient too), friction LCPs shaped like the benchmarks', and positive
# diagonals, with q on a coarse grid (exact ties and zeros).


ALL = [lcp.Diagonal(), lcp.Enumeration(count=True), lcp.Lemke(), lcp.PGS()]


@st.composite
def dominant_lcp(draw):
    n = draw(st.integers(1, 3))
    unit = st.floats(-1, 1, allow_nan=False, width=64)
    off = np.array(draw(st.lists(unit, min_size=n * n, max_size=n * n))).reshape(n, n)
    diag = np.array(draw(st.lists(st.floats(0.1, 2.0), min_size=n, max_size=n)))
    F = off * (1 - np.eye(n)) + np.diag(diag + np.abs(off).sum(axis=1))
    q = np.array(draw(st.lists(st.one_of(st.just(0.0), unit), min_size=n, max_size=n)))
    return F, q


@settings(max_examples=40, deadline=None, derandomize=True)
@given(dominant_lcp())
def test_hypothesis_unique_solution(problem):
    F, q = problem
    (ref,) = distinct(brute_force(F, q))
    # Embed in size 3 with decoupled rows (F_ii = 1, q_i = 1: lambda_i = 0), so that every
    # size shares one compilation per solver.
    n = len(q)
    F3, q3 = np.eye(3), np.ones(3)
    F3[:n, :n], q3[:n] = F, q
    for solver in ALL[1:]:  # Enumeration(count=True), Lemke, PGS: compiled once for n = 3
        sol = lcp.solve_lcp(F3, q3, solver)
        assert bool(sol.result == RESULTS.successful), solver
        assert int(sol.stats["num_solutions"]) in (-1, 1)
        assert_solves(F3, q3, sol.lam, sol.y, str(solver))
        np.testing.assert_allclose(sol.lam[:n], ref, atol=1e-8)
        np.testing.assert_array_equal(sol.lam[n:], 0.0)


#: A coarse grid: its values make exact ties and zeros, and exactly singular matrices.
GRID = (-1.0, -0.5, 0.0, 0.5, 1.0)
#: Every hypothesis problem is embedded in this size, so that each solver compiles once.
EMBED = 5


def _grid(draw, shape, values=GRID):
    size = int(np.prod(shape))
    items = draw(st.lists(st.sampled_from(values), min_size=size, max_size=size))
    return np.array(items, dtype=float).reshape(shape)


@st.composite
def psd_lcp(draw):
    """F = A A^T + (K - K^T)/2 with A of rank r <= n (r < n: singular), n <= 5."""
    n = draw(st.integers(1, EMBED))
    r = draw(st.integers(0, n))
    A = _grid(draw, (n, r))
    K = _grid(draw, (n, n)) * draw(st.sampled_from((0.0, 1.0)))
    return A @ A.T + (K - K.T) / 2, _grid(draw, (n,))


@st.composite
def friction_lcp(draw):
    """The benchmarks' friction LCP (tests' `box`, `dual`), n = nc + 3 <= 5.

    nc soft contacts (y_i = gap_i + lambda_i / k_i, decoupled) that push the box, then the
    friction cone row gamma (y = mu m g - lambda+ - lambda-) and the friction pair
    (y+- = +-v + gamma +- a (lambda+ - lambda-) +- b . lambda_c). q as the systems make it:
    mu m g >= 0 (0: no friction to give), the pair's +-v exactly opposite, zeros and ties.
    """
    nc = draw(st.integers(0, 2))
    g, p, m = nc, nc + 1, nc + 2
    F = np.zeros((nc + 3, nc + 3))
    F[:nc, :nc] = np.diag(_grid(draw, (nc,), (0.01, 0.1, 1.0)))
    F[g, [p, m]] = -1.0
    F[[p, m], g] = 1.0
    a = draw(st.sampled_from((0.5, 1.0, 2.0)))
    F[p, p] = F[m, m] = a
    F[p, m] = F[m, p] = -a
    b = _grid(draw, (nc,), (-1.0, 0.0, 1.0))
    F[p, :nc], F[m, :nc] = b, -b
    q = np.zeros(nc + 3)
    q[:nc] = _grid(draw, (nc,))
    q[g] = draw(st.sampled_from((0.0, 0.5, 1.0)))
    v = draw(st.sampled_from(GRID))
    q[p], q[m] = v, -v
    return F, q


@st.composite
def diagonal_lcp(draw):
    """A positive diagonal F (the cartpole's walls), entries over six decades."""
    n = draw(st.integers(1, EMBED))
    d = st.one_of(st.sampled_from((1e-3, 0.1, 1.0, 10.0)), st.floats(1e-3, 1e3))
    F = np.diag(draw(st.lists(d, min_size=n, max_size=n)))
    return F, _grid(draw, (n,)) * draw(st.sampled_from((1e-3, 1.0, 1e3)))


def embed(F, q, size=EMBED):
    """(F, q) in `size` dimensions, the extra rows decoupled (F_ii = 1, q_i = 1: lambda_i = 0)."""
    n = len(q)
    F_big, q_big = np.eye(size), np.ones(size)
    F_big[:n, :n], q_big[:n] = F, q
    return F_big, q_big


def check_hypothesis_problem(F, q, solvers):
    """Every success solves the LCP; on a solvable one (per the reference) none fails.

    Returns the reference's distinct solutions.
    """
    ref = distinct(brute_force(F, q))
    event("solvable" if ref else "no basic solution")
    F_big, q_big = embed(F, q)
    n = len(q)
    for solver in solvers:
        sol = lcp.solve_lcp(F_big, q_big, solver)
        what = f"{solver} on F = {F.tolist()}, q = {q.tolist()}"
        if bool(sol.result == RESULTS.successful):
            assert_solves(F_big, q_big, sol.lam, sol.y, what)
            np.testing.assert_array_equal(sol.lam[n:], 0.0, err_msg=what)
        else:
            assert not ref, f"{what}: result {int(sol.result._value)} on a solvable LCP"
    return ref


EXACT = [lcp.Enumeration(), lcp.Lemke()]  # solve every solvable LCP of these classes


@settings(max_examples=100, deadline=None, derandomize=True)
@given(psd_lcp())
def test_hypothesis_psd(problem):
    check_hypothesis_problem(*problem, EXACT)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(friction_lcp())
def test_hypothesis_friction(problem):
    ref = check_hypothesis_problem(*problem, EXACT)
    if ref:
        # A friction LCP with mu m g >= 0 is always solvable (the reference agrees).
        event(f"{len(ref)} basic solution(s)")
    else:
        pytest.fail(f"no basic solution found for {problem}")


@settings(max_examples=60, deadline=None, derandomize=True)
@given(diagonal_lcp())
def test_hypothesis_diagonal(problem):
    F, q = problem
    (ref,) = check_hypothesis_problem(F, q, [lcp.Diagonal(), *EXACT])
    sol = lcp.solve_lcp(*embed(F, q), lcp.Diagonal())
    np.testing.assert_allclose(sol.lam[: len(q)], ref, rtol=1e-12, atol=0)


# ----------------------------------------------------------------------------------------
# vmap, jit, batch layout, chunking, retracing


def _equal(a, b):
    np.testing.assert_allclose(a.lam, b.lam, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(a.result._value, b.result._value)
    for key in ("steps", "num_solutions"):
        np.testing.assert_array_equal(a.stats[key], b.stats[key])


@pytest.mark.parametrize("solver", ALL, ids=lambda s: type(s).__name__)
def test_vmap_equals_loop_and_jit_equals_eager(solver):
    rng = np.random.default_rng(3)
    problems = spd_dominant(rng, 3, 4) + [(np.diag([1.0, 2.0, 3.0]), np.array([-1.0, 0.0, 2.0]))]
    problems.append((problems[0][0], np.array([np.nan, 1.0, 1.0])))
    F, q = (jnp.asarray(a) for a in stack(problems))
    F_first, q_first = jnp.moveaxis(F, -1, 0), q.T
    batched = jax.vmap(lambda F, q: lcp.solve_lcp(F, q, solver))(F_first, q_first)
    jitted = jax.jit(lambda F, q: lcp.solve_lcp(F, q, solver))
    for b in range(len(problems)):
        single = lcp.solve_lcp(F[..., b], q[:, b], solver)
        _equal(jax.tree.map(lambda x, b=b: x[b], batched), single)
        _equal(jitted(F[..., b], q[:, b]), single)
    # The last problem has a NaN: every solver reports it, and nothing raises.
    assert bool(result_at(batched, -1) == RESULTS.nonfinite_input)
    assert bool(jnp.all(jnp.isnan(batched.lam[-1])))
    # The batch-last layout (with chunks and padding) equals vmap.
    batch = lcp.solve_lcp_batch(F, q, solver, chunk_size=3)
    _equal(jax.tree.map(lambda x: jnp.moveaxis(x, -1, 0), batch), batched)


def test_shared_F_equals_per_lane_F():
    rng = np.random.default_rng(4)
    cases = [
        ("dual_manipulators", lcp.Auto().select(SETS["dual"][0][0]), dual(rng, 40, True)),
        ("sliding_box", lcp.Lemke(), box(rng, 40, True)),
    ]
    for name, solver, problems in cases:
        F = systems.get(name)[0].nominal.F
        n = F.shape[0]
        q = np.stack([q for _, q in problems], axis=-1)
        shared = lcp.solve_lcp_batch(F, q, solver)
        per_lane = lcp.solve_lcp_batch(jnp.broadcast_to(F[..., None], (n, n, 40)), q, solver)
        assert shared.lam.shape == (n, 40) and shared.stats["steps"].shape == (40,)
        _equal(shared, per_lane)


def test_no_retracing_inside_scan():
    solver = lcp.Enumeration()
    F = systems.get("sliding_box")[0].nominal.F

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def rollout(q0):
        def step(q, _):
            sol = lcp.solve_lcp_batch(F, q, solver, chunk_size=64)
            return q * 0.5, sol.lam.sum()

        return jax.lax.scan(step, q0, length=4)[1]

    rng = np.random.default_rng(5)
    for _ in range(3):
        rollout(jnp.asarray(rng.normal(size=(3, 200)))).block_until_ready()


class _Traces:
    """A hashable (by identity) counter, to sit in a static field."""

    def __init__(self):
        self.count = 0


class _CountingSolver(lcp.AbstractLCPSolver):
    inner: lcp.AbstractLCPSolver = eqx.field(static=True)
    traces: _Traces = eqx.field(static=True)

    def init(self, F):
        return self.inner.init(F)

    def compute(self, state, q):
        self.traces.count += 1  # Python runs this once per trace
        return self.inner.compute(state, q)


def test_no_retracing_on_repeated_eager_calls():
    solver = _CountingSolver(lcp.Lemke(), _Traces())
    rng = np.random.default_rng(6)
    for _ in range(3):
        F, q = stack(p_matrices(rng, 3, 10))
        lcp.solve_lcp_batch(F, q, solver).lam.block_until_ready()
        lcp.solve_lcp(F[..., 0], q[:, 0], solver).lam.block_until_ready()
    assert solver.traces.count == 2  # one trace for the batch, one for the single problem


_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"  # JAX records it for every trace


@contextlib.contextmanager
def traces():
    """The JAX traces (names of the events) recorded inside the block."""
    seen = []

    def listen(event, duration, **kwargs):
        if event == _TRACE_EVENT:
            seen.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def test_trace_counter_sees_a_trace():
    F, q = stack(p_matrices(np.random.default_rng(9), 3, 7))
    with traces() as seen:
        lcp.solve_lcp_batch(F, q, lcp.Lemke(max_steps=97)).lam.block_until_ready()  # new
    assert seen


#: Fresh problems of one structure per call: Auto resolves a concrete F on every call, and
#: must come back to an equal solver (the static argument of the jitted solve).
RETRACE_CASES = {
    "p_matrix": lambda rng: p_matrices(rng, 3, 24),  # -> Enumeration()
    "box": lambda rng: box(rng, 24, degenerate=True),  # -> Enumeration(zeros=...)
    "dual": lambda rng: dual(rng, 24),  # 1/k per lane -> BlockTriangular
    "cartpole": lambda rng: cartpole(rng, 24),  # -> Diagonal()
}


@pytest.mark.parametrize("case", sorted(RETRACE_CASES))
def test_no_retracing_on_repeated_calls_with_auto(case):
    rng = np.random.default_rng(6)

    def calls():  # the default solver, Auto()
        F, q = stack(RETRACE_CASES[case](rng))
        lcp.solve_lcp_batch(F, q).lam.block_until_ready()
        lcp.solve_lcp_batch(F[..., 0], q).lam.block_until_ready()  # shared F
        lcp.solve_lcp(F[..., 0], q[:, 0]).lam.block_until_ready()

    calls()  # the first call traces
    with traces() as seen:
        for _ in range(3):
            calls()
    assert seen == []


# ----------------------------------------------------------------------------------------
# Failure paths and messages


@pytest.mark.parametrize("solver", [lcp.Lemke(), lcp.Enumeration(), lcp.Auto()], ids=repr)
def test_no_solution_is_a_ray(solver):
    sol = lcp.solve_lcp(-jnp.eye(2), -jnp.ones(2), solver)
    assert bool(sol.result == RESULTS.secondary_ray)


def test_no_solution_message():
    with pytest.raises(Exception, match="no LCP solution found"):
        lcp.solve_lcp(-jnp.eye(2), -jnp.ones(2), throw=True).lam.block_until_ready()


def test_nonfinite_input_message():
    with pytest.raises(Exception, match="non-finite input"):
        q = jnp.array([jnp.inf, 1.0])
        lcp.solve_lcp(-jnp.eye(2), q, throw=True).lam.block_until_ready()


def test_failures_under_vmap_are_per_sample_and_never_raise():
    F = jnp.stack([jnp.eye(2), -jnp.eye(2), jnp.eye(2)])
    q = jnp.array([[-1.0, 2.0], [-1.0, -1.0], [jnp.nan, 0.0]])
    expected = [RESULTS.successful, RESULTS.secondary_ray, RESULTS.nonfinite_input]
    for solver in (lcp.Lemke(), lcp.Enumeration()):
        sol = jax.vmap(lambda F, q, s=solver: lcp.solve_lcp(F, q, s))(F, q)
        for b, item in enumerate(expected):
            assert bool(result_at(sol, b) == item)
        np.testing.assert_allclose(sol.lam[0], [1.0, 0.0])
    batch = lcp.solve_lcp_batch(jnp.moveaxis(F, 0, -1), q.T, lcp.Lemke())
    np.testing.assert_array_equal(batch.result._value, sol.result._value)
    with pytest.raises(Exception, match="no LCP solution found"):
        F_last = jnp.moveaxis(F, 0, -1)
        lcp.solve_lcp_batch(F_last, q.T, lcp.Lemke(), throw=True).lam.block_until_ready()


def test_max_steps_and_not_converged_messages():
    rng = np.random.default_rng(7)
    F, q = p_matrices(rng, 4, 1)[0]
    q = -np.abs(q) - 1.0  # every lambda positive: needs several pivots
    sol = lcp.solve_lcp(F, q, lcp.Lemke(max_steps=1))
    assert bool(sol.result == RESULTS.max_steps_reached)
    with pytest.raises(Exception, match="maximum pivots reached: raise max_steps"):
        lcp.solve_lcp(F, q, lcp.Lemke(max_steps=1), throw=True).lam.block_until_ready()
    F, q = spd_dominant(rng, 4, 1)[0]
    sol = lcp.solve_lcp(F, -np.abs(q) - 1.0, lcp.PGS(max_sweeps=1))
    assert bool(sol.result == RESULTS.pgs_not_converged)
    with pytest.raises(Exception, match="PGS did not converge: raise max_sweeps"):
        lcp.solve_lcp(
            F, -np.abs(q) - 1.0, lcp.PGS(max_sweeps=1), throw=True
        ).lam.block_until_ready()


def test_wrong_structure_and_singular():
    box_F = systems.get("sliding_box")[0].nominal.F
    q = jnp.array([1.0, -0.5, 0.5])
    for solver in (lcp.PGS(), lcp.Diagonal()):
        assert bool(lcp.solve_lcp(box_F, q, solver).result == RESULTS.wrong_structure)
    pattern = lcp.Enumeration(zeros=((0, 1),))
    assert bool(
        lcp.solve_lcp(jnp.ones((2, 2)), jnp.ones(2), pattern).result == RESULTS.wrong_structure
    )
    singular = lcp.solve_lcp(jnp.zeros((1, 1)), -jnp.ones(1), lcp.Enumeration())
    assert bool(singular.result == RESULTS.singular)
    with pytest.raises(Exception, match="F lacks the structure"):
        lcp.solve_lcp(box_F, q, lcp.Diagonal(), throw=True).lam.block_until_ready()


#: Every member of RESULTS (a new one must be added here, and so gets checked below).
FAILURES = (
    "secondary_ray",
    "max_steps_reached",
    "singular",
    "nonfinite_input",
    "pgs_not_converged",
    "wrong_structure",
)
ACTIONS = r"\b(use|try|raise|lower|increase|decrease|rescale|check|pass|set)\b"
SOLVER_CLASSES = (lcp.Auto, lcp.Diagonal, lcp.Enumeration, lcp.Lemke, lcp.PGS)


def test_every_result_message_says_what_to_do():
    # eqx.Enumeration has no public way to list its members.
    assert set(RESULTS._name_to_item) == {"successful", *FAILURES}
    assert RESULTS[RESULTS.successful] == ""
    options = {f.name for cls in SOLVER_CLASSES for f in dataclasses.fields(cls)}
    messages = {}
    for name in FAILURES:
        message = RESULTS[getattr(RESULTS, name)]
        assert re.search(ACTIONS, message), f"{name}: no action in {message!r}"
        # Options it says to change are options of a solver; solvers it suggests exist.
        for verb_option in re.finditer(r"\b(?:raise|lower) (\w+)(?: or (\w+))?", message):
            for option in filter(None, verb_option.groups()):
                assert option in options, f"{name}: {option!r} is no solver's option"
        for suggested in re.findall(r"\b(\w+)\(\)", message):
            assert isinstance(getattr(lcp, suggested)(), lcp.AbstractLCPSolver), name
        messages[name] = message
    assert len(set(messages.values())) == len(FAILURES)  # one message per cause
    assert "raise max_steps" in messages["max_steps_reached"]
    assert "raise max_sweeps" in messages["pgs_not_converged"]


# ----------------------------------------------------------------------------------------
# Auto and argument checking


def test_auto_select():
    cart_F = systems.get("cartpole_softwalls")[0].nominal.F
    box_F = systems.get("sliding_box")[0].nominal.F
    dual_F = systems.get("dual_manipulators")[0].nominal.F
    assert isinstance(lcp.Auto().select(cart_F), lcp.Diagonal)
    chosen = lcp.Auto(count=True).select(box_F)
    assert isinstance(chosen, lcp.Enumeration) and chosen.count
    assert (0, 0) in chosen.zeros and (0, 1) not in chosen.zeros
    # arm contacts, then the friction block: block triangular (tests/test_lcp_block.py)
    assert isinstance(lcp.Auto().select(dual_F), lcp.BlockTriangular)
    # every entry sampled per problem (no structure left): at n = 5 Lemke is the faster.
    assert isinstance(lcp.Auto().select(dual_F, per_lane=True), lcp.Lemke)
    assert isinstance(lcp.Auto(count=True).select(dual_F, per_lane=True), lcp.Enumeration)
    assert isinstance(lcp.Auto().select(np.eye(7) + 0.1), lcp.Lemke)
    with pytest.raises(ValueError, match="Auto.select: F: expected shape"):
        lcp.Auto().select(np.ones(3))


def test_auto_traced_default_and_concrete_agree():
    box_F = systems.get("sliding_box")[0].nominal.F
    q = jnp.array([0.981, 2.0, -2.0])
    eager = lcp.solve_lcp(box_F, q)
    traced = jax.jit(lcp.solve_lcp)(box_F, q)
    np.testing.assert_allclose(eager.lam, traced.lam, atol=1e-12)
    assert isinstance(lcp.Auto().default(5), lcp.Enumeration)
    assert isinstance(lcp.Auto().default(6), lcp.Lemke)


def test_argument_errors():
    with pytest.raises(ValueError, match=r"solve_lcp: expected F of shape \(n, n\)"):
        lcp.solve_lcp(jnp.eye(3), jnp.ones(2))
    with pytest.raises(ValueError, match=r"solve_lcp_batch: F: expected shape \(2, 2\)"):
        lcp.solve_lcp_batch(jnp.ones((2, 2, 3)), jnp.ones((2, 4)), lcp.Lemke())
    with pytest.raises(ValueError, match=r"solve_lcp_batch: q: expected shape \(n, B\)"):
        lcp.solve_lcp_batch(jnp.eye(2), jnp.ones(2), lcp.Lemke())
    with pytest.raises(TypeError, match="expected an AbstractLCPSolver"):
        lcp.solve_lcp(jnp.eye(2), jnp.ones(2), "lemke")
    with pytest.raises(ValueError, match="use Lemke"):
        lcp.solve_lcp(jnp.eye(9), jnp.ones(9), lcp.Enumeration())
    with pytest.raises(ValueError, match="max_steps"):
        lcp.Lemke(max_steps=0)
    with pytest.raises(ValueError, match="chunk_size"):
        lcp.solve_lcp_batch(jnp.eye(2), jnp.ones((2, 3)), lcp.Lemke(), chunk_size=0)


@pytest.mark.parametrize(
    "solver, claims, set_name",
    [
        (lcp.Diagonal(), True, "cartpole"),
        (lcp.Enumeration(count=True), True, "box"),
        (lcp.Enumeration(), False, "p_matrix_2"),
        (lcp.Lemke(), False, "p_matrix_2"),
        (lcp.PGS(), False, "spd_dominant_3"),
        (lcp.Auto(count=True).select(np.diag([0.1, 0.1])), True, "cartpole"),
        (lcp.Auto().select(np.asarray(SETS["box"][0][0])), False, "box"),
    ],
)
def test_counts_solutions_is_what_the_stats_say(solver, claims, set_name):
    """`counts_solutions` (what the verifier uses to report or withhold the multiple-solution
    count) agrees with the stats: a counting solver never answers -1 on a solved problem, a
    non-counting one always does. Catches: a solver that claims to count and does not."""
    assert solver.counts_solutions is claims
    F, q = stack(SETS[set_name])
    sol = lcp.solve_lcp_batch(F, q, solver)
    num = np.asarray(sol.stats["num_solutions"])
    ok = np.asarray(sol.result == RESULTS.successful)
    assert ok.any()
    assert np.all(num[ok] >= 1) if claims else np.all(num == -1)


def test_auto_does_not_claim_to_count_before_it_sees_F():
    assert lcp.Auto(count=True).counts_solutions is False
