r"""Sliding box with Coulomb friction, quasi-static (the paper's second benchmark).

$x = [$position, velocity$]$, $u = [$push$]$, $\lambda = [\gamma, \lambda_+, \lambda_-]$
($\gamma$ a slack). The velocity is algebraic: $x_{2,k+1} = (u_k + \lambda_+ - \lambda_-)/\alpha$.
$F$ is not a P-matrix: while the box sticks, $\lambda_+$ and $\lambda_-$ are not unique, but the
velocity is. Uncertain: $\mu$ (std 1e-5, it enters $h$); additive noise on $x_1$ (std 4e-4).
Chance constraints (the paper's), each at risk $\Delta/(2N)$: $x_{1,k} \ge 0.885$ ($k < N$),
$0.89 \le x_{1,N} \le 0.91$, $|x_{2,N}| \le 0.1$; a two-sided one is two rows of $\Delta/(4N)$.

Values the paper does not state, chosen here:

* no input bound: the paper states none for this system ($\mathcal U = \mathbb R$).
* $\lambda_u = M = 100$ on every channel: with the paper's reading of $\Sigma_y$ the friction
  channels carry no parametric variance (mu enters h, not F), so lambda_u does not change
  psi and the paper's M is kept.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._lcs import LCS, euler, lcs
from .._options import SigmaY
from .._task import Task, lower, two_sided
from ._registry import Benchmark, register

DT = 0.033


def model(p) -> LCS:
    """Discrete-time sliding-box matrices as a function of the physical parameters."""
    alpha, m, mu, g = p["alpha"], p["m"], p["mu"], p["g"]
    z = jnp.zeros_like(alpha)
    Ac = jnp.array([[z, z + 1], [z, z]])
    Bc = jnp.array([[z], [1 / alpha]])
    Cc = jnp.array([[z, z, z], [z, 1 / alpha, -1 / alpha]])
    A, B, C, g_vec = euler(Ac, Bc, Cc, DT, algebraic=(1,))
    D = jnp.zeros((3, 2))
    E = jnp.array([[0.0], [1.0], [-1.0]])
    F = jnp.array([[0.0, -1.0, -1.0], [1.0, 1.0, -1.0], [1.0, -1.0, 1.0]])
    h = jnp.array([mu * m * g, z, z])
    return lcs(A, B, C, D, E, F, h, g_vec)


def make_task(
    system,
    delta: float,
    *,
    lambda_u=100.0,
    u_bound: float | None = None,
    sigma_y: SigmaY = "paper",
    big_m: float = 100.0,
    horizon: int = 20,
    epsilon: float = 0.01,
) -> Task:
    N = int(horizon)
    r = delta / (2 * N)
    nx = 2
    constraints = (
        lower(0, 0.885, nx, r, "running", "x1_min"),
        *two_sided(0, 0.89, 0.91, nx, r, "terminal", "x1_N"),
        *two_sided(1, -0.1, 0.1, nx, r, "terminal", "x2_N"),
    )
    bound = None if u_bound is None else [float(u_bound)]
    return Task(
        horizon=N,
        dt=DT,
        x0=[1.0, -1.0],
        Q=jnp.zeros((nx, nx)),
        R=[[0.01]],
        u_min=None if bound is None else [-bound[0]],
        u_max=bound,
        constraints=constraints,
        epsilon=epsilon,
        big_m=big_m,
        lambda_u=jnp.broadcast_to(jnp.asarray(lambda_u, dtype=jnp.float64), (3,)),
        delta=delta,
        sigma_y=sigma_y,
    )


SLIDING_BOX = register(
    Benchmark(
        name="sliding_box",
        model=model,
        params={"alpha": 4.0, "m": 1.0, "mu": 0.1, "g": 9.81},
        param_std={"mu": 1e-5},
        noise_std=(4e-4, 0.0),
        make_task=make_task,
        paper_deltas=(0.5, 0.1, 0.01, 0.002),
        labels=(("box_pos", "box_vel"), ("push",), ("gamma", "friction_pos", "friction_neg")),
        unstated={
            "u_bound": (None, "the paper states no input bound for this system"),
            "lambda_u": (100.0, "= M; no effect on psi under the paper's Sigma_y"),
        },
        table=2,
        summary="quasi-static box with Coulomb friction; F not a P-matrix (non-unique lambda)",
    )
)
