"""Deprecated home of the paper's comparison: it lives in `sdlcs_jax.paper` (re-exported here,
for old imports and the CLI)."""

import warnings

from ._options import METHODS as METHODS  # noqa: F401
from .paper import CCC_DELTA_Z as CCC_DELTA_Z  # noqa: F401
from .paper import LCP_VARIANT_TASK as LCP_VARIANT_TASK  # noqa: F401
from .paper import PAPER_BETAS as ERM_BETAS  # noqa: F401
from .paper import PAPER_RESULTS as PAPER_RESULTS  # noqa: F401
from .paper import compare as compare  # noqa: F401
from .paper import make_paper_plan as make_paper_plan  # noqa: F401
from .paper import paper_settings as paper_settings  # noqa: F401
from .paper import plan_filename as plan_filename  # noqa: F401
from .paper import write_paper_plans as write_paper_plans  # noqa: F401

warnings.warn(
    "sdlcs_jax._compare is deprecated: import from sdlcs_jax.paper",
    DeprecationWarning,
    stacklevel=2,
)
