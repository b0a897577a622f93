r"""Cartpole with soft walls (the paper's first benchmark).

$x = [$cart position, pole angle, cart velocity, pole angular velocity$]$, $u = [$force$]$,
$\lambda = [$wall 1 force, wall 2 force$]$. The walls are springs of stiffness $k_i$ at
distance $d$; $F = \mathrm{diag}(1/k_1, 1/k_2)$ is a positive diagonal, so the LCP has a unique
closed-form solution. Uncertain: $1/k_1$ and $1/k_2$ (std 1e-5); additive noise on
$x_1, x_2$ (std 2e-4). Explicit Euler with dt = 0.033. Chance constraints (the paper's), each
at risk $\Delta/(4N)$: $x_{1,k} \le 0.05$, $x_{2,k} \le 0.15$ ($k < N$), $|x_{1,N}| \le 0.02$,
$|x_{2,N}| \le 0.04$; a two-sided one is two rows of $\Delta/(8N)$.

Values the paper does not state, chosen here:

* input bound $|u| \le 3$ N: the paper says only that the input is bounded and active at
  first ("the cart moves in the negative direction to utilize the contact force because the
  control input is bounded"). Measured with the MIQPCC (SCIP, "paper" reading): the problem
  is infeasible at every paper Delta for bounds up to 2.25 N and feasible from 2.5 N; the
  bound is active at $k = 0$ at every paper Delta for bounds up to about 3.9 N (at 4 N it is
  active at Delta = 0.02 only, at 10 N never: $u_0 \approx -4.3$). 3 N is the round value
  in between: feasible at 0.5, 0.2, 0.1 and 0.02 with margin, saturated at $u_0 = -3$ for all
  four. (The planner's `contact="lcp"` form, which keeps $\bar y = 0$ in contact, needs
  more authority: infeasible at 4 N, feasible from about 6 N; pass `u_bound=6.0` for it.)
* $\lambda_u = 10$ on both walls: the paper states $M = 100$ and a bound $\lambda_u$ without
  its value; $\lambda_u = M = 100$ makes the contact mode infeasible by Lemma 1
  ($\psi = 10^{-5}\cdot 100 = 10^{-3} > \epsilon / (2\zeta)$) and the cart starts touching
  wall 2, so that choice has no solution; 10 keeps
  $2\zeta\psi < \epsilon$ at every Delta of the paper.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._lcs import LCS, euler, lcs
from .._options import SigmaY
from .._task import Task, two_sided, upper
from ._registry import Benchmark, register

DT = 0.033


def model(p) -> LCS:
    """Discrete-time cartpole matrices as a function of the physical parameters."""
    g, mp, mc, l, d = p["g"], p["mp"], p["mc"], p["l"], p["d"]
    z = jnp.zeros_like(g)
    Ac = jnp.array(
        [
            [z, z, z + 1, z],
            [z, z, z, z + 1],
            [z, g * mp / mc, z, z],
            [z, g * (mc + mp) / (l * mc), z, z],
        ]
    )
    Bc = jnp.array([[z], [z], [1 / mc], [1 / (l * mc)]])
    Cc = jnp.array([[z, z], [z, z], [z, z], [1 / (l * mp), -1 / (l * mp)]])
    A, B, C, g_vec = euler(Ac, Bc, Cc, DT)
    D = jnp.array([[z - 1, l, z, z], [z + 1, -l, z, z]])
    E = jnp.zeros((2, 1))
    F = jnp.array([[p["inv_k1"], z], [z, p["inv_k2"]]])
    h = jnp.array([d, d])
    return lcs(A, B, C, D, E, F, h, g_vec)


def make_task(
    system,
    delta: float,
    *,
    lambda_u=10.0,
    u_bound: float = 3.0,
    sigma_y: SigmaY = "paper",
    big_m: float = 100.0,
    horizon: int = 20,
    epsilon: float = 0.002,
) -> Task:
    N = int(horizon)
    r = delta / (4 * N)
    nx = 4
    constraints = (
        upper(0, 0.05, nx, r, "running", "x1_max"),
        upper(1, 0.15, nx, r, "running", "x2_max"),
        *two_sided(0, -0.02, 0.02, nx, r, "terminal", "x1_N"),
        *two_sided(1, -0.04, 0.04, nx, r, "terminal", "x2_N"),
    )
    return Task(
        horizon=N,
        dt=DT,
        x0=[-0.15, 0.0, 0.0, 0.0],
        Q=jnp.zeros((nx, nx)),
        R=[[0.01]],
        u_min=[-u_bound],
        u_max=[u_bound],
        constraints=constraints,
        epsilon=epsilon,
        big_m=big_m,
        lambda_u=jnp.broadcast_to(jnp.asarray(lambda_u, dtype=jnp.float64), (2,)),
        delta=delta,
        sigma_y=sigma_y,
    )


CARTPOLE = register(
    Benchmark(
        name="cartpole_softwalls",
        model=model,
        params={"g": 9.81, "mp": 0.1, "mc": 1.0, "l": 0.5, "d": 0.15, "inv_k1": 0.1, "inv_k2": 0.1},
        param_std={"inv_k1": 1e-5, "inv_k2": 1e-5},
        noise_std=(2e-4, 2e-4, 0.0, 0.0),
        make_task=make_task,
        paper_deltas=(0.5, 0.2, 0.1, 0.02),
        labels=(
            ("cart_pos", "pole_angle", "cart_vel", "pole_rate"),
            ("force",),
            ("wall_1", "wall_2"),
        ),
        unstated={
            "u_bound": (
                3.0,
                "paper: bounded and active at first; feasible from 2.5 N at every paper Delta, "
                "active at k = 0 for every paper Delta up to ~3.9 N; 3 N is in between",
            ),
            "lambda_u": (
                10.0,
                "the paper states M = 100, not lambda_u; lambda_u = M = 100 makes contact "
                "infeasible by Lemma 1",
            ),
        },
        table=1,
        summary="cartpole between two soft walls; F positive diagonal (unique LCP)",
    )
)
