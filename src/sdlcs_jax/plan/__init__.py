r"""The paper's MIQPCC planner (cvxpy) and its pieces.

>>> from sdlcs_jax import systems
>>> from sdlcs_jax.plan import plan_miqpcc
>>> system, task = systems.get("cartpole_softwalls", delta=0.1)
>>> plan = plan_miqpcc(system, task)
"""

from ._coefficients import CONTACT_FORMS as CONTACT_FORMS
from ._coefficients import Coefficients as Coefficients
from ._coefficients import coefficients as coefficients
from ._coefficients import with_cost_cutoff as with_cost_cutoff
from ._miqpcc import MIQP_SOLVERS as MIQP_SOLVERS
from ._miqpcc import SIGMA_X_MODES as SIGMA_X_MODES
from ._miqpcc import Handles as Handles
from ._miqpcc import SolveInfo as SolveInfo
from ._miqpcc import build as build
from ._miqpcc import constraint_violation as constraint_violation
from ._miqpcc import plan_miqpcc as plan_miqpcc
from ._miqpcc import plan_nominal as plan_nominal
from ._miqpcc import polish as polish
from ._miqpcc import relative_gap as relative_gap
from ._miqpcc import retrieve as retrieve
from ._miqpcc import solve as solve
from ._paper import paper_plans as paper_plans
from ._precheck import Diagnosis as Diagnosis
from ._precheck import Finding as Finding
from ._precheck import precheck as precheck
from ._propagate import RiskMultipliers as RiskMultipliers
from ._propagate import covariance_parts as covariance_parts
from ._propagate import propagate_covariance as propagate_covariance
from ._propagate import (
    propagate_covariance_along_modes as propagate_covariance_along_modes,
)
from ._propagate import psi as psi
from ._propagate import risk_multipliers as risk_multipliers
from ._propagate import sigma_cl as sigma_cl
from ._propagate import sigma_y as sigma_y
from ._tighten import IntervalBounds as IntervalBounds
from ._tighten import interval_bounds as interval_bounds
from ._tighten import tighten as tighten
