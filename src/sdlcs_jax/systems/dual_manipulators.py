r"""Dual manipulators pushing a box with friction (the paper's third benchmark).

$x = [$box pos, box vel, left arm pos, left arm vel, right arm pos, right arm vel$]$,
$u = [$left arm accel, right arm accel$]$, $\lambda = [\lambda_1, \lambda_2, \gamma, \lambda_+,
\lambda_-]$. Quasi-static box
($x_{2,k+1} = (\lambda_1 - \lambda_2 + \lambda_+ - \lambda_-)/\alpha$),
double-integrator arms, soft arm contacts of stiffness $k$. Uncertain: $\mu$ and $1/k$
(std 1e-4 each); additive noise on $x_1$ (std 2e-4). Chance constraints (the paper's), each at
risk $\Delta/(2N)$: $x_{1,k} \ge -0.17$ ($k < N$), $|x_{1,N}| \le 0.01$ (two rows of
$\Delta/(4N)$: 0.0025 each at $\Delta = 0.2$).

Values the paper does not state, chosen here:

* $\alpha = 1$ (the damping of the quasi-static box): the system that inspired the example
  uses 1.
* no input bound: the paper states none for this system.
* $\lambda_u = 5$ on the two arm contacts, $M = 50$ on the friction channels: with
  $\lambda_u = M = 50$, $\psi = 10^{-4}\cdot 50 = 5\cdot 10^{-3}$ and $2\zeta\psi > \epsilon$,
  so an arm could never be in contact (Lemma 1); about 6 is the largest value that admits
  contact at every Delta of the paper, and 5 leaves a margin.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._lcs import LCS, euler, lcs
from .._options import SigmaY
from .._task import Task, lower, two_sided
from ._registry import Benchmark, register

DT = 0.033


def model(p) -> LCS:
    """Discrete-time dual-manipulator matrices as a function of the physical parameters."""
    alpha, m, mu, g, inv_k = p["alpha"], p["m"], p["mu"], p["g"], p["inv_k"]
    z = jnp.zeros_like(alpha)
    o = z + 1
    Ac = jnp.array(
        [
            [z, o, z, z, z, z],
            [z, z, z, z, z, z],
            [z, z, z, o, z, z],
            [z, z, z, z, z, z],
            [z, z, z, z, z, o],
            [z, z, z, z, z, z],
        ]
    )
    Bc = jnp.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    Cc = jnp.zeros((6, 5)).at[1].set(jnp.array([o, -o, z, o, -o]) / alpha)
    A, B, C, g_vec = euler(Ac, Bc, Cc, DT, algebraic=(1,))
    D = jnp.array(
        [
            [1.0, 0.0, -1.0, 0.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ]
    )
    E = jnp.zeros((5, 2))
    F = jnp.array(
        [
            [inv_k, z, z, z, z],
            [z, inv_k, z, z, z],
            [z, z, z, -o, -o],
            [o, -o, o, o, -o],
            [-o, o, o, -o, o],
        ]
    )
    h = jnp.array([z, z, mu * m * g, z, z])
    return lcs(A, B, C, D, E, F, h, g_vec)


def make_task(
    system,
    delta: float,
    *,
    lambda_u=(5.0, 5.0, 50.0, 50.0, 50.0),
    u_bound: float | None = None,
    sigma_y: SigmaY = "paper",
    big_m: float = 50.0,
    horizon: int = 20,
    epsilon: float = 0.0042,
) -> Task:
    N = int(horizon)
    r = delta / (2 * N)
    nx = 6
    constraints = (
        lower(0, -0.17, nx, r, "running", "x1_min"),
        *two_sided(0, -0.01, 0.01, nx, r, "terminal", "x1_N"),
    )
    return Task(
        horizon=N,
        dt=DT,
        x0=[0.1, -1.1, 0.0, 0.0, 0.1, 0.0],
        Q=jnp.zeros((nx, nx)),
        R=jnp.eye(2),
        u_min=None if u_bound is None else [-u_bound] * 2,
        u_max=None if u_bound is None else [u_bound] * 2,
        constraints=constraints,
        epsilon=epsilon,
        big_m=big_m,
        lambda_u=jnp.broadcast_to(jnp.asarray(lambda_u, dtype=jnp.float64), (5,)),
        delta=delta,
        sigma_y=sigma_y,
    )


DUAL_MANIPULATORS = register(
    Benchmark(
        name="dual_manipulators",
        model=model,
        params={"alpha": 1.0, "m": 1.0, "mu": 0.1, "g": 9.81, "inv_k": 0.01},
        param_std={"mu": 1e-4, "inv_k": 1e-4},
        noise_std=(2e-4, 0.0, 0.0, 0.0, 0.0, 0.0),
        make_task=make_task,
        paper_deltas=(0.5, 0.4, 0.3, 0.2),
        labels=(
            ("box_pos", "box_vel", "left_pos", "left_vel", "right_pos", "right_vel"),
            ("left_accel", "right_accel"),
            ("left_contact", "right_contact", "gamma", "friction_pos", "friction_neg"),
        ),
        unstated={
            "alpha": (1.0, "the system that inspired the example uses 1"),
            "u_bound": (None, "the paper states no input bound for this system"),
            "lambda_u": ((5.0, 5.0, 50.0, 50.0, 50.0), "arm contacts need <= ~6 by Lemma 1"),
        },
        table=3,
        summary="two double-integrator arms push a quasi-static box with friction",
    )
)
