"""Shared test helpers: the independent references and the small systems and plans that
several test files use (import them from here, never from another test file).

* intervals: `clopper_pearson_reference`, `wilson_reference`, `exact_coverage` (the binomial
  pmf in log space, no scipy);
* LCPs: `brute_force` (every complementary basis in numpy), `independent_replay` (a plan's
  noise-free replay with it), `assert_solves`, the fixed-seed `problem_sets`;
* MIQPCC plans: `check_plan_by_hand` (every constraint of the paper's MIQPCC re-derived, the
  covariance and psi from MODELS.md in numpy);
* the contact-free linear test system `SYSTEM` and `terminal_plan(p)`, a plan whose only
  constraint fails with probability exactly p;
* plan files: `input_plan`, `mutate`, and the table of malformed files `MALFORMED_FILES`
  (with `PLAN_BASE`, `BAD_CASES`; built on first use);
* `rollout_draws`: the verifier's own random draws of a plan's first samples, in physical
  units, for references that replay them one sample at a time.
"""

from __future__ import annotations

import copy
import functools
import itertools
import json
import math
from statistics import NormalDist

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

import sdlcs_jax as sj
from sdlcs_jax import systems

# --- from test_intervals.py


def log_pmf(n: int, p: float) -> np.ndarray:
    """log P(X = k), k = 0..n, for X ~ Binomial(n, p), 0 < p < 1 (math.lgamma, no scipy)."""
    k = np.arange(n + 1)
    lg = [math.lgamma(j + 1) for j in range(n + 1)]
    log_choose = np.array([lg[n] - lg[j] - lg[n - j] for j in range(n + 1)])
    return log_choose + k * math.log(p) + (n - k) * math.log1p(-p)


def tail_at_least(k: int, n: int, p: float) -> float:
    """P(X >= k), from the shorter of the two sums (each is accurate near 0.025 .. 0.975)."""
    if p <= 0.0:
        return float(k <= 0)
    if p >= 1.0:
        return 1.0
    pmf = np.exp(log_pmf(n, p))
    return math.fsum(pmf[k:]) if k > n / 2 else 1.0 - math.fsum(pmf[:k])


def bisect(f, lo=0.0, hi=1.0, iterations=200) -> float:
    """The root of an increasing f on [lo, hi]."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def clopper_pearson_reference(k: int, n: int, confidence: float) -> tuple[float, float]:
    r"""The exact interval by definition: $P_{p_L}(X \ge k) = \alpha/2$,
    $P_{p_U}(X \le k) = \alpha/2$, each solved by bisection (both tails are monotone in p)."""
    a = 1 - confidence
    low = 0.0 if k == 0 else bisect(lambda p: tail_at_least(k, n, p) - a / 2)
    # P(X <= k) = 1 - P(X >= k + 1) decreases in p: bisect its negative
    high = 1.0 if k == n else bisect(lambda p: a / 2 - (1.0 - tail_at_least(k + 1, n, p)))
    return low, high


def wilson_reference(k: int, n: int, confidence: float) -> tuple[float, float]:
    r"""The p with $(\hat p - p)^2 \le z^2 p (1 - p) / n$: the roots of a quadratic."""
    z = NormalDist().inv_cdf(1 - (1 - confidence) / 2)
    ph = k / n
    roots = np.sort(np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph]).real)
    return float(roots[0]), float(roots[1])


def exact_coverage(interval, n: int, ps: np.ndarray, confidence: float = 0.95) -> np.ndarray:
    """P_p(interval(X, n) contains p), X ~ Binomial(n, p): the pmf summed over covering k."""
    bounds = np.array([interval(k, n, confidence) for k in range(n + 1)])
    out = []
    for p in ps:
        inside = (bounds[:, 0] <= p) & (p <= bounds[:, 1])
        out.append(math.fsum(np.exp(log_pmf(n, p))[inside]))
    return np.array(out)


# --- from test_lcp.py


def brute_force(F, q, tol=1e-9, cond_max=1e9):
    """Every complementary basic solution `(S, lam)` of LCP(F, q), basis by basis."""
    F = np.asarray(F, float)
    q = np.asarray(q, float)
    n = len(q)
    scale = 1.0 + np.abs(q).max()
    out = []
    for S in itertools.product((False, True), repeat=n):
        S = np.array(S, bool)
        lam = np.zeros(n)
        if S.any():
            A = F[np.ix_(S, S)]
            if np.linalg.cond(A) > cond_max:
                continue
            lam[S] = np.linalg.solve(A, -q[S])
        y = q + F @ lam
        if lam.min() >= -tol * scale and y.min() >= -tol * scale:
            out.append((S, np.maximum(lam, 0.0)))
    return out


def independent_replay(plan):
    """The noise-free replay of `plan.u` from x0 at the nominal matrices, every LCP solved by
    `brute_force`: of its tolerance-feasible solutions the most nearly exact one (at q ~ 0,
    lambda = 0 and lambda = -q / F both pass the tolerance), and every exact one must move
    the state alike (sticking friction: lambda+ = lambda- is free, C lambda is not)."""
    m = plan.system.nominal.as_dict()
    u = np.asarray(plan.u)
    X = [np.asarray(plan.task.x0, dtype=float)]
    for k in range(plan.task.horizon):
        q = m["D"] @ X[-1] + m["E"] @ u[k] + m["h"]
        sols = [lam for _, lam in brute_force(m["F"], q)]
        assert sols, k
        scale = 1.0 + np.abs(q).max()
        misfit = [
            max(-np.min(q + m["F"] @ lam), np.max(np.abs(lam * (q + m["F"] @ lam))), 0.0)
            for lam in sols
        ]
        best = sols[int(np.argmin(misfit))]
        for lam, e in zip(sols, misfit, strict=True):
            if e <= 1e-12 * scale:
                np.testing.assert_allclose(m["C"] @ lam, m["C"] @ best, rtol=0, atol=1e-9)
        X.append(m["A"] @ X[-1] + m["B"] @ u[k] + m["C"] @ best + m["g"])
    return np.array(X)


def distinct(solutions, atol=1e-7):
    kept = []
    for _, lam in solutions:
        if not any(np.allclose(lam, other, atol=atol) for other in kept):
            kept.append(lam)
    return kept


def assert_solves(F, q, lam, y, what="", sign_tol=0.0):
    """lam >= 0, y >= 0, y = q + F lam and lam_i y_i = 0, to scaled tolerances."""
    F, q, lam, y = (np.asarray(a, float) for a in (F, q, lam, y))
    scale = (1.0 + np.abs(q).max()) * (1.0 + np.abs(lam).max())
    assert np.all(lam >= -sign_tol * scale) and np.all(y >= -sign_tol * scale), what
    np.testing.assert_allclose(y, q + F @ lam, atol=1e-8 * scale, err_msg=what)
    assert np.all(np.abs(lam * y) <= 1e-9 * scale * (1.0 + np.abs(F).max())), what


def p_matrices(rng, n, count):
    out = []
    for _ in range(count):
        A = rng.normal(size=(n, n))
        K = rng.normal(size=(n, n))
        # Positive definite symmetric part: a P-matrix, unique solution.
        F = A @ A.T / n + 0.2 * np.eye(n) + 0.5 * (K - K.T)
        out.append((F, rng.normal(size=n)))
    return out


def psd_matrices(rng, n, count):
    out = []
    for _ in range(count):
        A = rng.normal(size=(n, max(1, n - 1)))
        K = rng.normal(size=(n, n))
        F = A @ A.T + 0.3 * (K - K.T)  # positive semidefinite, singular
        out.append((F, rng.normal(size=n)))
    return out


def spd_dominant(rng, n, count):
    out = []
    for _ in range(count):
        A = rng.uniform(-1, 1, size=(n, n))
        F = (A + A.T) / 2 + n * np.eye(n)
        out.append((F, rng.normal(size=n)))
    return out


def _system_q(name, rng, count, degenerate):
    system, _ = systems.get(name)
    m = system.nominal.as_dict()
    out = []
    for k in range(count):
        x = rng.normal(scale=0.1, size=system.nx)
        u = rng.normal(size=system.nu)
        if degenerate:
            # Coarse grids make exact ties and zeros (stick/slip boundaries, touching).
            x = np.round(x * 10) / 10 * (k % 3 != 0)
            u = np.round(u) * (k % 4 != 0)
        q = m["D"] @ x + m["E"] @ u + m["h"]
        out.append((m["F"], q))
    return out


def box(rng, count, degenerate=False):
    return _system_q("sliding_box", rng, count, degenerate)


def dual(rng, count, degenerate=False):
    out = []
    for F, q in _system_q("dual_manipulators", rng, count, degenerate):
        F = F.copy()
        F[0, 0] = F[1, 1] = 0.01 + 1e-4 * rng.normal()  # the sampled 1/k
        out.append((F, q))
    return out


def cartpole(rng, count):
    out = []
    for F, q in _system_q("cartpole_softwalls", rng, count, False):
        F = F.copy()
        F[0, 0] += 1e-5 * rng.normal()
        F[1, 1] += 1e-5 * rng.normal()
        out.append((F, q * 3))
    return out


@functools.cache
def problem_sets():
    """The LCP problem sets of tests/test_lcp.py (fixed seed), made once."""
    rng = np.random.default_rng(20220302)
    sets = {}
    # Sizes 2, 3 and 5 only: every size is one more compilation per solver.
    for n in (2, 3, 5):
        sets[f"p_matrix_{n}"] = p_matrices(rng, n, 24)
    for n in (3, 5):
        sets[f"psd_{n}"] = psd_matrices(rng, n, 24)
    sets["spd_dominant_3"] = spd_dominant(rng, 3, 24)
    sets["box"] = box(rng, 24)
    sets["box_degenerate"] = box(rng, 24, degenerate=True)
    sets["dual"] = dual(rng, 24)
    sets["dual_degenerate"] = dual(rng, 24, degenerate=True)
    sets["cartpole"] = cartpole(rng, 24)
    return sets


@functools.cache
def reference(set_name):
    """`brute_force`'s solutions of every problem of a set."""
    return [brute_force(F, q) for F, q in problem_sets()[set_name]]


def stack(problems):
    F = np.stack([F for F, _ in problems], axis=-1)
    q = np.stack([q for _, q in problems], axis=-1)
    return F, q


# --- from test_plan.py


def _worst_case_std(system, field, lambda_u):
    r"""Per row i of `field` (C or F): $\sqrt{\sum_j \sigma_j^2 (\sum_l |\partial M_{il} /
    \partial\theta_j| \lambda_{u,l})^2}$, the derivatives by central differences of the model
    (the benchmarks are affine in their parameters)."""
    var = 0.0
    for p, std in system.param_std.items():
        step = 1e-3 * abs(system.params[p])
        up = np.asarray(getattr(system.matrices({p: system.params[p] + step}), field))
        dn = np.asarray(getattr(system.matrices({p: system.params[p] - step}), field))
        var = var + (std * (np.abs((up - dn) / (2 * step)) @ np.asarray(lambda_u))) ** 2
    return np.sqrt(var)


def independent_covariance(system, task):
    r"""MODELS.md's recursion in numpy: $\Sigma_{k+1} = A\Sigma_k A^\top +
    \Sigma_{C\lambda}(\lambda_u) + W$, $\Sigma_0$ = Sigma0, $\Sigma_{C\lambda}$ diagonal with
    the worst-case variance of each row of $C\lambda$."""
    A = np.asarray(system.nominal.A)
    step_noise = np.diag(_worst_case_std(system, "C", task.lambda_u) ** 2 * np.ones(system.nx))
    S = [np.asarray(task.Sigma0, dtype=float)]
    for _ in range(task.horizon):
        S.append(A @ S[-1] @ A.T + step_noise + np.asarray(system.W))
    return np.array(S)


def independent_psi(system, task):
    r"""$\psi_{k,i} = \sqrt{\Sigma_{y,ii}}$ of the paper's reading (assumption 3): only
    $F\lambda$ random, at $\lambda_u$, plus V; the same at every step."""
    assert task.sigma_y == "paper"
    var = _worst_case_std(system, "F", task.lambda_u) ** 2 + np.diag(np.asarray(system.V))
    return np.broadcast_to(np.sqrt(var), (task.horizon, system.nc))


def check_plan_by_hand(plan, tol=1e-6):
    """Every constraint of the paper's MIQPCC (either contact form), re-derived from the
    plan's own fields and the state covariance and psi computed here (the plan's must equal
    them)."""
    system, task = plan.system, plan.task
    # (plan files older than the sigma_x option carry no such setting: the paper's)
    assert plan.settings.get("sigma_x", "paper") == "paper" and task.sigma_y == "paper"
    m = system.nominal.as_dict()
    u, x, lam, z = (np.asarray(a) for a in (plan.u, plan.x, plan.lam, plan.z))
    N, nc = task.horizon, system.nc
    theta = task.delta / (2 * N * nc)
    zeta, eta = norm.ppf(1 - theta / 2), norm.ppf(1 - theta)
    ps = independent_psi(system, task)
    np.testing.assert_allclose(np.asarray(plan.psi), ps, rtol=1e-9, atol=1e-15)
    eps, lu = task.epsilon, np.asarray(task.lambda_u)
    np.testing.assert_allclose(x[0], np.asarray(task.x0), atol=tol)
    dyn = x[:-1] @ m["A"].T + u @ m["B"].T + lam @ m["C"].T + m["g"]
    np.testing.assert_allclose(x[1:], dyn, atol=tol)
    y = x[:-1] @ m["D"].T + u @ m["E"].T + lam @ m["F"].T + m["h"]
    assert np.all(lam >= -tol) and np.all(lam <= lu + tol)
    assert np.all(lam[~z] <= tol)  # no contact: lambda = 0 (lambda <= M z0)
    # contact: ybar in [zeta psi, epsilon - zeta psi] (the paper's form) or ybar = 0 ("lcp")
    lo, hi = (zeta * ps, eps - zeta * ps) if plan.settings["contact"] == "paper" else (0 * ps,) * 2
    assert np.all(y[z] >= lo[z] - tol) and np.all(y[z] <= hi[z] + tol)
    assert np.all(y[~z] >= eps + eta * ps[~z] - tol) and np.all(y[~z] <= task.big_m + tol)
    assert np.all(u <= np.asarray(task.u_max) + tol) and np.all(u >= np.asarray(task.u_min) - tol)
    G, b, risk, active = task.constraint_arrays()
    Sx = independent_covariance(system, task)
    np.testing.assert_allclose(np.asarray(plan.Sigma_x), Sx, rtol=1e-12, atol=1e-18)
    for l in range(len(b)):
        for k in np.flatnonzero(active[l]):
            kappa = np.sqrt(G[l] @ Sx[k] @ G[l])
            assert G[l] @ x[k] <= b[l] - norm.ppf(1 - risk[l]) * kappa + tol
    cost = sum(
        x[k] @ np.asarray(task.Q) @ x[k] + u[k] @ np.asarray(task.R) @ u[k] for k in range(N)
    )
    assert plan.objective == pytest.approx(cost, rel=1e-6, abs=1e-9)


# --- from test_verify.py

DT = 0.1


N = 6


def linear_model(p):
    """Contact-free: q = 10 > 0 always, so lambda = 0; an uncertain constant drift in g."""
    return sj.lcs(
        A=[[1.0, DT], [0.0, 0.9]],
        B=[[0.0], [DT]],
        C=[[0.0], [0.0]],
        D=[[0.0, 0.0]],
        E=[[0.0]],
        F=[[1.0]],
        h=[10.0],
        g=jnp.stack([p["drift"] * DT, 0.0 * p["drift"]]),
    )


SYSTEM = sj.SDLCS(
    linear_model,
    {"drift": 0.0},
    {"drift": 0.05},
    W=np.diag([1e-4, 4e-4]),
    name="linear_test",
)


U = np.array([[1.0], [0.5], [0.0], [-0.5], [0.2], [0.0]])


SIGMA0 = np.diag([1e-3, 2e-4])


def analytic_moments():
    """Exact mean and covariance of x_k, with the drift as a constant augmented state."""
    A = np.array([[1.0, DT, DT], [0.0, 0.9, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([0.0, DT, 0.0])
    m = np.array([0.2, 0.0, 0.0])
    S = np.zeros((3, 3))
    S[:2, :2] = SIGMA0
    S[2, 2] = 0.05**2
    W = np.zeros((3, 3))
    W[:2, :2] = np.diag([1e-4, 4e-4])
    means, covs = [m[:2]], [S[:2, :2]]
    for k in range(N):
        m = A @ m + B * U[k, 0]
        S = A @ S @ A.T + W
        means.append(m[:2])
        covs.append(S[:2, :2])
    return np.array(means), np.array(covs)


def task_with(constraints, delta=0.2):
    return sj.Task(
        horizon=N,
        dt=DT,
        x0=[0.2, 0.0],
        Sigma0=SIGMA0,
        Q=np.zeros((2, 2)),
        R=[[1.0]],
        constraints=constraints,
        epsilon=0.01,
        big_m=100.0,
        lambda_u=[1.0],
        delta=delta,
    )


def terminal_plan(p_true, delta=0.2):
    """A plan whose only constraint, x1_N <= b, fails with probability exactly p_true."""
    means, covs = analytic_moments()
    b = means[N, 0] + np.sqrt(covs[N, 0, 0]) * norm.ppf(1 - p_true)
    task = task_with([sj.upper(0, b, 2, 0.1, "terminal", "x1_N")], delta)
    return sj.plan_from_inputs(SYSTEM, task, U)


def rollout_draws(plan, samples, seed):
    """The verifier's own draws of its first `samples` samples, in physical units: parameters,
    x0, w (S, N, nx) and v (S, N, nc); the factors checked against the covariances here."""
    from sdlcs_jax import _rollout

    BLOCK = _rollout.BLOCK

    system, task = plan.system, plan.task
    spec = _rollout.make_spec(system, task, "all")
    for L, cov in ((spec.L0, task.Sigma0), (spec.Lw, system.W), (spec.Lv, system.V)):
        np.testing.assert_allclose(L @ L.T, np.asarray(cov), rtol=1e-12, atol=1e-300)
    key = sj.sample_key(plan, seed)  # the verifier's key of this plan's samples
    draw = jax.jit(lambda b: _rollout._draw(spec, key, b))
    parts = [draw(b) for b in range(-(-samples // BLOCK))]
    theta, e0, w, v = (np.concatenate([np.asarray(p[i]) for p in parts], axis=-1) for i in range(4))
    params = {
        name: spec.unc_mean[j] + spec.unc_std[j] * theta[j] for j, name in enumerate(spec.unc_names)
    }
    x0 = np.asarray(task.x0)[:, None] + spec.L0 @ e0  # (nx, S)
    w = np.einsum("ir,krs->ski", spec.Lw, w)
    v = np.einsum("ir,krs->ski", spec.Lv, v)
    return params, x0.T, w, v


# --- from test_plan_io.py: the malformed plan files (test_plan_io loads them, test_cli runs
# them through the command line)


def input_plan(name="sliding_box"):
    """A benchmark plan of seeded random inputs (no solver): the base of the malformed files."""
    system, task = systems.get(name, delta=0.1)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(task.horizon, system.nu))
    return sj.plan_from_inputs(system, task, u)


def mutate(data, path, value=None, delete=False):
    """`data` (a plan file's dict) with the node at `path` set to `value` or deleted."""
    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def _deep_list(depth):
    value = []
    for _ in range(depth):
        value = [value]
    return value


def _case_id(path, value) -> str:
    shown = repr(value)
    return ".".join(map(str, path)) + "=" + (shown if len(shown) <= 20 else shown[:17] + "...")


@functools.cache
def _plan_file_cases():
    """(PLAN_BASE, BAD_CASES, MALFORMED_FILES), built at their first use: making the plan takes
    about 1.5 s, which the subprocess scripts that import this module need not pay."""
    from sdlcs_jax._plan_io import plan_to_dict
    from sdlcs_jax._task import MAX_HORIZON

    BASE = plan_to_dict(input_plan())
    BAD_CASES = [
        (("format",), "sdlcs-plan/9", r"format: unsupported format 'sdlcs-plan/9'"),
        (("task", "horizon"), -3, r"task\.horizon: expected a positive integer, got -3"),
        (("task", "horizon"), 2.5, r"task\.horizon: expected a positive integer, got 2\.5"),
        (("task", "delta"), 0.7, r"task\.delta: expected a probability in \(0, 0\.5\], got 0\.7"),
        (("task", "constraints", 0, "risk"), 0.0, r"task\.constraints\[0\]\.risk: expected a prob"),
        (("system", "param_std", "mu"), -1e-5, r"system\.param_std\.mu: expected a positive std"),
        (("system", "W"), [[1e-7, 0.0], [0.0, -1.0]], r"system\.W: covariance must be positive"),
        (("system", "W"), [[1e-7, 1.0], [0.0, 0.0]], r"system\.W: covariance must be symmetric"),
        (("task", "Sigma0"), [[1.0]], r"task\.Sigma0: expected shape \(2, 2\), got \(1, 1\)"),
        (("arrays", "u"), [[0.0]] * 3, r"arrays\.u: expected shape \(20, 1\), got \(3, 1\)"),
        (("arrays", "x", 3, 1), "fast", r"arrays\.x\[3\]\[1\]: expected a number, got string"),
        (("arrays", "z", 0, 0), 1, r"arrays\.z\[0\]\[0\]: expected true or false"),
        (("plan", "method"), "magic", r"plan\.method: expected one of miqpcc, nominal"),
        (("plan", "solve_time"), -1.0, r"plan\.solve_time: expected a non-negative number"),
        (("system", "matrices", "F", 0, 0), 0.5, r"system\.matrices\.F: does not match the model"),
        (("system", "name"), "pendulum", r"system\.name: unknown benchmark 'pendulum'"),
        (("task", "lambda_u"), [200.0, 1.0, 1.0], r"task\.lambda_u: expected bounds in \(0, big_m"),
        (("task", "sigma_y"), "some", r"task\.sigma_y: expected one of paper, parametric, full"),
        (("task", "constraints", 0, "when"), [0, 99], r"task\.constraints\[0\]\.when: steps must"),
        # integers beyond float64 (1e400) and beyond any sensible horizon
        (
            ("task", "epsilon"),
            10**400,
            r"task\.epsilon: expected a finite number, got an integer of 401",
        ),
        (
            ("system", "param_std", "mu"),
            -(10**400),
            r"system\.param_std\.mu: expected a finite num",
        ),
        (("arrays", "u", 2, 0), 10**400, r"arrays\.u\[2\]\[0\]: expected a finite number"),
        (
            ("task", "horizon"),
            10**400,
            rf"task\.horizon: expected a positive integer at most {MAX_HORIZON}, "
            r"got an integer of 401",
        ),
        (
            ("task", "horizon"),
            MAX_HORIZON + 1,
            rf"task\.horizon: expected a positive integer at most {MAX_HORIZON}, "
            rf"got {MAX_HORIZON + 1}",
        ),
        (
            ("plan", "settings", "deep"),
            _deep_list(40),
            r"plan\.settings\.deep(\[0\])+: nested deeper",
        ),
        # every step's covariance, and the initial state
        (
            ("arrays", "Sigma_x", 7),
            [[1.0, 0.5], [0.0, 1.0]],
            r"arrays\.Sigma_x\[7\]: covariance must be sy",
        ),
        (
            ("arrays", "Sigma_x", 20),
            [[1.0, 0.0], [0.0, -1e-6]],
            r"arrays\.Sigma_x\[20\]: covariance must",
        ),
        (
            ("arrays", "x", 0, 1),
            BASE["task"]["x0"][1] + 1e-3,
            r"arrays\.x\[0\]: expected task\.x0 = ",
        ),
        (
            ("arrays", "Sigma_x", 0),
            (np.asarray(BASE["task"]["Sigma0"]) * 2 + np.eye(2) * 1e-3).tolist(),
            r"arrays\.Sigma_x\[0\]: expected task\.Sigma0 = ",
        ),
    ]

    def _edited_text(old, new):
        text = json.dumps(BASE)
        assert old in text
        return text.replace(old, new, 1)

    # Every malformed-file case: (file text, message after "<file>: "). tests/test_plan_io.py
    # loads them, tests/test_cli.py runs them through `sdlcs verify` and `sdlcs check`.
    MALFORMED_FILES = [
        *(
            pytest.param(json.dumps(mutate(BASE, path, value)), message, id=_case_id(path, value))
            for path, value, message in BAD_CASES
        ),
        *(
            pytest.param(json.dumps(mutate(BASE, path, delete=True)), message, id=f"missing-{name}")
            for path, name, message in [
                (("task", "epsilon"), "epsilon", r"task: missing field\(s\) epsilon"),
                (("arrays",), "arrays", r"top level: missing field\(s\) arrays"),
                (("system", "V"), "V", r"system: missing field\(s\) V"),
            ]
        ),
        pytest.param(
            json.dumps(mutate(BASE, ("task", "colour"), "red")),
            r"task: unknown field\(s\) colour",
            id="extra-task.colour",
        ),
        *(
            pytest.param(
                _edited_text('"epsilon": 0.01', f'"epsilon": {token}'),
                rf"task\.epsilon: expected a finite number, got {token}",
                id=token,
            )
            for token in ("NaN", "Infinity", "-Infinity")
        ),
        pytest.param(
            _edited_text(f'"x0": [{BASE["task"]["x0"][0]!r}', '"x0": [NaN'),
            r"task\.x0\[0\]: expected a finite number, got NaN",
            id="NaN-in-array",
        ),
        pytest.param(
            _edited_text('"epsilon": 0.01', '"epsilon": 1' + "0" * 400),
            r"task\.epsilon: expected a finite number, got an integer of 401 digits",
            id="huge-integer-literal",
        ),
    ]
    return BASE, BAD_CASES, MALFORMED_FILES


_PLAN_FILE_CASES = ("PLAN_BASE", "BAD_CASES", "MALFORMED_FILES")


def __getattr__(name):
    """`PLAN_BASE` (the plan file's dict), `BAD_CASES` ((path, value, message) edits) and
    `MALFORMED_FILES` (pytest params: file text, message after "<file>: "), made on first use."""
    if name in _PLAN_FILE_CASES:
        return _plan_file_cases()[_PLAN_FILE_CASES.index(name)]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
