r"""The MIQP planners' layers (cvxpy), for those who build on them: the deterministic
equivalent (`coefficients`), the Lemma-1 pre-check, bound tightening, the cvxpy problem
(`build`), the solver adapter (`solve`), the point (`read_point`, `polish`, `retrieve`),
the strategy that runs them (`solve_miqp`) and the race's worker processes
(`race_processes`, `shutdown_race_workers`; `MIQPSettings.race`).

>>> from sdlcs_jax import systems
>>> from sdlcs_jax.planners import miqp
>>> system, task = systems.get("cartpole_softwalls", delta=0.1)
>>> problem, handles = miqp.build(system, task, miqp.coefficients(system, task))
"""

from ._build import Handles as Handles
from ._build import build as build
from ._coefficients import Coefficients as Coefficients
from ._coefficients import RiskMultipliers as RiskMultipliers
from ._coefficients import coefficients as coefficients
from ._coefficients import risk_multipliers as risk_multipliers
from ._coefficients import with_cost_cutoff as with_cost_cutoff
from ._point import SolvedPoint as SolvedPoint
from ._point import check_point as check_point
from ._point import constraint_violation as constraint_violation
from ._point import polish as polish
from ._point import read_point as read_point
from ._point import retrieve as retrieve
from ._precheck import Diagnosis as Diagnosis
from ._precheck import Finding as Finding
from ._precheck import precheck as precheck
from ._race import race_processes as race_processes
from ._race import shutdown_race_workers as shutdown_race_workers
from ._record import SolveStats as SolveStats
from ._record import Stage as Stage
from ._replan import solve_along_modes as solve_along_modes
from ._replan import solve_with_feedback as solve_with_feedback
from ._scip import Progress as Progress
from ._solvers import MIQP_SOLVERS as MIQP_SOLVERS
from ._solvers import SolveInfo as SolveInfo
from ._solvers import check_solver as check_solver
from ._solvers import raise_if_interrupted as raise_if_interrupted
from ._solvers import relative_gap as relative_gap
from ._solvers import solve as solve
from ._strategy import backed_off as backed_off
from ._strategy import solve_miqp as solve_miqp
from ._tighten import IntervalBounds as IntervalBounds
from ._tighten import TightenStats as TightenStats
from ._tighten import interval_bounds as interval_bounds
from ._tighten import tighten as tighten
