"""A deterministic reference simulator: one rollout, the exact LCP solved at every step (numpy)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np

from ._lcs import CONTACT_TOL as CONTACT_TOL
from ._lcs import SDLCS
from ._lcs import contact_modes as contact_modes  # re-exported: its home is the model
from .lcp import numpy_lemke


class Trajectory(NamedTuple):
    """One simulated rollout."""

    x: np.ndarray  # (N+1, nx)
    lam: np.ndarray  # (N, nc): lambda_{k+1}
    y: np.ndarray  # (N, nc): y_{k+1}
    contact: np.ndarray  # (N, nc) bool
    ok: bool  # every LCP solved


def simulate(
    system: SDLCS,
    x0,
    u,
    *,
    params: Mapping[str, float] | None = None,
    w=None,
    v=None,
    epsilon: float = 0.0,
    contact_model=None,
    policy: Callable[[int, np.ndarray], np.ndarray] | None = None,
) -> Trajectory:
    """Roll the system forward from `x0` under inputs `u` (N x nu), one exact LCP per step.

    Arguments:
        system: the SDLCS; its matrices at `params` (default nominal) are used.
        x0: initial state.
        u: inputs u_0..u_{N-1}.
        w, v: optional additive noise sequences (N x nx, N x nc).
        epsilon: the contact-mode threshold of `contact_modes`.
        contact_model: how contact is resolved (`sdlcs_jax.contact`; default exact); `y` is
            the physical gap.
        policy: `(k, x_k) -> u_k` in place of `u[k]` (a feedback policy: `simulate_policy`);
            `u` then only gives the horizon.
    """
    from .contact import parse

    model = parse(contact_model)
    model.validate(system.nc, "simulate: contact_model")
    m = system.matrices(params).as_dict()
    F = np.asarray(model.matrix(m["F"]))
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    if u.shape[1] != system.nu and u.shape[0] == system.nu:
        u = u.T
    N = u.shape[0]
    if u.shape != (N, system.nu):
        raise ValueError(f"simulate: u: expected shape (N, {system.nu}), got {u.shape}")
    w = np.zeros((N, system.nx)) if w is None else np.asarray(w, dtype=np.float64)
    v = np.zeros((N, system.nc)) if v is None else np.asarray(v, dtype=np.float64)
    x = np.zeros((N + 1, system.nx))
    x[0] = np.asarray(x0, dtype=np.float64)
    lam = np.zeros((N, system.nc))
    y = np.zeros((N, system.nc))
    ok = True
    for k in range(N):
        uk = u[k] if policy is None else policy(k, x[k])
        q = m["D"] @ x[k] + m["E"] @ uk + m["h"] + v[k]
        lam[k], yk, status, _ = numpy_lemke(F, np.asarray(model.shift(q)))
        y[k] = model.gap(yk, lam[k])
        ok &= status == "success"  # numpy_lemke's status of a solved LCP
        x[k + 1] = m["A"] @ x[k] + m["B"] @ uk + m["C"] @ lam[k] + m["g"] + w[k]
    return Trajectory(x, lam, y, contact_modes(y, epsilon), bool(ok))
