r"""Risk allocation as data: the risk of every chance constraint of the MIQPCC, per step.

The paper splits its joint risk $\Delta$ uniformly by Boole's inequality: every state row $l$
gets its stated risk $r_l$ at every step it applies at, every complementarity chance
constraint $\theta = \Delta / (2 N n_c)$. A `RiskAllocation` gives instead one risk per
(state row, step) and one per (complementarity channel, step), and optionally a back-off per
(state row, step) that replaces the Gaussian back-off $\Phi^{-1}(1 - r_{l,k})\kappa_{l,k}$:
the planned mean then keeps $a_l^\top \bar x_k \le b_l - \text{backoff}_{l,k}$.

`RiskAllocation.uniform` is the paper's split; `MIQPSettings(allocation=None)` (the default)
builds exactly the paper's problem, and so does the uniform allocation (bit for bit).

Validation (`RiskAllocation.check`): the shapes `(L, N+1)` and `(N, n_c)`, risks in
$[0, 0.5]$, zero where a row does not apply, positive where it does, complementarity risks in
$(0, 0.5]$, finite back-offs (zero where a row does not apply), and the Boole sum of all
risks at most $\Delta$ (the paper's own uniform split is exempt: on the benchmark tasks it
sums to slightly more than $\Delta$, e.g. 0.5125 at $\Delta = 0.5$). Back-offs need no sum:
a plan with calibrated back-offs promises nothing by Boole; its guarantee is its certificate
(`sdlcs_jax.certify`).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

__all__ = ["RiskAllocation"]

# the Boole sum may exceed Delta by rounding only
_SUM_TOL = 1e-12


@dataclasses.dataclass(frozen=True, eq=False)
class RiskAllocation:
    r"""Risks per (state row, step) and per (complementarity channel, step), and back-offs.

    Arguments:
        state: `(L, N+1)` risk $r_{l,k}$ of row $l$ at step $k$ (0 where the row does not
            apply).
        comp: `(N, n_c)` risk $\theta_{k,i}$ of the complementarity chance constraint of
            channel $i$ at step $k+1$ (the contact mode's two sides get $\theta/2$ each).
        backoffs: `(L, N+1)` or None; where given, the planned mean keeps
            $a_l^\top\bar x_k \le b_l - \text{backoff}_{l,k}$ in place of the Gaussian
            $b_l - \Phi^{-1}(1 - r_{l,k})\kappa_{l,k}$ (0 where the row does not apply).
    """

    state: np.ndarray
    comp: np.ndarray
    backoffs: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "state", _frozen(self.state))
        object.__setattr__(self, "comp", _frozen(self.comp))
        if self.backoffs is not None:
            object.__setattr__(self, "backoffs", _frozen(self.backoffs))

    @classmethod
    def uniform(cls, task, nc: int) -> RiskAllocation:
        """The paper's split: $r_l$ at every step row $l$ applies at, $\\theta$ everywhere."""
        _, _, risk, active = task.constraint_arrays()
        state = np.where(active, risk[:, None], 0.0)
        comp = np.full((task.horizon, nc), task.comp_risk(nc))
        return cls(state, comp)

    @property
    def total(self) -> float:
        """The Boole sum of all risks (state and complementarity)."""
        return float(np.sum(self.state) + np.sum(self.comp))

    def is_uniform(self, task, nc: int) -> bool:
        """Exactly the paper's split, without back-offs (then nothing is recorded)."""
        return self.backoffs is None and self.has_uniform_risks(task, nc)

    def has_uniform_risks(self, task, nc: int) -> bool:
        """The paper's risks (back-offs aside)."""
        u = RiskAllocation.uniform(task, nc)
        return (
            self.state.shape == u.state.shape
            and self.comp.shape == u.comp.shape
            and bool(np.array_equal(self.state, u.state) and np.array_equal(self.comp, u.comp))
        )

    def with_backoffs(self, backoffs: np.ndarray | None) -> RiskAllocation:
        return RiskAllocation(self.state, self.comp, backoffs)

    def check(self, task, nc: int, owner: str = "risk_allocation") -> None:
        """Raise `ValueError` naming `<owner>.<field>` unless this allocation fits `task`."""
        _, _, _, active = task.constraint_arrays()
        L, N = active.shape[0], task.horizon
        for name, value, shape in (
            ("state", self.state, (L, N + 1)),
            ("comp", self.comp, (N, nc)),
            ("backoffs", self.backoffs, (L, N + 1)),
        ):
            if value is None:
                continue
            if value.shape != shape:
                raise ValueError(f"{owner}.{name}: expected shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{owner}.{name}: entries must be finite")
        names = task.constraint_names
        for l, k in np.argwhere(~active & (self.state != 0)):
            raise ValueError(
                f"{owner}.state[{l}][{k}]: row {names[l]!r} does not apply at step {k}: "
                f"expected 0, got {self.state[l, k]!r}"
            )
        for l, k in np.argwhere(active & ~((self.state > 0) & (self.state <= 0.5))):
            raise ValueError(
                f"{owner}.state[{l}][{k}]: expected a risk in (0, 0.5], got {self.state[l, k]!r}"
            )
        for k, i in np.argwhere(~((self.comp > 0) & (self.comp <= 0.5))):
            raise ValueError(
                f"{owner}.comp[{k}][{i}]: expected a risk in (0, 0.5], got {self.comp[k, i]!r}"
            )
        if self.backoffs is not None:
            for l, k in np.argwhere(~active & (self.backoffs != 0)):
                raise ValueError(
                    f"{owner}.backoffs[{l}][{k}]: row {names[l]!r} does not apply at step "
                    f"{k}: expected 0, got {self.backoffs[l, k]!r}"
                )
        if not self.has_uniform_risks(task, nc) and self.total > task.delta * (1 + _SUM_TOL):
            raise ValueError(
                f"{owner}: the risks sum to {self.total:.6g} > Delta = {task.delta:g} "
                "(Boole's inequality needs sum <= Delta)"
            )

    def digest(self) -> str:
        h = hashlib.sha256()
        for a in (self.state, self.comp, self.backoffs):
            h.update(b"-" if a is None else a.tobytes() + str(a.shape).encode())
        return h.hexdigest()

    def __eq__(self, other) -> bool:
        return isinstance(other, RiskAllocation) and self.digest() == other.digest()

    def __hash__(self) -> int:
        return hash(self.digest())

    def to_dict(self) -> dict:
        out = {"state": self.state.tolist(), "comp": self.comp.tolist()}
        if self.backoffs is not None:
            out["backoffs"] = self.backoffs.tolist()
        return out


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr
