"""Deprecated home of `make_plan`: it lives in `sdlcs_jax.planners` (re-exported here)."""

import warnings

from ._options import METHODS as PLANNING_METHODS  # noqa: F401
from .planners import make_plan as make_plan  # noqa: F401

warnings.warn(
    "sdlcs_jax._planning is deprecated: import from sdlcs_jax.planners",
    DeprecationWarning,
    stacklevel=2,
)
