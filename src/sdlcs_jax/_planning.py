"""Deprecated home of `make_plan`: it lives in `sdlcs_jax.planners` (re-exported here)."""

from ._options import METHODS as PLANNING_METHODS  # noqa: F401
from .planners import make_plan as make_plan  # noqa: F401
