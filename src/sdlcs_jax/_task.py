r"""The planning task: horizon, initial distribution, cost, bounds and chance constraints.

A state chance constraint is one row $\Pr(a^\top x_k \le b) \ge 1 - r$ applied at a set of
steps. A two-sided constraint $\Pr(lo \le a^\top x_k \le hi) \ge 1 - r$ becomes two rows of
risk $r/2$ each (Boole's inequality, the split the paper uses for its two-sided
complementarity constraints); `two_sided` builds them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from . import _fields
from ._fields import check_covariance, shape_error
from ._options import SIGMA_Y_MODES, WHEN, SigmaY, When, check_choice
from ._types import Array, Bool, Float

# the planner and the verifier hold O(N) arrays and an O(N)-variable MIQP: a larger horizon is
# a typo or a corrupted file, not a task
MAX_HORIZON = 100_000


@dataclasses.dataclass(frozen=True)
class StateConstraint:
    r"""$\Pr(a^\top x_k \le b) \ge 1 - \text{risk}$ for every step $k$ in `when`.

    `when` is `"running"` (k = 0..N-1), `"terminal"` (k = N), `"all"` (k = 0..N) or a tuple
    of explicit step indices.
    """

    a: tuple[float, ...]
    b: float
    risk: float
    when: When | tuple[int, ...] = "running"
    name: str = ""

    def steps(self, horizon: int) -> tuple[int, ...]:
        if self.when == "running":
            return tuple(range(horizon))
        if self.when == "terminal":
            return (horizon,)
        if self.when == "all":
            return tuple(range(horizon + 1))
        steps = tuple(int(k) for k in self.when)
        bad = [k for k in steps if not 0 <= k <= horizon]
        if bad:
            raise ValueError(
                f"StateConstraint {self.name!r}.when: steps {bad} outside 0..{horizon}"
            )
        return steps


def upper(
    index: int, bound: float, nx: int, risk: float, when="running", name=""
) -> StateConstraint:
    """$\\Pr(x_{index} \\le bound) \\ge 1 - risk$."""
    a = [0.0] * nx
    a[index] = 1.0
    return StateConstraint(tuple(a), float(bound), float(risk), when, name)


def lower(
    index: int, bound: float, nx: int, risk: float, when="running", name=""
) -> StateConstraint:
    """$\\Pr(x_{index} \\ge bound) \\ge 1 - risk$ (stored as $-x_{index} \\le -bound$)."""
    a = [0.0] * nx
    a[index] = -1.0
    return StateConstraint(tuple(a), -float(bound), float(risk), when, name)


def two_sided(
    index: int, lo: float, hi: float, nx: int, risk: float, when="terminal", name=""
) -> tuple[StateConstraint, StateConstraint]:
    """$\\Pr(lo \\le x_{index} \\le hi) \\ge 1 - risk$ as two rows of risk/2 each."""
    return (
        lower(index, lo, nx, risk / 2, when, f"{name}_lower" if name else ""),
        upper(index, hi, nx, risk / 2, when, f"{name}_upper" if name else ""),
    )


class Task(eqx.Module):
    r"""Everything the planner and the verifier need besides the system.

    Arguments:
        horizon: number of steps N.
        dt: the time step the system was discretised with (reported, not used in the maths).
        x0: mean of the initial state; `Sigma0` its covariance.
        Q, R: stage cost $\bar x_k^\top Q \bar x_k + u_k^\top R u_k$ summed over k = 0..N-1.
        u_min, u_max: input bounds per input (use +-inf for none).
        constraints: the state chance constraints.
        epsilon: accepted complementarity violation $\epsilon$ of the paper.
        big_m: the paper's big-M (a valid bound on $\lambda$ and $y$).
        lambda_u: per-channel upper bound on $\lambda$ (also its worst case in the covariance).
        delta: the joint violation probability $\Delta \in (0, 0.5]$; the complementarity
            chance constraints get $\theta = \Delta / (2 N n_c)$ each.
        sigma_y: which reading of $\Sigma_y$ the planner uses: "paper", "parametric", "full".
    """

    horizon: int = eqx.field(static=True)
    dt: float = eqx.field(static=True)
    x0: Float[Array, " nx"]
    Sigma0: Float[Array, "nx nx"]
    Q: Float[Array, "nx nx"]
    R: Float[Array, "nu nu"]
    u_min: Float[Array, " nu"]
    u_max: Float[Array, " nu"]
    constraints: tuple[StateConstraint, ...] = eqx.field(static=True)
    epsilon: float = eqx.field(static=True)
    big_m: float = eqx.field(static=True)
    lambda_u: Float[Array, " nc"]
    delta: float = eqx.field(static=True)
    sigma_y: SigmaY = eqx.field(static=True)

    def __init__(
        self,
        *,
        horizon: int,
        dt: float,
        x0,
        Q,
        R,
        constraints: Sequence[StateConstraint],
        epsilon: float,
        big_m: float,
        lambda_u,
        delta: float,
        Sigma0=None,
        u_min=None,
        u_max=None,
        sigma_y: SigmaY = "paper",
    ):
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"Task.horizon: expected a positive integer, got {horizon!r}")
        if horizon > MAX_HORIZON:
            raise ValueError(f"Task.horizon: expected at most {MAX_HORIZON} steps, got {horizon}")
        # Q is the one required nx-by-nx argument: it fixes nx, and x0 and Sigma0 must match
        Q = np.asarray(Q, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[0] != Q.shape[1]:
            raise ValueError(f"Task.Q: expected a square matrix, got shape {Q.shape}")
        nx = Q.shape[0]
        check_covariance("Task", "Q", Q, nx)
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (nx,):
            raise ValueError(shape_error("Task", "x0", (nx,), x0.shape))
        Sigma0 = np.zeros((nx, nx)) if Sigma0 is None else np.asarray(Sigma0, dtype=np.float64)
        check_covariance("Task", "Sigma0", Sigma0, nx)
        R = np.atleast_2d(np.asarray(R, dtype=np.float64))
        nu = R.shape[0]
        check_covariance("Task", "R", R, nu)
        u_min = np.full(nu, -np.inf) if u_min is None else np.asarray(u_min, dtype=np.float64)
        u_max = np.full(nu, np.inf) if u_max is None else np.asarray(u_max, dtype=np.float64)
        for field, value in (("u_min", u_min), ("u_max", u_max)):
            if value.shape != (nu,):
                raise ValueError(shape_error("Task", field, (nu,), value.shape))
            if np.any(np.isnan(value)):
                raise ValueError(f"Task.{field}: NaN bound")
        if np.any(u_min > u_max):
            raise ValueError(f"Task.u_min: must not exceed u_max (got {u_min} > {u_max})")
        if not np.all(np.isfinite(x0)):
            raise ValueError("Task.x0: entries must be finite")
        for name, value in (("dt", dt), ("epsilon", epsilon), ("big_m", big_m)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Task.{name}: expected a positive number, got {value!r}")
        if not (0 < delta <= 0.5):
            raise ValueError(f"Task.delta: expected a probability in (0, 0.5], got {delta!r}")
        check_choice("Task.sigma_y", sigma_y, SIGMA_Y_MODES)
        lambda_u = np.atleast_1d(np.asarray(lambda_u, dtype=np.float64))
        if lambda_u.ndim != 1 or not np.all(lambda_u > 0) or not np.all(np.isfinite(lambda_u)):
            raise ValueError(
                f"Task.lambda_u: expected positive finite bounds per channel, got {lambda_u}"
            )
        if not lambda_u_within(lambda_u, big_m):
            raise ValueError(
                f"Task.lambda_u: must not exceed big_m = {big_m} (got {lambda_u.tolist()})"
            )
        constraints = tuple(constraints)
        for i, c in enumerate(constraints):
            label = f"Task.constraints[{i}]" + (f" ({c.name})" if c.name else "")
            if not isinstance(c, StateConstraint):
                raise TypeError(f"{label}: expected a StateConstraint, got {type(c).__name__}")
            if len(c.a) != nx:
                raise ValueError(f"{label}.a: expected {nx} entries, got {len(c.a)}")
            if not (np.all(np.isfinite(c.a)) and np.isfinite(c.b)):
                raise ValueError(f"{label}: a and b must be finite")
            if not (0 < c.risk <= 0.5):
                raise ValueError(
                    f"{label}.risk: expected a probability in (0, 0.5], got {c.risk!r}"
                )
            if c.when not in WHEN and not isinstance(c.when, tuple):
                raise ValueError(f"{label}.when: expected one of {WHEN} or a tuple of steps")
            c.steps(int(horizon))
        names = [c.name or f"c{i}" for i, c in enumerate(constraints)]
        if len(set(names)) != len(names):
            raise ValueError(f"Task.constraints: names must be unique, got {names}")
        self.horizon = int(horizon)
        self.dt = float(dt)
        self.x0 = jnp.asarray(x0)
        self.Sigma0 = jnp.asarray(Sigma0)
        self.Q = jnp.asarray(Q)
        self.R = jnp.asarray(R)
        self.u_min = jnp.asarray(u_min)
        self.u_max = jnp.asarray(u_max)
        self.constraints = tuple(
            dataclasses.replace(c, name=n, a=tuple(float(v) for v in c.a))
            for c, n in zip(constraints, names, strict=True)
        )
        self.epsilon = float(epsilon)
        self.big_m = float(big_m)
        self.lambda_u = jnp.asarray(lambda_u)
        self.delta = float(delta)
        self.sigma_y = sigma_y

    @property
    def nx(self) -> int:
        return self.x0.shape[0]

    @property
    def nu(self) -> int:
        return self.R.shape[0]

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.constraints)

    def constraint_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`(G, b, risk, active)`: rows $G_l x_k \\le b_l$ at steps where `active[l, k]`."""
        L, N = len(self.constraints), self.horizon
        G = np.zeros((L, self.nx))
        b = np.zeros(L)
        risk = np.zeros(L)
        active = np.zeros((L, N + 1), dtype=bool)
        for l, c in enumerate(self.constraints):
            G[l] = c.a
            b[l] = c.b
            risk[l] = c.risk
            active[l, list(c.steps(N))] = True
        return G, b, risk, active

    def terminal_mask(self) -> Bool[np.ndarray, " L"]:
        """Which constraints are terminal-set constraints (active at step N only)."""
        _, _, _, active = self.constraint_arrays()
        return active[:, -1] & ~active[:, :-1].any(axis=1)

    def cost(self, x, u) -> float:
        r"""$\sum_{k<N} x_k^\top Q x_k + u_k^\top R u_k$ of states `x` (N+1 rows) and inputs `u`."""
        x, u = np.asarray(x), np.asarray(u)
        Q, R = np.asarray(self.Q), np.asarray(self.R)
        return float(np.einsum("ki,ij,kj->", x[:-1], Q, x[:-1]) + np.einsum("ki,ij,kj->", u, R, u))

    def comp_risk(self, nc: int) -> float:
        r"""$\theta = \Delta / (2 N n_c)$: the risk of each complementarity chance constraint."""
        return self.delta / (2 * self.horizon * nc)

    def with_delta(self, delta: float) -> Task:
        r"""The same task at another $\Delta$; constraint risks scale by delta / self.delta."""
        scale = float(delta) / self.delta
        constraints = tuple(dataclasses.replace(c, risk=c.risk * scale) for c in self.constraints)
        return self.replace(delta=float(delta), constraints=constraints)

    def replace(self, **changes) -> Task:
        """A copy with some constructor arguments changed."""
        return _fields.replace(self, **changes)


def lambda_u_within(lambda_u, big_m: float) -> bool:
    r"""Whether every $\lambda_u$ lies in $(0, M]$: the paper's big-M is a bound on $\lambda$,
    and $\lambda_u$ must not exceed it (the rule of `Task` and of the plan-file reader)."""
    lambda_u = np.asarray(lambda_u, dtype=np.float64)
    return bool(np.all((lambda_u > 0) & (lambda_u <= big_m)))


def check_dimensions(system, task: Task, owner: str = "") -> None:
    """Raise `ValueError` unless `task` has the state, input and contact dimensions of
    `system` (the message starts with `owner`, e.g. "Plan: ")."""
    nx, nu, nc = system.nx, system.nu, system.nc
    if task.nx != nx or task.nu != nu or task.lambda_u.shape != (nc,):
        raise ValueError(
            f"{owner}task (nx={task.nx}, nu={task.nu}, nc={task.lambda_u.shape[0]}) does not "
            f"match system (nx={nx}, nu={nu}, nc={nc})"
        )
