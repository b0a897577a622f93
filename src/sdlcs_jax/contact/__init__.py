r"""Contact models of the verifier: exact LCP (default), contact margin, constraint-force mixing.

>>> import sdlcs_jax as sj
>>> sj.verify(plan, contact_model=sj.contact.Margin(0.0015))    # or "margin:0.0015"
>>> sj.contact.parse("regularised:1e-4")
Regularised(cfm=0.0001)

See docs/contact.md for the models, what they mean physically and the measured tables.
"""

from ._models import FORMS as FORMS
from ._models import AbstractContactModel as AbstractContactModel
from ._models import Exact as Exact
from ._models import Margin as Margin
from ._models import Regularised as Regularised
from ._models import parse as parse

__all__ = ["FORMS", "AbstractContactModel", "Exact", "Margin", "Regularised", "parse"]
