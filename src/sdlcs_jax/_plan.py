"""`Plan`: a plan (open-loop, or a policy with feedback gains) with everything needed to verify
it alone."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from . import _fields
from ._allocation import RiskAllocation
from ._certificate import Certificate
from ._fields import shape_error
from ._lcs import SDLCS
from ._options import PLAN_METHODS, PlanMethod, check_choice
from ._task import Task, check_dimensions
from ._types import Array, Bool, Float


class Plan(eqx.Module):
    r"""A plan for `system` under `task`: open-loop inputs, or a feedback policy (`K`).

    Arguments:
        system, task: what was planned for (a stored plan is verifiable alone).
        method: "miqpcc" (the paper's), "nominal" (noise-free contact-implicit), "erm", "ccc",
            or "open_loop" (inputs given by the user, see `plan_from_inputs`).
        u: inputs $u_0..u_{N-1}$.
        x: planned mean states $\bar x_0..\bar x_N$.
        lam: planned $\bar\lambda_1..\bar\lambda_N$ (row k is $\lambda_{k+1}$).
        z: planned mode per step and channel, `True` = contact ($z_{k,i,0} = 1$).
        Sigma_x: propagated state covariances $\Sigma_{x_0}..\Sigma_{x_N}$.
        psi: $\sqrt{\Sigma_{y_{k+1},ii}}$ used by the complementarity chance constraints.
        objective: the optimal (or best found) cost.
        status: solver outcome, "optimal" or e.g. "time_limit", "not_converged".
        gap: relative MIP gap at termination (0 for a continuous problem solved to optimality).
        solve_time: wall seconds spent in the solver.
        solver: solver name.
        settings: planner settings (name -> JSON-compatible value), e.g. big-M mode, beta.
        K: feedback gains `(N, nu, nx)` (default zeros: the open-loop plan). The plan is then
            the policy $u_k = \mathrm{clip}(\bar u_k + K_k(x_k - \bar x_k), u_{min}, u_{max})$
            with $\bar u$ = `u` and $\bar x$ = `x` (see docs/feedback.md, `with_gains`).
        risk_allocation: the MIQPCC's risks per (row, step) and (channel, step) and its
            back-offs (`RiskAllocation`), where not the paper's uniform split; None otherwise.
        certificate: the plan's certificate (`Certificate`, from `sdlcs_jax.certify`): a
            Monte Carlo bound on its violation probability from samples never used to make
            it; None for a plan that was not certified.

    A `Plan` pickles (for a user's own processes, e.g. `multiprocessing`); plan files are
    JSON only (`save_plan`, `load_plan`), never pickles.
    """

    system: SDLCS
    task: Task
    method: PlanMethod = eqx.field(static=True)
    u: Float[Array, "N nu"]
    x: Float[Array, "N+1 nx"]
    lam: Float[Array, "N nc"]
    z: Bool[Array, "N nc"]
    Sigma_x: Float[Array, "N+1 nx nx"]
    psi: Float[Array, "N nc"]
    objective: float = eqx.field(static=True)
    status: str = eqx.field(static=True)
    gap: float = eqx.field(static=True)
    solve_time: float = eqx.field(static=True)
    solver: str = eqx.field(static=True)
    setting_items: tuple[tuple[str, Any], ...] = eqx.field(static=True)
    K: Float[Array, "N nu nx"]
    risk_allocation: RiskAllocation | None = eqx.field(static=True)
    certificate: Certificate | None = eqx.field(static=True)

    def __init__(
        self,
        *,
        system: SDLCS,
        task: Task,
        method: PlanMethod,
        u,
        x,
        lam,
        z,
        Sigma_x,
        psi,
        objective: float,
        status: str,
        gap: float,
        solve_time: float,
        solver: str,
        settings: dict[str, Any] | None = None,
        K=None,
        risk_allocation: RiskAllocation | None = None,
        certificate: Certificate | None = None,
    ):
        check_choice("Plan.method", method, PLAN_METHODS)
        N, nx, nu, nc = task.horizon, system.nx, system.nu, system.nc
        arrays = {
            "u": (np.asarray(u, dtype=np.float64), (N, nu)),
            "x": (np.asarray(x, dtype=np.float64), (N + 1, nx)),
            "lam": (np.asarray(lam, dtype=np.float64), (N, nc)),
            "z": (np.asarray(z, dtype=bool), (N, nc)),
            "Sigma_x": (np.asarray(Sigma_x, dtype=np.float64), (N + 1, nx, nx)),
            "psi": (np.asarray(psi, dtype=np.float64), (N, nc)),
            "K": (
                np.zeros((N, nu, nx)) if K is None else np.asarray(K, dtype=np.float64),
                (N, nu, nx),
            ),
        }
        for name, (value, shape) in arrays.items():
            if value.shape != shape:
                raise ValueError(shape_error("Plan", name, shape, value.shape))
            if value.dtype != bool and not np.all(np.isfinite(value)):
                raise ValueError(f"Plan.{name}: entries must be finite")
        u_arr = arrays["u"][0]
        lo, hi = np.asarray(task.u_min), np.asarray(task.u_max)
        tol = 1e-6 * (1.0 + np.abs(u_arr))  # solver tolerance on a bound
        bad = np.argwhere((u_arr < lo - tol) | (u_arr > hi + tol))
        if bad.size:
            k, i = bad[0]
            raise ValueError(
                f"Plan.u: u[{k}, {i}] = {u_arr[k, i]:.6g} outside the task's input bounds "
                f"[{lo[i]:g}, {hi[i]:g}]"
            )
        check_dimensions(system, task, "Plan: ")
        if risk_allocation is not None:
            if not isinstance(risk_allocation, RiskAllocation):
                raise TypeError(
                    "Plan.risk_allocation: expected a RiskAllocation or None, got "
                    f"{type(risk_allocation)}"
                )
            risk_allocation.check(task, nc, "Plan.risk_allocation")
            if risk_allocation.is_uniform(task, nc):
                risk_allocation = None  # the default is not recorded
        if certificate is not None:
            if not isinstance(certificate, Certificate):
                raise TypeError(
                    f"Plan.certificate: expected a Certificate or None, got {type(certificate)}"
                )
            certificate.check(task.delta, "Plan.certificate")
        self.risk_allocation = risk_allocation
        self.certificate = certificate
        self.system = system
        self.task = task
        self.method = method
        self.u, self.x, self.lam, self.z, self.Sigma_x, self.psi = (
            jnp.asarray(arrays[k][0]) for k in ("u", "x", "lam", "z", "Sigma_x", "psi")
        )
        self.K = jnp.asarray(arrays["K"][0])
        self.objective = float(objective)
        self.status = str(status)
        self.gap = float(gap)
        self.solve_time = float(solve_time)
        self.solver = str(solver)
        self.setting_items = tuple(
            sorted((str(k), _freeze(v)) for k, v in (settings or {}).items())
        )

    def replace(self, **changes) -> Plan:
        """A copy with `changes` (any constructor argument), validated like a new plan."""
        return _fields.replace(self, **changes)

    @property
    def settings(self) -> dict[str, Any]:
        return dict(self.setting_items)

    @property
    def delta(self) -> float:
        return self.task.delta

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"

    @property
    def has_feedback(self) -> bool:
        """Whether the plan is a feedback policy (some gain non-zero); else open-loop."""
        return bool(np.any(np.asarray(self.K) != 0.0))


class _FrozenDict(dict):
    """A read-only, hashable dict (settings are a static field of the `Plan` pytree)."""

    def __hash__(self):
        return hash(tuple(sorted(self.items())))

    def _readonly(self, *args, **kwargs):
        raise TypeError("Plan settings are read-only")

    __setitem__ = __delitem__ = update = pop = popitem = clear = setdefault = _readonly

    def __reduce__(self):
        # pickle (a user's multiprocessing) rebuilds it whole; item by item it would refuse
        return (_FrozenDict, (dict(self),))


def _freeze(value):
    """Lists become tuples, dicts read-only, so that settings stay hashable (a static field)."""
    if isinstance(value, dict):
        return _FrozenDict({str(k): _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        return _freeze(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def plan_from_inputs(system: SDLCS, task: Task, u, *, solver: str = "none") -> Plan:
    """A `Plan` for inputs you already have, so that `verify` can judge them.

    The planned x-bar, lambda and modes are the noise-free replay at the nominal parameters
    (the reference simulator); Sigma_x[0] is the task's Sigma0 and the later Sigma_x and psi
    are zero (nothing was propagated), so that the plan file is valid and loads back.
    """
    from ._simulate import simulate

    u = np.asarray(u, dtype=np.float64).reshape(task.horizon, system.nu)
    traj = simulate(system, task.x0, u, epsilon=task.epsilon)
    N, nx, nc = task.horizon, system.nx, system.nc
    return Plan(
        system=system,
        task=task,
        method="open_loop",
        u=u,
        x=traj.x,
        lam=traj.lam,
        z=traj.contact,
        Sigma_x=np.concatenate([np.asarray(task.Sigma0)[None], np.zeros((N, nx, nx))]),
        psi=np.zeros((N, nc)),
        objective=float(
            sum(
                traj.x[k] @ np.asarray(task.Q) @ traj.x[k] + u[k] @ np.asarray(task.R) @ u[k]
                for k in range(N)
            )
        ),
        status="given",
        gap=0.0,
        solve_time=0.0,
        solver=solver,
    )
