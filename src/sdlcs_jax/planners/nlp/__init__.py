"""The ERM and CCC baselines' NLPs (IPOPT through CasADi, the optional extra `baselines`):
the build (`_build`: data, CasADi problem, `residuals` of a solved plan), the solve
(`_nlp`: start, relaxation homotopy, `Plan`) and the closed-form `erm_expectation` (JAX).

Importing this package needs numpy and scipy only; solving needs CasADi.
"""

from ._build import COMP_TOL as COMP_TOL
from ._build import DEFAULT_CCC_RELAXATION as DEFAULT_CCC_RELAXATION
from ._build import DEFAULT_RELAXATION as DEFAULT_RELAXATION
from ._build import ccc_quantile as ccc_quantile
from ._build import residuals as residuals
from ._erm import erm_expectation as erm_expectation
from ._nlp import WARM_STARTS as WARM_STARTS
from ._nlp import solve_nlp as solve_nlp
