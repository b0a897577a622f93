r"""What one MIQP solve carries over its stages: the best incumbent and the best dual bound.

A solve runs up to two solver stages (a short first solve, then a solve from its incumbent
with a cost cutoff; `_strategy`). Both solve the same MIQP: the cutoff and the big-M it
tightens keep every optimum, so a dual bound proven by an earlier stage is still a lower
bound on the optimum of the later one, and an earlier incumbent is still a feasible point.
The second stage starts its search afresh, so its own bound can stay below the first
stage's for a while (measured on the sliding box, N = 6: 0.20-0.25 in the second stage's
first 1.5 s against 0.27 at the end of the first) or end below it (a time limit). `Carried`
keeps the best of both:

* `report`: each progress call passed on carries the best incumbent known (the first point,
  an earlier stage's polished point, SCIP's current incumbent; `Progress.incumbent` is inf,
  `Progress.has_incumbent` False, only where none exists yet) and the best bound known, in
  the planner's clock (seconds since the solve began, over all stages);
* `verdict`: the plan's gap against the best bound, and its status by the rule of the
  returned point: "optimal" only where that gap proves `mip_gap` ("gap_unverified" where
  the solver said optimal and it does not), and "optimal" too where a stage stopped at a
  limit but the carried bound proves the gap.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from ._scip import Progress, scip_finite
from ._solvers import UNVERIFIED, SolveInfo, relative_gap

__all__ = ["Carried"]


class Carried:
    """The best incumbent and dual bound over the stages of one solve (see the module)."""

    def __init__(self, progress: Callable[[Progress], None] | None, start: float | None = None):
        self.progress = progress
        self.start = time.perf_counter() if start is None else start
        self.incumbent = math.inf
        self.bound = -math.inf
        #: the index of the stage whose bound is `bound` (None: no stage had one)
        self.bound_stage: int | None = None
        self._stages = 0
        #: the best incumbent and bound passed on so far (progress only; not the verdict's)
        self._shown = [math.inf, -math.inf]

    def point(self, cost: float) -> None:
        """A feasible point of cost `cost` is known (the first point, a stage's point)."""
        if math.isfinite(cost):
            self.incumbent = min(self.incumbent, float(cost))

    def stage(self, info: SolveInfo) -> None:
        """A solver stage ended with `info` (its dual bound, where it has one, is kept if
        better)."""
        bound = None if info.dual_bound is None else scip_finite(info.dual_bound)
        if bound is not None and math.isfinite(bound):
            if bound > self.bound:
                self.bound, self.bound_stage = float(bound), self._stages
        self._stages += 1

    def report(self, p: Progress) -> None:
        """Pass `p` on with the carried incumbent and bound (a no-op without `progress`)."""
        if self.progress is None:
            return
        # what was shown stays shown: SCIP's bound and incumbent at a call are valid too
        incumbent = self._shown[0] = min(p.incumbent, self.incumbent, self._shown[0])
        bound = self._shown[1] = max(p.bound, self.bound, self._shown[1])
        gap = relative_gap(incumbent, bound) if math.isfinite(incumbent) else math.inf
        self.progress(Progress(time.perf_counter() - self.start, incumbent, bound, gap))

    def callback(self) -> Callable[[Progress], None] | None:
        """`report` where there is a `progress` to call, else None (no event work)."""
        return None if self.progress is None else self.report

    def verdict(self, objective: float, info: SolveInfo, mip_gap: float) -> tuple[float, str]:
        """`(gap, status)` of the returned point (cost `objective`), the last stage's `info`.

        Without any stage's bound: the last stage's gap and status (a solver that reports no
        bound, e.g. Gurobi through cvxpy, gives its own gap).
        """
        if not math.isfinite(self.bound):
            return info.gap, info.status
        gap = relative_gap(objective, max(min(self.bound, objective), 0.0))
        if gap <= mip_gap:
            return gap, "optimal"
        return gap, UNVERIFIED if info.status == "optimal" else info.status
