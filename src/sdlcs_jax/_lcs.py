r"""The stochastic discrete-time linear complementarity system (SDLCS).

One realisation of the system is an `LCS`:

$$x_{k+1} = A x_k + B u_k + C \lambda_{k+1} + g + w_k,\qquad
0 \le \lambda_{k+1} \perp y_{k+1} = D x_k + E u_k + F \lambda_{k+1} + h + v_k \ge 0.$$

An `SDLCS` is a *model*: a pure JAX function from named physical parameters to an `LCS`, the
nominal parameter values, which parameters are Gaussian with which standard deviation, and the
additive noise covariances $W$ (state) and $V$ (complementarity). Because the uncertainty is
stated physically, `jax.vmap(system.model)(sampled_params)` rebuilds every matrix of every
sample exactly as the physics says.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _fields
from ._fields import check_covariance, shape_error
from ._types import Array, Float

#: The matrices of an LCS, in the constructor's order.
LCS_FIELDS = ("A", "B", "C", "g", "D", "E", "F", "h")
#: y below this (plus the task's epsilon) counts as "in contact" when no epsilon is given.
CONTACT_TOL = 1e-9


def lcs_shapes(nx: int, nu: int, nc: int) -> dict[str, tuple[int, ...]]:
    """The shape of every LCS matrix for state, input and contact dimensions nx, nu, nc."""
    return {
        "A": (nx, nx),
        "B": (nx, nu),
        "C": (nx, nc),
        "g": (nx,),
        "D": (nc, nx),
        "E": (nc, nu),
        "F": (nc, nc),
        "h": (nc,),
    }


class LCS(eqx.Module):
    """One realisation of a discrete-time LCS (matrices only, no noise)."""

    A: Float[Array, "nx nx"]
    B: Float[Array, "nx nu"]
    C: Float[Array, "nx nc"]
    g: Float[Array, " nx"]
    D: Float[Array, "nc nx"]
    E: Float[Array, "nc nu"]
    F: Float[Array, "nc nc"]
    h: Float[Array, " nc"]

    def __check_init__(self):
        # Under vmap the leaves carry no batch axis here, so the checks hold per sample.
        nx = self.A.shape[0] if self.A.ndim else 0
        nu = self.B.shape[-1] if self.B.ndim else 0
        nc = self.h.shape[0] if self.h.ndim else 0
        for name, shape in lcs_shapes(nx, nu, nc).items():
            got = tuple(getattr(self, name).shape)
            if got != shape:
                raise ValueError(shape_error("LCS", name, shape, got))

    @property
    def nx(self) -> int:
        return self.A.shape[-1]

    @property
    def nu(self) -> int:
        return self.B.shape[-1]

    @property
    def nc(self) -> int:
        return self.h.shape[-1]

    def as_dict(self) -> dict[str, np.ndarray]:
        """The matrices as float64 numpy arrays, keyed by name."""
        return {name: np.asarray(getattr(self, name), dtype=np.float64) for name in LCS_FIELDS}


def lcs(A, B, C, D, E, F, h, g=None) -> LCS:
    """Build an `LCS` from array-likes (float64); `g` defaults to zero."""
    A = jnp.asarray(A, dtype=jnp.float64)
    g = jnp.zeros(A.shape[0], dtype=jnp.float64) if g is None else g
    return LCS(*(jnp.asarray(m, dtype=jnp.float64) for m in (A, B, C, g, D, E, F, h)))


def euler(Ac, Bc, Cc, dt: float, *, gc=None, algebraic: tuple[int, ...] = ()):
    r"""Explicit-Euler discretisation of $\dot x = A_c x + B_c u + C_c \lambda + g_c$.

    Returns `(A, B, C, g)` with $A = I + dt A_c$, $B = dt B_c$, $C = dt C_c$, $g = dt g_c$.
    Rows listed in `algebraic` are quasi-static states whose next value *is* the right-hand side
    ($x_{i,k+1} = A_{c,i} x_k + B_{c,i} u_k + C_{c,i}\lambda_{k+1} + g_{c,i}$), e.g. the box
    velocity $x_2 = (u + \lambda_+ - \lambda_-)/\alpha$.
    """
    Ac = jnp.asarray(Ac, dtype=jnp.float64)
    Bc = jnp.asarray(Bc, dtype=jnp.float64)
    Cc = jnp.asarray(Cc, dtype=jnp.float64)
    nx = Ac.shape[0]
    gc = jnp.zeros(nx, dtype=jnp.float64) if gc is None else jnp.asarray(gc, dtype=jnp.float64)
    scale = np.full(nx, dt)
    identity = np.eye(nx)
    for i in algebraic:
        if not 0 <= i < nx:
            raise ValueError(f"euler: algebraic row {i} outside 0..{nx - 1}")
        scale[i] = 1.0
        identity[i, i] = 0.0
    s = jnp.asarray(scale)
    return identity + s[:, None] * Ac, s[:, None] * Bc, s[:, None] * Cc, s * gc


def contact_modes(y, epsilon: float = 0.0):
    r"""Mode of each channel: `True` (contact, the plan's $z_0$) where $y \le \epsilon$.

    The planner's contact mode keeps $y \in [\zeta\psi, \epsilon - \zeta\psi]$ and its
    no-contact mode $y \ge \epsilon + \eta\psi$, so "$y \le \epsilon$" is the mode exactly as
    the plan defines it; an exact LCP solution in contact has $y = 0$.
    """
    return y <= epsilon + CONTACT_TOL


def psd_factor(M) -> np.ndarray:
    """A factor `L` (n x r, r = numerical rank) with `L @ L.T == M` for a symmetric PSD `M`."""
    M = np.asarray(M, dtype=np.float64)
    if M.size == 0 or not np.any(M):
        return np.zeros((M.shape[0], 0))
    vals, vecs = np.linalg.eigh(M)
    keep = vals > 1e-14 * vals.max()
    return vecs[:, keep] * np.sqrt(vals[keep])


class SDLCS(eqx.Module):
    """A stochastic DLCS: a parametric model plus Gaussian parameter and additive uncertainty.

    Arguments:
        model: pure JAX function `params -> LCS` (keys of `params` are parameter names).
        params: nominal value of every physical parameter.
        param_std: standard deviation of each uncertain parameter (a subset of `params`).
        W: covariance of the additive state noise $w_k$.
        V: covariance of the additive complementarity noise $v_k$ (zero if omitted).
        name: a short name (the benchmark's registry name, or anything).
        state_names, input_names, contact_names: labels used in messages and reports.
    """

    model: Callable[[Mapping[str, Any]], LCS] = eqx.field(static=True)
    param_items: tuple[tuple[str, float], ...] = eqx.field(static=True)
    std_items: tuple[tuple[str, float], ...] = eqx.field(static=True)
    W: Float[Array, "nx nx"]
    V: Float[Array, "nc nc"]
    nominal: LCS
    name: str = eqx.field(static=True)
    state_names: tuple[str, ...] = eqx.field(static=True)
    input_names: tuple[str, ...] = eqx.field(static=True)
    contact_names: tuple[str, ...] = eqx.field(static=True)

    def __init__(
        self,
        model: Callable[[Mapping[str, Any]], LCS],
        params: Mapping[str, float],
        param_std: Mapping[str, float] | None = None,
        W=None,
        V=None,
        *,
        name: str = "custom",
        state_names: tuple[str, ...] | None = None,
        input_names: tuple[str, ...] | None = None,
        contact_names: tuple[str, ...] | None = None,
    ):
        params = {str(k): float(v) for k, v in params.items()}
        for key, value in params.items():
            if not np.isfinite(value):
                raise ValueError(f"SDLCS.params[{key!r}]: expected a finite number, got {value}")
        param_std = {str(k): float(v) for k, v in (param_std or {}).items()}
        for key, std in param_std.items():
            if key not in params:
                raise ValueError(
                    f"SDLCS.param_std[{key!r}]: unknown parameter; expected one of {sorted(params)}"
                )
            if not (np.isfinite(std) and std > 0):
                raise ValueError(
                    f"SDLCS.param_std[{key!r}]: expected a positive finite std, got {std}"
                )
        nominal = model({k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()})
        if not isinstance(nominal, LCS):
            raise TypeError(f"SDLCS.model must return an LCS, got {type(nominal).__name__}")
        for field in LCS_FIELDS:
            if not np.all(np.isfinite(np.asarray(getattr(nominal, field)))):
                raise ValueError(f"SDLCS.model: nominal {field} has non-finite entries")
        nx, nc = nominal.nx, nominal.nc
        W = np.zeros((nx, nx)) if W is None else np.asarray(W, dtype=np.float64)
        V = np.zeros((nc, nc)) if V is None else np.asarray(V, dtype=np.float64)
        check_covariance("SDLCS", "W", W, nx)
        check_covariance("SDLCS", "V", V, nc)
        self.model = model
        self.param_items = tuple(sorted(params.items()))
        self.std_items = tuple(sorted(param_std.items()))
        self.W = jnp.asarray(W)
        self.V = jnp.asarray(V)
        self.nominal = nominal
        self.name = str(name)
        self.state_names = _labels("state_names", state_names, "x", nx)
        self.input_names = _labels("input_names", input_names, "u", nominal.nu)
        self.contact_names = _labels("contact_names", contact_names, "lambda", nc)

    @property
    def params(self) -> dict[str, float]:
        """Nominal value of every physical parameter."""
        return dict(self.param_items)

    @property
    def param_std(self) -> dict[str, float]:
        """Standard deviation of each uncertain parameter."""
        return dict(self.std_items)

    @property
    def nx(self) -> int:
        return self.nominal.nx

    @property
    def nu(self) -> int:
        return self.nominal.nu

    @property
    def nc(self) -> int:
        return self.nominal.nc

    @property
    def uncertain(self) -> tuple[str, ...]:
        """Names of the uncertain parameters, in a fixed (sorted) order."""
        return tuple(sorted(self.param_std))

    def matrices(self, params: Mapping[str, Any] | None = None) -> LCS:
        """The LCS at `params` (missing names take their nominal value); vmap-able."""
        if params is None:
            return self.nominal
        unknown = set(params) - set(self.params)
        if unknown:
            raise ValueError(f"SDLCS.matrices: unknown parameters {sorted(unknown)}")
        full = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in self.params.items()}
        full.update({k: jnp.asarray(v) for k, v in params.items()})
        return self.model(full)

    def sensitivities(self) -> dict[str, LCS]:
        r"""Derivatives $\partial M/\partial\theta_j$ of every matrix at the nominal point."""
        if not self.param_std:
            return {}
        theta = {k: jnp.asarray(self.params[k], dtype=jnp.float64) for k in self.uncertain}
        jac = jax.jacfwd(self.matrices)(theta)
        return {name: LCS(*(getattr(jac, f)[name] for f in LCS_FIELDS)) for name in self.uncertain}

    def deterministic(self) -> SDLCS:
        """The same model with every uncertainty removed (no parameter std, W = V = 0)."""
        return self.replace(
            param_std={}, W=np.zeros((self.nx, self.nx)), V=np.zeros((self.nc, self.nc))
        )

    def replace(self, **changes) -> SDLCS:
        """A copy with some constructor arguments changed (`params`, `param_std`, `W`, `V` ...)."""
        if "params" in changes:  # a partial update: the other parameters keep their values
            changes["params"] = {**self.params, **changes["params"]}
        return _fields.replace(self, **changes)


def _labels(field: str, given, prefix: str, n: int) -> tuple[str, ...]:
    if given is None:
        return tuple(f"{prefix}{i + 1}" for i in range(n))
    given = tuple(str(s) for s in given)
    if len(given) != n:
        raise ValueError(f"SDLCS.{field}: expected {n} names, got {len(given)}")
    return given


def model_digest(system: SDLCS) -> str:
    """A digest of the computation `system.matrices` performs: equal models, equal digests.

    It hashes the model's jaxpr at the nominal parameters (its text, every literal and every
    captured constant to the bit), so two models that compute the same matrices the same way
    (an `AffineModel` rebuilt from the same plan file, a function re-imported) share it, and
    models that differ in any value or operation do not. A model whose jaxpr holds a Python
    callable (a callback) prints its identity, so such models share only with themselves.
    """
    from jax.extend import core as jcore

    params = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in system.params.items()}
    closed = jax.make_jaxpr(system.model)(params)
    h = hashlib.sha256()

    def values(vals) -> None:
        for v in vals:
            a = np.asarray(v)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())

    def walk(jaxpr) -> None:
        h.update(str(jaxpr).encode())
        literals = [v.val for v in jaxpr.outvars if isinstance(v, jcore.Literal)]
        for eqn in jaxpr.eqns:
            literals += [v.val for v in eqn.invars if isinstance(v, jcore.Literal)]
            for param in eqn.params.values():
                for sub in param if isinstance(param, (tuple, list)) else (param,):
                    if isinstance(sub, jcore.ClosedJaxpr):
                        walk(sub.jaxpr)
                        values(sub.consts)
                    elif isinstance(sub, jcore.Jaxpr):
                        walk(sub)
        values(literals)

    walk(closed.jaxpr)
    values(closed.consts)
    return h.hexdigest()


class AffineModel:
    r"""A model affine in its uncertain parameters.

    $M(\theta) = M_0 + \sum_j (\theta_j - \bar\theta_j) S_j$ for every matrix $M$.

    It is how a user's own system is stored in a plan file (nominal matrices plus one
    sensitivity per uncertain parameter); for a model that is affine in its uncertain
    parameters, as all three benchmarks are, it reproduces the model exactly.
    """

    def __init__(
        self,
        nominal: Mapping[str, Any],
        sensitivities: Mapping[str, Mapping[str, Any]],
        params: Mapping[str, float],
    ):
        self.nominal = {f: np.asarray(nominal[f], dtype=np.float64) for f in LCS_FIELDS}
        self.sensitivities = {
            p: {f: np.asarray(m, dtype=np.float64) for f, m in s.items()}
            for p, s in sensitivities.items()
        }
        self.params = {k: float(v) for k, v in params.items()}

    def __call__(self, params: Mapping[str, Any]) -> LCS:
        mats = {f: jnp.asarray(m) for f, m in self.nominal.items()}
        for p, sens in self.sensitivities.items():
            delta = jnp.asarray(params[p]) - self.params[p]
            for f, s in sens.items():
                mats[f] = mats[f] + delta * s
        return LCS(*(mats[f] for f in LCS_FIELDS))


def affine_copy(system: SDLCS) -> SDLCS:
    """`system` with its model replaced by the `AffineModel` linearised at the nominal point."""
    sens = {
        p: {f: np.asarray(getattr(s, f)) for f in LCS_FIELDS if np.any(np.asarray(getattr(s, f)))}
        for p, s in system.sensitivities().items()
    }
    model = AffineModel(system.nominal.as_dict(), sens, system.params)
    return system.replace(model=model)
