"""Everything that reproduces the paper's tables (Shirai et al., arXiv 2203.02616): its results
and settings as data, the plan of every row, the plan files of `verify/plans`, the baseline
runs with their replays, and the comparison that verifies every row with one verifier.

>>> import sdlcs_jax as sj
>>> path = sj.paper.plan_filename("cartpole_softwalls", "miqpcc", 0.1, contact="lcp")
>>> sj.paper.PAPER_RESULTS["cartpole_softwalls"]["miqpcc"][0.1]
0.085
"""

from ._baseline_runs import BaselineRun as BaselineRun
from ._baseline_runs import ReplayCheck as ReplayCheck
from ._baseline_runs import benchmark_plans as benchmark_plans
from ._baseline_runs import format_table as format_table
from ._baseline_runs import replay_check as replay_check
from ._compare import compare as compare
from ._plans import make_paper_plan as make_paper_plan
from ._plans import paper_plans as paper_plans
from ._plans import write_paper_plans as write_paper_plans
from ._tables import CCC_DELTA_Z as CCC_DELTA_Z
from ._tables import LCP_VARIANT_TASK as LCP_VARIANT_TASK
from ._tables import PAPER_BETAS as PAPER_BETAS
from ._tables import PAPER_RESULTS as PAPER_RESULTS
from ._tables import paper_settings as paper_settings
from ._tables import plan_filename as plan_filename
