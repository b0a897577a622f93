"""cvxpy's SCIP interface plus a start solution (cvxpy's own SCIP interface ignores warm starts).

cvxpy runs a `Solver` instance as a custom solver when its name differs from the built-in
ones; this subclass adds one step to cvxpy's `SCIP.solve_via_data`: the values of the
problem's variables (set by the caller before `solve`) become a SCIP partial solution, which
SCIP completes (the auxiliary cone variables) and uses as its first incumbent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from cvxpy.reductions.solvers import utilities
from cvxpy.reductions.solvers.conic_solvers.scip_conif import SCIP

NAME = "SDLCS_SCIP_WARM"


class WarmSCIP(SCIP):
    """SCIP through cvxpy, with the current variable values as a start solution.

    `last_model` keeps the PySCIPOpt model of the latest solve: cvxpy raises `SolverError`
    when SCIP stops at a limit without a solution, and the model still says why.
    """

    last_model = None

    def name(self) -> str:
        return NAME

    def apply(self, problem):
        data, inv_data = super().apply(problem)
        data["init_value"] = utilities.stack_vals(problem.variables, np.nan)
        return data, inv_data

    def solve_via_data(
        self,
        data: dict[str, Any],
        warm_start: bool,
        verbose: bool,
        solver_opts: dict[str, Any],
        solver_cache: dict | None = None,
    ):
        from pyscipopt import SCIP_PARAMEMPHASIS, SCIP_PARAMSETTING
        from pyscipopt.scip import Model

        solver_opts = dict(solver_opts)
        emphasis = solver_opts.pop("scip_emphasis", None)
        heuristics = solver_opts.pop("scip_heuristics", None)
        model = Model()
        model.redirectOutput()
        A, b, c, dims = self._define_data(data)
        variables = self._create_variables(model, data, c)
        constraints = self._add_constraints(model, variables, A, b, dims)
        if emphasis is not None:
            model.setEmphasis(getattr(SCIP_PARAMEMPHASIS, emphasis.upper()))
        if heuristics is not None:
            model.setHeuristics(getattr(SCIP_PARAMSETTING, heuristics.upper()))
        self._set_params(model, verbose, solver_opts, data, dims)
        init = np.asarray(data.get("init_value", ()), dtype=np.float64)
        if warm_start and init.size and np.any(np.isfinite(init)):
            sol = model.createPartialSol()
            for var, value in zip(variables, init, strict=False):
                if np.isfinite(value):
                    model.setSolVal(sol, var, float(value))
            model.addSol(sol)
        self.last_model = model
        return self._solve(model, variables, constraints, data, dims)
