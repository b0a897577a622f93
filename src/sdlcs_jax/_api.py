"""The public API, loaded on first use of a name of `sdlcs_jax` (see its `__getattr__`).

Here, not in `sdlcs_jax/__init__.py`, so that `import sdlcs_jax` (and `sdlcs --help`) does not
import JAX: the CLI parses its arguments first, then sets up the host devices, then imports
this (docs/architecture.md).
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import contact as contact  # noqa: E402
from . import lcp as lcp  # noqa: E402
from . import paper as paper  # noqa: E402
from . import planners as planners  # noqa: E402
from . import systems as systems  # noqa: E402
from ._allocation import RiskAllocation as RiskAllocation  # noqa: E402
from ._certificate import Certificate as Certificate  # noqa: E402
from ._certify import CertifyResult as CertifyResult  # noqa: E402
from ._certify import certify as certify  # noqa: E402
from ._checks import read_checks as read_checks  # noqa: E402
from ._checks import run_checks as run_checks  # noqa: E402
from ._cluster import check_many as check_many  # noqa: E402
from ._cluster import verify_many as verify_many  # noqa: E402
from ._devices import use_host_devices as use_host_devices  # noqa: E402
from ._errors import InfeasibleError as InfeasibleError  # noqa: E402
from ._errors import NoIncumbentError as NoIncumbentError  # noqa: E402
from ._errors import PlanFileError as PlanFileError  # noqa: E402
from ._errors import PlanningError as PlanningError  # noqa: E402
from ._errors import SDLCSError as SDLCSError  # noqa: E402
from ._errors import SolverMissingError as SolverMissingError  # noqa: E402
from ._feedback import closed_loop_covariance as closed_loop_covariance  # noqa: E402
from ._feedback import lqr_gains as lqr_gains  # noqa: E402
from ._feedback import mode_dynamics as mode_dynamics  # noqa: E402
from ._feedback import simulate_policy as simulate_policy  # noqa: E402
from ._feedback import with_gains as with_gains  # noqa: E402
from ._lcs import LCS as LCS  # noqa: E402
from ._lcs import SDLCS as SDLCS  # noqa: E402
from ._lcs import AffineModel as AffineModel  # noqa: E402
from ._lcs import contact_modes as contact_modes  # noqa: E402
from ._lcs import euler as euler  # noqa: E402
from ._lcs import lcs as lcs  # noqa: E402
from ._plan import Plan as Plan  # noqa: E402
from ._plan import plan_from_inputs as plan_from_inputs  # noqa: E402
from ._plan_io import load_plan as load_plan  # noqa: E402
from ._plan_io import save_plan as save_plan  # noqa: E402
from ._probability import clopper_pearson as clopper_pearson  # noqa: E402
from ._probability import wilson as wilson  # noqa: E402
from ._report import ReportEntry as ReportEntry  # noqa: E402
from ._report import report_sampling as report_sampling  # noqa: E402
from ._report import write_check_report as write_check_report  # noqa: E402
from ._report import write_report as write_report  # noqa: E402
from ._sequential import SequentialTest as SequentialTest  # noqa: E402
from ._sequential import look_schedule as look_schedule  # noqa: E402
from ._sequential import sequential_decision as sequential_decision  # noqa: E402
from ._simulate import Trajectory as Trajectory  # noqa: E402
from ._simulate import simulate as simulate  # noqa: E402
from ._task import StateConstraint as StateConstraint  # noqa: E402
from ._task import Task as Task  # noqa: E402
from ._task import lower as lower  # noqa: E402
from ._task import two_sided as two_sided  # noqa: E402
from ._task import upper as upper  # noqa: E402
from ._verify import NO_DELTA as NO_DELTA  # noqa: E402
from ._verify import CheckResult as CheckResult  # noqa: E402
from ._verify import Report as Report  # noqa: E402
from ._verify import check as check  # noqa: E402
from ._verify import planned_delta as planned_delta  # noqa: E402
from ._verify import sample_key as sample_key  # noqa: E402
from ._verify import trajectories as trajectories  # noqa: E402
from ._verify import verify as verify  # noqa: E402
from .paper import compare as compare  # noqa: E402
from .planners import make_plan as make_plan  # noqa: E402
