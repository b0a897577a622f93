r"""Contact models of the verifier: how the simulated "real" system resolves contact.

Every model turns the step's LCP data $(F, q)$ into the LCP a solver sees, solves it with an
`sdlcs_jax.lcp` solver, and returns $\lambda$ with the physical gap $y = q + F\lambda$:

- `Exact()` (default): $0 \le \lambda \perp q + F\lambda \ge 0$, the paper's model.
- `Margin(m)`: $0 \le \lambda \perp y - m \ge 0$ (per channel): contact acts within $m$ of the
  surface, as the contact margin of Bullet or ODE. $m = \epsilon$ is the simulator that
  matches the planner's epsilon band. Solved as the LCP $(F, q - m)$.
- `Regularised(cfm)`: $0 \le \lambda \perp q + (F + \mathrm{cfm}\, I)\lambda \ge 0$, ODE's and
  Bullet's constraint-force mixing; the gap $y = q + F\lambda$ may be negative (penetration
  $\mathrm{cfm}\,\lambda$).

The models are immutable, vmappable configuration (`equinox.Module` with static fields), used
inside the rollout's `lax.scan` exactly as a solver is: `init(solver, F)` once per block,
`compute(solver, state, q)` per step, elementwise over the batch (axes after the channel
axes). A channel whose parameter is zero is left untouched, so `Margin(0)` and
`Regularised(0)` are `Exact()` bit for bit. `parse` reads the CLI spelling.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import numpy as np

from ..lcp import AbstractLCPSolver, Solution


class AbstractContactModel(eqx.Module):
    """How contact is resolved; subclasses override `matrix`, `shift` and `gap`."""

    @property
    def name(self) -> str:
        """The model in the CLI's spelling: `exact`, `margin:M`, `regularised:CFM`."""
        raise NotImplementedError

    @property
    def is_exact(self) -> bool:
        """Whether the model is the exact LCP (the verdict CI checks)."""
        return False

    def validate(self, nc: int, where: str = "contact_model") -> None:
        """Raise `ValueError` unless the model fits a system with `nc` contact channels."""

    def matrix(self, F: Any) -> Any:
        """The LCP matrix the solver sees, from F of shape (n, n, *batch) (numpy or JAX)."""
        return F

    def shift(self, q: Any) -> Any:
        """The LCP vector the solver sees, from q of shape (n, *batch)."""
        return q

    def gap(self, y: Any, lam: Any) -> Any:
        r"""The physical gap $q + F\lambda$ from the solver's `y` (of the model's LCP)."""
        return y

    def init(self, solver: AbstractLCPSolver, F: Any) -> Any:
        """`solver.init` of the model's matrix (once per F)."""
        return solver.init(self.matrix(F))

    def compute(self, solver: AbstractLCPSolver, state: Any, q: Any) -> Solution:
        """Solve the model's LCP; the `Solution`'s `y` is the physical gap."""
        sol = solver.compute(state, self.shift(q))
        return Solution(sol.lam, self.gap(sol.y, sol.lam), sol.result, sol.stats)


class Exact(AbstractContactModel):
    r"""The exact LCP $0 \le \lambda \perp q + F\lambda \ge 0$ (the default; the paper's)."""

    @property
    def name(self) -> str:
        return "exact"

    @property
    def is_exact(self) -> bool:
        return True


class Margin(AbstractContactModel):
    r"""Contact within `m` of the surface: $0 \le \lambda \perp y - m \ge 0$, per channel.

    Arguments:
        m: one margin for every channel, or a tuple with one per channel (>= 0, finite).
    """

    m: tuple[float, ...] = eqx.field(static=True)

    def __init__(self, m: float | tuple[float, ...] | list[float]):
        values = tuple(m) if isinstance(m, (tuple, list)) else (m,)
        out = []
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"Margin: m: expected a number >= 0, got {v!r}")
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Margin: m: expected a finite number >= 0, got {v!r}")
            out.append(float(v))
        if not out:
            raise ValueError("Margin: m: expected a number or one per channel, got none")
        self.m = tuple(out)

    @property
    def name(self) -> str:
        return "margin:" + ",".join(f"{v:g}" for v in self.m)

    @property
    def is_exact(self) -> bool:
        return not any(self.m)

    def validate(self, nc: int, where: str = "contact_model") -> None:
        if len(self.m) not in (1, nc):
            raise ValueError(
                f"{where}: margin: expected one value or one per contact channel ({nc}), "
                f"got {len(self.m)}"
            )

    def _per_channel(self, n: int) -> tuple[float, ...]:
        self.validate(n)
        return self.m * n if len(self.m) == 1 else self.m

    def _column(self, like: Any, values: list[float]) -> np.ndarray:
        """`values` (one per channel) shaped to broadcast against `like` (n, *batch)."""
        return np.asarray(values, dtype=np.float64).reshape((-1,) + (1,) * (like.ndim - 1))

    # One elementwise operation over the whole (n, *batch) array, not a slice and a
    # re-stack per channel: in the compiled rollout a concatenate inside a loop fusion is
    # emitted element by element (an index select per element), which took 11-13 % of the
    # sliding box's throughput. A channel without a margin gets the identity of IEEE
    # arithmetic, so its values stay bit for bit: q - (+0.0) = q and y + (-0.0) = y, signed
    # zeros and NaN included (y + (+0.0) would turn -0.0 into +0.0).

    def shift(self, q: Any) -> Any:
        m = self._per_channel(q.shape[0])
        if not any(m):
            return q
        return q - self._column(q, list(m))

    def gap(self, y: Any, lam: Any) -> Any:
        m = self._per_channel(y.shape[0])
        if not any(m):
            return y
        return y + self._column(y, [v if v else -0.0 for v in m])


class Regularised(AbstractContactModel):
    r"""Constraint-force mixing: the LCP $(F + \mathrm{cfm}\, I, q)$; gap $y - \mathrm{cfm}\lambda$.

    Arguments:
        cfm: the regularisation (>= 0, finite; in the units of F).
    """

    cfm: float = eqx.field(static=True)

    def __init__(self, cfm: float):
        if isinstance(cfm, bool) or not isinstance(cfm, (int, float, np.floating, np.integer)):
            raise ValueError(f"Regularised: cfm: expected a number >= 0, got {cfm!r}")
        if not (np.isfinite(cfm) and cfm >= 0):
            raise ValueError(f"Regularised: cfm: expected a finite number >= 0, got {cfm!r}")
        self.cfm = float(cfm)

    @property
    def name(self) -> str:
        return f"regularised:{self.cfm:g}"

    @property
    def is_exact(self) -> bool:
        return self.cfm == 0

    def matrix(self, F: Any) -> Any:
        if not self.cfm:
            return F
        n = F.shape[0]
        eye = np.eye(n).reshape((n, n) + (1,) * (F.ndim - 2))
        return F + self.cfm * eye

    def gap(self, y: Any, lam: Any) -> Any:
        return y - self.cfm * lam if self.cfm else y


#: The spellings `parse` parses (for help texts and errors).
FORMS = ("exact", "margin:M", "margin:M1,M2,...", "regularised:CFM")


def parse(spec: str | AbstractContactModel | None) -> AbstractContactModel:
    """The contact model named by `spec`: `exact`, `margin:M[,M2,...]` or `regularised:CFM`.

    A model object is returned as it is; None is `Exact()`. Errors name the expected forms.
    """
    if spec is None:
        return Exact()
    if isinstance(spec, AbstractContactModel):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"contact_model: expected one of {FORMS} or a contact model, got {spec!r}")
    kind, sep, arg = spec.strip().partition(":")
    kind = kind.strip().lower()
    if kind == "exact" and not sep:
        return Exact()
    if kind in ("margin", "regularised", "regularized") and sep and arg.strip():
        try:
            values = [float(a) for a in arg.split(",")]
        except ValueError:
            raise ValueError(
                f"contact_model: {spec!r}: expected numbers after '{kind}:', e.g. "
                f"{'margin:0.0015' if kind == 'margin' else 'regularised:1e-4'}"
            ) from None
        if kind == "margin":
            return Margin(tuple(values))
        if len(values) != 1:
            raise ValueError(f"contact_model: {spec!r}: regularised takes one cfm value")
        return Regularised(values[0])
    raise ValueError(
        f"contact_model: expected one of {FORMS} (e.g. margin:0.0015, "
        f"regularised:1e-4), got {spec!r}"
    )


__all__ = [
    "AbstractContactModel",
    "FORMS",
    "Exact",
    "Margin",
    "Regularised",
    "parse",
]
