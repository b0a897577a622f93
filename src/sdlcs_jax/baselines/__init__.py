"""Deprecated: the baselines are planners in `sdlcs_jax.planners` (`ERM`, `CCC`, `plan_erm`,
`plan_ccc`, `residuals`, `erm_expectation`) and their runs for the paper's table are in
`sdlcs_jax.paper` (`benchmark_plans`, `replay_check`, ...). Re-exported here.

>>> from sdlcs_jax import systems
>>> from sdlcs_jax.baselines import plan_erm
>>> system, task = systems.get("cartpole_softwalls", horizon=8)
>>> plan = plan_erm(system, task, beta=1e3)
"""

import warnings

from ..paper import PAPER_BETAS as PAPER_BETAS
from ..paper import BaselineRun as BaselineRun
from ..paper import ReplayCheck as ReplayCheck
from ..paper import benchmark_plans as benchmark_plans
from ..paper import format_table as format_table
from ..paper import replay_check as replay_check
from ..planners import COMP_TOL as COMP_TOL
from ..planners import erm_expectation as erm_expectation
from ..planners import plan_ccc as plan_ccc
from ..planners import plan_erm as plan_erm
from ..planners import residuals as residuals

__all__ = [
    "COMP_TOL",
    "PAPER_BETAS",
    "BaselineRun",
    "ReplayCheck",
    "benchmark_plans",
    "erm_expectation",
    "format_table",
    "plan_ccc",
    "plan_erm",
    "replay_check",
    "residuals",
]

warnings.warn(
    "sdlcs_jax.baselines is deprecated: import from sdlcs_jax.planners "
    "(ERM, CCC, plan_erm, plan_ccc) and sdlcs_jax.paper (the baseline runs)",
    DeprecationWarning,
    stacklevel=2,
)
