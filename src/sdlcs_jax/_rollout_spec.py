"""`RolloutSpec`: everything static about the rollouts of one (system, task, plan modes).

`make_spec` builds it: the model's nominal matrices and which of their entries vary with the
uncertain parameters (constant only where the model is verified affine in them), the noise
factors, the constraints, and the LCP solver for the system's F. `nominal_spec` is the same
without noise (the plan's replay).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import lcp
from ._lcs import LCS, LCS_FIELDS, SDLCS, psd_factor
from ._options import EVENTS, RNGS, check_choice
from ._task import Task
from .contact import AbstractContactModel, Exact


@dataclasses.dataclass(frozen=True, eq=False)
class RolloutSpec:
    """Everything static about one (system, task, plan-modes) triple, ready to trace."""

    nx: int
    nu: int
    nc: int
    horizon: int
    const: dict[str, np.ndarray]  # field -> nominal matrix
    varying: dict[str, tuple[tuple[int, ...], ...]]  # field -> entries that vary per sample
    model: Callable[[Mapping[str, Any]], LCS]
    unc_names: tuple
    unc_mean: np.ndarray
    unc_std: np.ndarray
    L0: np.ndarray  # (nx, r0)
    Lw: np.ndarray  # (nx, rw)
    Lv: np.ndarray  # (nc, rv)
    G: np.ndarray  # (L, nx)
    active: np.ndarray  # (L, N+1) bool
    events: np.ndarray  # (L,) bool: which constraints count towards a violation
    terminal: np.ndarray  # (L,) bool: the terminal set's constraints (events="terminal")
    epsilon: float
    solver: lcp.AbstractLCPSolver
    acting: np.ndarray  # (nc,) bool: channels whose force enters the dynamics (C's column)
    contact: AbstractContactModel = dataclasses.field(default_factory=Exact)  # `sdlcs_jax.contact`
    rng: str = "threefry"  # the random-number generator (`_options.RNGS`, `_draw`)

    @property
    def normals_per_sample(self) -> int:
        r0, rw, rv = self.L0.shape[1], self.Lw.shape[1], self.Lv.shape[1]
        return len(self.unc_names) + r0 + self.horizon * (rw + rv)


def _varying_entries(system: SDLCS) -> tuple[dict, bool]:
    """Per field, the entries that change with the uncertain parameters; and whether affine."""
    nominal = system.nominal.as_dict()
    names = system.uncertain
    if not names:
        return {f: () for f in LCS_FIELDS}, True
    theta0 = np.array([system.params[p] for p in names])
    # Affinity check at a few points far out in the tails: exact zeros of the sensitivities
    # mean "constant" only for an affine model.
    shifts = (
        np.random.default_rng(0).normal(size=(3, len(names)))
        * 6
        * np.array([system.param_std[p] for p in names])
    )

    def matrices(theta):
        return system.matrices({p: theta[k] for k, p in enumerate(names)})

    @jax.jit  # one compilation instead of op-by-op dispatch of the model's every operation
    def probe(theta0, shifts):
        return jax.jacfwd(matrices)(theta0), jax.vmap(matrices)(theta0[None] + shifts)

    jac, got = probe(jnp.asarray(theta0), jnp.asarray(shifts))
    mask, affine = {}, True
    for f in LCS_FIELDS:
        J = np.asarray(getattr(jac, f))  # (*shape, n_unc)
        mask[f] = np.any(J != 0, axis=-1)
        lin = nominal[f][None] + np.moveaxis(J @ shifts.T, -1, 0)
        if np.any(np.abs(np.asarray(getattr(got, f)) - lin) > 1e-9 * (1.0 + np.abs(nominal[f]))):
            affine = False
    if not affine:
        mask = {f: np.ones(nominal[f].shape, dtype=bool) for f in LCS_FIELDS}
    varying = {f: tuple(zip(*np.nonzero(mask[f]), strict=True)) for f in LCS_FIELDS}
    return varying, affine


def select_solver(F0: np.ndarray, varying: tuple, *, count: bool = True):
    """`lcp.Auto` for this system's F: its zero pattern, and whether entries vary per sample.

    Entries that vary with the uncertain parameters are never taken as structural zeros, even
    where the nominal value is 0; blocks of F that do not vary are solved as a shared F, with
    their entries baked in where that gives the same numbers (`Auto(bake=True)`, docs/lcp.md).
    """
    mask = np.zeros(F0.shape, dtype=bool)
    for idx in varying:
        mask[idx] = True
    return lcp.Auto(count=count, bake=True).select(F0, varying=mask)


def make_spec(
    system: SDLCS,
    task: Task,
    events: str,
    solver=None,
    *,
    count: bool = True,
    contact: AbstractContactModel | None = None,
    rng: str = "threefry",
) -> RolloutSpec:
    """The static description of the rollouts (see the module docstring).

    The plan-specific arrays (inputs, planned modes, x0, constraint bounds) are not part of it:
    they are arguments of the compiled functions (`plan_arrays`), so plans of one system share
    one compilation.
    """
    check_choice("events", events, EVENTS)
    check_choice("rng", rng, RNGS)
    varying, _ = _varying_entries(system)
    const = system.nominal.as_dict()
    G, _, _, active = task.constraint_arrays()
    terminal = task.terminal_mask()
    event_mask = np.ones(G.shape[0], dtype=bool) if events == "all" else terminal
    contact = Exact() if contact is None else contact
    contact.validate(system.nc)
    if solver is None:  # chosen for the matrix the contact model's LCP has
        solver = select_solver(np.asarray(contact.matrix(const["F"])), varying["F"], count=count)
    names = system.uncertain
    return RolloutSpec(
        nx=system.nx,
        nu=system.nu,
        nc=system.nc,
        horizon=task.horizon,
        const=const,
        varying=varying,
        model=system.matrices,
        unc_names=names,
        unc_mean=np.array([system.params[p] for p in names]),
        unc_std=np.array([system.param_std[p] for p in names]),
        L0=psd_factor(task.Sigma0),
        Lw=psd_factor(system.W),
        Lv=psd_factor(system.V),
        G=G,
        active=active,
        events=event_mask,
        terminal=terminal,
        epsilon=task.epsilon,
        solver=solver,
        contact=contact,
        acting=acting_channels(const["C"], varying["C"]),
        rng=rng,
    )


def acting_channels(C0: np.ndarray, varying: tuple) -> np.ndarray:
    """(nc,) bool: the channels whose force enters the state update, a column of C nonzero
    (nominally, or varying with the parameters). The others are slacks (the friction cone's
    gamma): their realised mode is not one of motion, and a sticking LCP leaves it free."""
    acting = np.any(np.asarray(C0) != 0, axis=0)
    for _, j in varying:
        acting[j] = True
    return acting


def nominal_spec(spec: RolloutSpec) -> RolloutSpec:
    """The same rollouts without noise at the nominal parameters: the plan's replay.

    Every uncertain parameter sits at its mean (zero spread) and x0, w, v have no factor
    columns, so every lane of a block is the noise-free rollout of the plan; the dynamics,
    the LCP solver and the constraint counts are the verifier's own.
    """
    return dataclasses.replace(
        spec,
        unc_std=np.zeros_like(spec.unc_std),
        L0=np.zeros((spec.nx, 0)),
        Lw=np.zeros((spec.nx, 0)),
        Lv=np.zeros((spec.nc, 0)),
    )
