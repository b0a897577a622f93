r"""The nonlinear continuous-time cart-pole with spring walls: does a plan survive the
linearisation?

The benchmark `cartpole_softwalls` is the explicit-Euler discretisation (dt = 0.033) of the
cart-pole linearised about the upright pole, with the walls as an LCP. This module simulates
the physics it linearises: the full nonlinear cart-pole equations (a point mass $m_p$ on a
massless rod of length $l$ over a cart of mass $m_c$), the walls as one-sided springs on the
pole tip, the plan's input held constant over each dt (zero-order hold), integrated by a
fixed-step RK4 in float64 with `substeps` steps per dt, vectorised over samples.

Coordinates are the benchmark's: $x = (p_c, \theta, \dot p_c, \dot\theta)$ with the tip at
horizontal position $s = p_c - l\sin\theta$ (so that $\theta$ grows toward the wall at
$-d$, as in the linear model's $D$). With $\phi = -\theta$ (the usual angle),

$$\begin{pmatrix} m_c + m_p & m_p l\cos\phi \\ m_p l\cos\phi & m_p l^2 \end{pmatrix}
\begin{pmatrix}\ddot p_c \\ \ddot\phi\end{pmatrix} =
\begin{pmatrix} u + f + m_p l\dot\phi^2\sin\phi \\ m_p g l\sin\phi + f l\cos\phi\end{pmatrix},$$

$f = \lambda_2 - \lambda_1$ the horizontal wall force on the tip,
$\lambda_1 = k_1\max(0, s - d - v_1)$, $\lambda_2 = k_2\max(0, -d - s - v_2)$,
$k_i = 1 / \texttt{inv\_k}_i$: exactly the soft walls of the LCP ($y = \text{gap} + \lambda/k$),
and linearised at $\phi = 0$ these equations are the benchmark's $A_c, B_c, C_c$.

The samples are the verifier's own (`verify`'s draws for the plan and seed: the sampled wall
stiffnesses, $x_0$, and the noise $w_k$ added at the end of each dt, $v_k$ held over it), so
the obtained probability is comparable sample for sample with `sdlcs_jax.verify`.

>>> from sdlcs_jax import cartpole_nonlinear
>>> res = cartpole_nonlinear.verify(plan, samples=20_000, seed=0)
>>> res.probability, res.ci
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import _rollout
from ._plan import Plan
from ._probability import clopper_pearson

#: RK4 steps per dt by default (dt / 40 = 0.8 ms; the walls' period is about 0.6 s).
SUBSTEPS = 40


#: The physics `verify` can integrate: the nonlinear cart-pole, or its linearisation about the
#: upright pole (the benchmark's continuous-time A_c, B_c, C_c, with the same spring walls on
#: the linearised tip) integrated the same way: the difference between "linear" and the
#: verifier's LCS is the time discretisation alone, between "nonlinear" and "linear" the
#: nonlinearity alone.
PHYSICS = ("nonlinear", "linear")


def acceleration(x, u, f, params, physics: str = "nonlinear"):
    r"""$(\ddot p_c, \ddot\theta)$ of the cart-pole (arrays broadcast elementwise)."""
    g, mp, mc, l = params["g"], params["mp"], params["mc"], params["l"]
    phi, dphi = -x[1], -x[3]
    if physics == "linear":  # cos = 1, sin = phi, no centripetal term
        c, s, dphi = jnp.ones_like(phi), phi, jnp.zeros_like(dphi)
    else:
        c, s = jnp.cos(phi), jnp.sin(phi)
    m11, m12, m22 = mc + mp, mp * l * c, mp * l * l
    r1 = u + f + mp * l * dphi * dphi * s
    r2 = mp * g * l * s + f * l * c
    det = m11 * m22 - m12 * m12
    ddx = (m22 * r1 - m12 * r2) / det
    ddphi = (m11 * r2 - m12 * r1) / det
    return ddx, -ddphi


def wall_forces(x, v, params, physics: str = "nonlinear"):
    """The spring walls' forces on the pole tip: (lambda_1, lambda_2)."""
    tip = x[0] - params["l"] * (x[1] if physics == "linear" else jnp.sin(x[1]))
    d = params["d"]
    lam1 = jnp.maximum(0.0, tip - d - v[0]) / params["inv_k1"]
    lam2 = jnp.maximum(0.0, -d - tip - v[1]) / params["inv_k2"]
    return lam1, lam2


def _rhs(x, u, v, params, physics):
    lam1, lam2 = wall_forces(x, v, params, physics)
    ddx, ddth = acceleration(x, u, lam2 - lam1, params, physics)
    return jnp.stack([x[2], x[3], ddx, ddth])


def step(x, u, v, params, dt: float, substeps: int = SUBSTEPS, physics: str = "nonlinear"):
    """One dt of the plan: input `u` and contact noise `v` held, `substeps` RK4 steps.

    `x` is (4, *batch); `u` a scalar or (*batch); parameters scalars or (*batch).
    """
    h = dt / substeps

    def rk4(_, x):
        k1 = _rhs(x, u, v, params, physics)
        k2 = _rhs(x + 0.5 * h * k1, u, v, params, physics)
        k3 = _rhs(x + 0.5 * h * k2, u, v, params, physics)
        k4 = _rhs(x + h * k3, u, v, params, physics)
        return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    return jax.lax.fori_loop(0, substeps, rk4, x)


def simulate(
    x0, u, params, w=None, v=None, *, dt: float, substeps: int = SUBSTEPS, physics="nonlinear"
):
    """States (N+1, 4, *batch) from `x0` (4, *batch) under inputs `u` (N,) held over dt;
    `w` (N, 4, *batch) is added after each dt, `v` (N, 2, *batch) shifts the walls."""
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    u = jnp.asarray(u, dtype=jnp.float64)
    N = u.shape[0]
    w = jnp.zeros((N,) + x0.shape) if w is None else jnp.asarray(w, dtype=jnp.float64)
    v = jnp.zeros((N, 2) + x0.shape[1:]) if v is None else jnp.asarray(v, dtype=jnp.float64)

    def one(x, inp):
        uk, wk, vk = inp
        x_next = step(x, uk, vk, params, dt, substeps, physics) + wk
        return x_next, x_next

    _, xs = jax.lax.scan(one, x0, (u, w, v))
    return jnp.concatenate([x0[None], xs], axis=0)


@dataclasses.dataclass(frozen=True)
class NonlinearResult:
    """Obtained violation probability of a plan on the nonlinear cart-pole."""

    samples: int
    violations: int
    probability: float
    ci: tuple[float, float]  # Clopper-Pearson, two-sided at `confidence`
    confidence: float
    per_constraint: dict[str, float]
    substeps: int
    physics: str


@partial(jax.jit, static_argnums=(0, 4, 7))
def _block(spec, key, block, dyn, substeps, fixed, dt, physics):
    theta_n, e0, w_n, v_n = _rollout.draw_normals(spec, key, block)
    lanes = theta_n.shape[-1]
    params = dict(fixed)
    for j, name in enumerate(spec.unc_names):
        params[name] = spec.unc_mean[j] + spec.unc_std[j] * theta_n[j]
    x0 = jnp.broadcast_to(dyn["x0"][:, None], (spec.nx, lanes))
    if spec.L0.shape[1]:
        x0 = x0 + jnp.asarray(spec.L0) @ e0
    w = jnp.einsum("ir,krs->kis", jnp.asarray(spec.Lw), w_n) if spec.Lw.shape[1] else None
    v = jnp.einsum("ir,krs->kis", jnp.asarray(spec.Lv), v_n) if spec.Lv.shape[1] else None
    X = simulate(x0, dyn["u"][:, 0], params, w, v, dt=dt, substeps=substeps, physics=physics)
    G = jnp.asarray(spec.G)
    bad = ~(jnp.einsum("li,kis->kls", G, X) <= dyn["b"][None, :, None])
    bad = bad & jnp.asarray(spec.active.T)[:, :, None]  # (N+1, L, S)
    any_l = jnp.any(bad, axis=0)  # (L, S)
    joint = jnp.any(any_l & jnp.asarray(spec.events)[:, None], axis=0)
    return joint, any_l, X


def _spec(plan: Plan, events: str) -> _rollout.RolloutSpec:
    # the verifier's cached spec of this plan's structure: one compilation per structure
    from ._runner import compiled_runner

    return compiled_runner(plan, events, None, False, 1).spec


def verify(
    plan: Plan,
    samples: int = 100_000,
    seed: int = 0,
    *,
    substeps: int = SUBSTEPS,
    confidence: float = 0.95,
    events: str = "all",
    physics: str = "nonlinear",
) -> NonlinearResult:
    """Obtained violation probability of a cart-pole plan on the continuous-time physics
    (`physics`: "nonlinear", or "linear" to isolate the time discretisation; see `PHYSICS`),
    with the verifier's samples for (plan, seed); see the module docstring."""
    from ._options import check_choice

    check_choice("physics", physics, PHYSICS)
    from ._verify import sample_key

    if plan.system.name != "cartpole_softwalls":
        raise ValueError(
            f"cartpole_nonlinear.verify: expected a cartpole_softwalls plan, got "
            f"{plan.system.name!r}"
        )
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    spec = _spec(plan, events)
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    key = sample_key(plan, seed)
    fixed = {p: float(v) for p, v in plan.system.params.items() if p not in spec.unc_names}
    blocks = -(-samples // _rollout.BLOCK)
    joint, per = [], []
    for b in range(blocks):
        j, a, _ = _block(spec, key, b, dyn, int(substeps), fixed, float(plan.task.dt), physics)
        joint.append(np.asarray(j))
        per.append(np.asarray(a))
    bad = np.concatenate(joint)[:samples]
    per_c = np.concatenate(per, axis=1)[:, :samples]
    k = int(bad.sum())
    return NonlinearResult(
        samples=int(samples),
        violations=k,
        probability=k / samples,
        ci=clopper_pearson(k, int(samples), confidence),
        confidence=confidence,
        per_constraint={
            name: float(per_c[i].mean())
            for i, name in enumerate(plan.task.constraint_names)
            if spec.events[i]
        },
        substeps=int(substeps),
        physics=physics,
    )


def states(
    plan: Plan, samples: int, seed: int = 0, *, substeps: int = SUBSTEPS, physics="nonlinear"
) -> np.ndarray:
    """The first `samples` nonlinear trajectories (S, N+1, 4) of `verify(plan, seed=seed)`."""
    from ._verify import sample_key

    spec = _spec(plan, "all")
    dyn = _rollout.plan_arrays(plan.task, plan.u, plan.z)
    key = sample_key(plan, seed)
    fixed = {p: float(v) for p, v in plan.system.params.items() if p not in spec.unc_names}
    out = []
    for b in range(-(-samples // _rollout.BLOCK)):
        _, _, X = _block(spec, key, b, dyn, int(substeps), fixed, float(plan.task.dt), physics)
        out.append(np.moveaxis(np.asarray(X), -1, 0))
    return np.concatenate(out)[:samples]


__all__ = [
    "NonlinearResult",
    "PHYSICS",
    "SUBSTEPS",
    "acceleration",
    "simulate",
    "states",
    "step",
    "verify",
]
