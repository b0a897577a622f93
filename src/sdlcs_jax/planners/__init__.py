r"""Every planning method side by side, behind one interface: a planner holds its settings
(validated when made) and `planner.plan(system, task)` returns a `Plan`.

* `MIQPCC`: the paper's chance-constrained MIQP (cvxpy, SCIP by default);
* `Nominal`: the same MIQP without uncertainty (the noise-free contact-implicit plan);
* `ERM`, `CCC`: the paper's baselines, NLPs solved with IPOPT (optional extra `baselines`).

`make_plan(system, task, planner)` (or a method's name and its options) is the one entry;
`plan_miqpcc`, `plan_nominal`, `plan_erm` and `plan_ccc` take a planner's settings as
keywords. The covariance model every planner uses is here too (`propagate_covariance`,
`sigma_y`, ...). Importing this package loads neither cvxpy nor CasADi; the MIQP layers
(`build`, `solve`, `precheck`, ...) are `sdlcs_jax.planners.miqp`, the NLP's
`sdlcs_jax.planners.nlp`.

>>> from sdlcs_jax import systems
>>> from sdlcs_jax.planners import MIQPCC, make_plan
>>> system, task = systems.get("cartpole_softwalls", delta=0.1)
>>> plan = make_plan(system, task, MIQPCC(time_limit=60, contact="lcp"))
"""

import importlib

from .._covariance import covariance_parts as covariance_parts
from .._covariance import propagate_covariance as propagate_covariance
from .._covariance import propagate_covariance_along_modes as propagate_covariance_along_modes
from .._covariance import sigma_cl as sigma_cl
from .._covariance import sigma_y as sigma_y
from .._covariance import y_std as y_std
from ._baselines import CCC as CCC
from ._baselines import ERM as ERM
from ._baselines import NLPSettings as NLPSettings
from ._baselines import plan_ccc as plan_ccc
from ._baselines import plan_erm as plan_erm
from ._interface import AbstractPlanner as AbstractPlanner
from ._miqpcc import MIQPCC as MIQPCC
from ._miqpcc import MIQPSettings as MIQPSettings
from ._miqpcc import Nominal as Nominal
from ._miqpcc import plan_miqpcc as plan_miqpcc
from ._miqpcc import plan_nominal as plan_nominal
from ._registry import PLANNERS as PLANNERS
from ._registry import make_plan as make_plan
from ._registry import planner_for as planner_for
from .nlp import COMP_TOL as COMP_TOL
from .nlp import erm_expectation as erm_expectation
from .nlp import residuals as residuals

#: Names loaded on first use, with cvxpy: the MIQP layers and the feasibility pre-check.
_MIQP_NAMES = ("Diagnosis", "Finding", "precheck")


def __getattr__(name: str):
    if name == "miqp":
        return importlib.import_module(".miqp", __name__)
    if name in _MIQP_NAMES:
        return getattr(importlib.import_module(".miqp", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
