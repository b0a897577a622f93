r"""Deprecated: the MIQPCC planner lives in `sdlcs_jax.planners` (`MIQPCC`, `plan_miqpcc`,
`plan_nominal`, the covariance model) and `sdlcs_jax.planners.miqp` (its layers); the paper's
chained plans in `sdlcs_jax.paper`. Every old name is re-exported here (`psi` is
`sdlcs_jax.planners.y_std`).

>>> from sdlcs_jax import systems
>>> from sdlcs_jax.plan import plan_miqpcc
>>> system, task = systems.get("cartpole_softwalls", delta=0.1)
>>> plan = plan_miqpcc(system, task)
"""

import warnings

from .._options import CONTACT_FORMS as CONTACT_FORMS
from .._options import SIGMA_X_MODES as SIGMA_X_MODES
from ..paper import paper_plans as paper_plans
from ..planners import covariance_parts as covariance_parts
from ..planners import plan_miqpcc as plan_miqpcc
from ..planners import plan_nominal as plan_nominal
from ..planners import propagate_covariance as propagate_covariance
from ..planners import propagate_covariance_along_modes as propagate_covariance_along_modes
from ..planners import sigma_cl as sigma_cl
from ..planners import sigma_y as sigma_y
from ..planners import y_std as psi
from ..planners.miqp import MIQP_SOLVERS as MIQP_SOLVERS
from ..planners.miqp import Coefficients as Coefficients
from ..planners.miqp import Diagnosis as Diagnosis
from ..planners.miqp import Finding as Finding
from ..planners.miqp import Handles as Handles
from ..planners.miqp import IntervalBounds as IntervalBounds
from ..planners.miqp import RiskMultipliers as RiskMultipliers
from ..planners.miqp import SolveInfo as SolveInfo
from ..planners.miqp import build as build
from ..planners.miqp import coefficients as coefficients
from ..planners.miqp import constraint_violation as constraint_violation
from ..planners.miqp import interval_bounds as interval_bounds
from ..planners.miqp import polish as polish
from ..planners.miqp import precheck as precheck
from ..planners.miqp import relative_gap as relative_gap
from ..planners.miqp import retrieve as retrieve
from ..planners.miqp import risk_multipliers as risk_multipliers
from ..planners.miqp import solve as solve
from ..planners.miqp import tighten as tighten
from ..planners.miqp import with_cost_cutoff as with_cost_cutoff

__all__ = [
    "CONTACT_FORMS",
    "Coefficients",
    "Diagnosis",
    "Finding",
    "Handles",
    "IntervalBounds",
    "MIQP_SOLVERS",
    "RiskMultipliers",
    "SIGMA_X_MODES",
    "SolveInfo",
    "build",
    "coefficients",
    "constraint_violation",
    "covariance_parts",
    "interval_bounds",
    "paper_plans",
    "plan_miqpcc",
    "plan_nominal",
    "polish",
    "precheck",
    "propagate_covariance",
    "propagate_covariance_along_modes",
    "psi",
    "relative_gap",
    "retrieve",
    "risk_multipliers",
    "sigma_cl",
    "sigma_y",
    "solve",
    "tighten",
    "with_cost_cutoff",
]

warnings.warn(
    "sdlcs_jax.plan is deprecated: import from sdlcs_jax.planners "
    "(the MIQP layers: sdlcs_jax.planners.miqp; paper_plans: sdlcs_jax.paper)",
    DeprecationWarning,
    stacklevel=2,
)
