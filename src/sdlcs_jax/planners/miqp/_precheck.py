r"""Feasibility pre-check from Lemma 1 of the paper, before any solver runs.

Per step $k$ and channel $i$ (the constraint on $y_{k+1,i}$):

* **contact** needs the band $\zeta\psi \le \bar y \le \epsilon - \zeta\psi$ to be non-empty,
  $2\zeta\psi \le \epsilon$ (Lemma 1 (i): $\theta \ge 2(1 - \Phi(\epsilon / (2\psi)))$), and to
  meet the reachable range of $\bar y_{k+1,i}$ with $0 \le \lambda_{k+1,i} \le \lambda_{u,i}$;
* **no contact** needs $\bar y \ge \epsilon + \eta\psi$ with $\lambda_{k+1,i} = 0$ to be
  reachable (Lemma 1 (ii): $\theta \ge 1 - \Phi((\bar y - \epsilon)/\psi)$).

The reachable ranges come from interval arithmetic (`interval_bounds`), or from any tighter
valid bounds passed in. Where both modes are impossible at one (k, i) the whole problem is
infeasible, provably, without a solver.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.stats import norm

from ..._covariance import covariance_parts
from ..._lcs import SDLCS
from ..._task import Task
from ._coefficients import Coefficients, coefficients
from ._tighten import IntervalBounds, interval_bounds

__all__ = ["Diagnosis", "Finding", "precheck"]

MODES = ("contact", "no_contact")


@dataclasses.dataclass(frozen=True)
class Finding:
    """One impossible mode: at `step` (the constraint on y_{step+1}), `channel`, `mode`.

    Arguments:
        step: k (0-based; the constraint on $y_{k+1}$).
        channel: the contact channel's name.
        index: the channel's index.
        mode: "contact" or "no_contact".
        reason: "psi" (Lemma 1: the mode's band is empty for this psi) or "reach" (the band
            exists but the mean $\bar y$ cannot reach it).
        message: what is wrong and what would make the mode possible.
    """

    step: int
    channel: str
    index: int
    mode: str
    reason: str
    message: str

    def __str__(self) -> str:
        return self.message


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What the pre-check found.

    Arguments:
        findings: the impossible modes, in (step, channel) order.
        infeasible: True where some (k, i) has both modes impossible (the problem has no
            feasible point).
        forced: `(N, nc)` int8: 1 = only contact possible, 0 = only no contact, -1 = both
            possible (or, where `infeasible`, neither at some entries: see `conflicts`).
        conflicts: the (step, channel) pairs where both modes are impossible.
    """

    findings: tuple[Finding, ...]
    infeasible: bool
    forced: np.ndarray
    conflicts: tuple[tuple[int, str], ...]

    @property
    def messages(self) -> tuple[str, ...]:
        return tuple(f.message for f in self.findings)

    def summary(self, limit: int = 8) -> str:
        """A few lines for an error message: conflicts first, then the other findings."""
        conflict = set(self.conflicts)
        lines = [f"both modes impossible at step {k}, channel {ch}" for k, ch in self.conflicts]
        lines = lines[:limit]
        ranked = sorted(
            self.findings,
            key=lambda f: ((f.step, f.channel) not in conflict, f.reason != "psi"),
        )
        lines += [f.message for f in ranked[:limit]]
        if len(self.findings) > limit:
            lines.append(f"... and {len(self.findings) - limit} more impossible modes")
        return "\n".join(lines)

    def __bool__(self) -> bool:
        return bool(self.findings)


def _source(parts: dict[str, np.ndarray], k: int, i: int, lambda_u: float) -> str:
    """Which contribution dominates psi^2 at (k, i), in words."""
    values = {name: float(p[k, i]) for name, p in parts.items()}
    total = sum(values.values())
    if total <= 0:
        return "no uncertainty"
    name = max(values, key=values.__getitem__)
    share = values[name] / total
    label = {
        "F lambda_u": f"F lambda at lambda_u = {lambda_u:g}",
        "F lambda_u + h": f"the parameters' effect on F lambda + h (lambda_u = {lambda_u:g})",
        "V": "the additive noise V",
        "D Sigma_x D^T": "the state covariance (D Sigma_x D^T)",
    }[name]
    return label if share > 0.99 else f"{label} ({share:.0%} of psi^2)"


def _contact_fix(
    parts: dict[str, np.ndarray],
    k: int,
    i: int,
    psi_max: float,
    psi_now: float,
    task: Task,
    zeta: float,
    nc: int,
) -> str:
    """What would make the contact band non-empty: lambda_u, epsilon or Delta."""
    hints = [f"epsilon >= {2 * zeta * psi_now:.3g}"]
    lam_key = "F lambda_u" if "F lambda_u" in parts else "F lambda_u + h"
    lam_part = float(parts[lam_key][k, i])
    rest = psi_now**2 - lam_part
    lu = float(np.asarray(task.lambda_u)[i])
    if lam_key == "F lambda_u" and lam_part > 0 and rest < psi_max**2:
        # the F lambda_u part scales with lambda_u^2
        hints.insert(0, f"lambda_u <= {lu * np.sqrt((psi_max**2 - rest) / lam_part):.3g}")
    theta_needed = 2.0 * norm.sf(task.epsilon / (2.0 * psi_now))
    delta_needed = theta_needed * 2 * task.horizon * nc
    if delta_needed <= 0.5:
        hints.append(f"Delta >= {delta_needed:.3g}")
    return " or ".join(hints)


def precheck(
    system: SDLCS,
    task: Task,
    *,
    coef: Coefficients | None = None,
    bounds: IntervalBounds | None = None,
) -> Diagnosis:
    r"""Lemma 1 per (k, i): which contact modes are impossible, and why; no solver runs.

    Arguments:
        system, task: the problem.
        coef: the MIQPCC constants (default `coefficients(system, task)`).
        bounds: reachable ranges of $\bar y$ (default `interval_bounds`).

    Returns:
        A `Diagnosis`; `diagnosis.infeasible` is True where the problem provably has no
        feasible point.

    Example:
        >>> system, task = systems.get("cartpole_softwalls", 0.5, lambda_u=100.0)
        >>> precheck(system, task).infeasible
        True
    """
    coef = coefficients(system, task) if coef is None else coef
    bounds = interval_bounds(system, task, coef) if bounds is None else bounds
    parts = covariance_parts(system, task, coef.Sigma_x)
    N, nc = task.horizon, system.nc
    eps = task.epsilon
    zetas, etas = coef.comp_quantiles()  # per (k, i): a risk allocation may vary them
    names = system.contact_names
    lambda_u = np.asarray(task.lambda_u, dtype=np.float64)
    findings: list[Finding] = []
    forced = np.full((N, nc), -1, dtype=np.int8)
    conflicts: list[tuple[int, str]] = []
    tol = 1e-12
    for k in range(N):
        for i in range(nc):
            ps = float(coef.psi[k, i])
            zeta, eta = float(zetas[k, i]), float(etas[k, i])
            psi_max = eps / (2.0 * zeta)
            where = f"step {k}, channel {names[i]}"
            contact_ok = no_contact_ok = True
            if coef.contact == "paper" and 2.0 * zeta * ps > eps:
                contact_ok = False
                fix = _contact_fix(parts, k, i, psi_max, ps, task, zeta, nc)
                findings.append(
                    Finding(
                        k,
                        names[i],
                        i,
                        "contact",
                        "psi",
                        f"contact at {where} needs psi <= {psi_max:.3g} (epsilon / (2 zeta), "
                        f"zeta = {zeta:.3g}); have {ps:.3g} from "
                        f"{_source(parts, k, i, lambda_u[i])}; possible with {fix}",
                    )
                )
            elif bounds.y_lo_contact[k, i] > coef.contact_hi[k, i] + tol:
                contact_ok = False
                findings.append(
                    Finding(
                        k,
                        names[i],
                        i,
                        "contact",
                        "reach",
                        f"contact at {where} needs mean y <= {coef.contact_hi[k, i]:.3g} "
                        f"(epsilon - zeta psi); the smallest reachable is "
                        f"{bounds.y_lo_contact[k, i]:.3g}",
                    )
                )
            elif bounds.y_hi_contact[k, i] < coef.contact_lo[k, i] - tol:
                contact_ok = False
                findings.append(
                    Finding(
                        k,
                        names[i],
                        i,
                        "contact",
                        "reach",
                        f"contact at {where} needs mean y >= {coef.contact_lo[k, i]:.3g} "
                        f"(zeta psi); the largest reachable is {bounds.y_hi_contact[k, i]:.3g}",
                    )
                )
            need = float(coef.free_lo[k, i])
            if bounds.y_hi_free[k, i] < need - tol or need > coef.y_big[k, i]:
                no_contact_ok = False
                fixed = " (y is fixed by x0 at this step)" if k == 0 else ""
                findings.append(
                    Finding(
                        k,
                        names[i],
                        i,
                        "no_contact",
                        "reach",
                        f"no contact at {where} needs mean y >= {need:.3g} (epsilon + eta psi, "
                        f"eta = {eta:.3g}); the largest reachable with lambda = 0 is "
                        f"{bounds.y_hi_free[k, i]:.3g}{fixed}",
                    )
                )
            if not contact_ok and not no_contact_ok:
                conflicts.append((k, names[i]))
            elif not contact_ok:
                forced[k, i] = 0
            elif not no_contact_ok:
                forced[k, i] = 1
    return Diagnosis(tuple(findings), bool(conflicts), forced, tuple(conflicts))
