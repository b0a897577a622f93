"""`AbstractPlanner`: what every planning method is, so that methods sit side by side."""

from __future__ import annotations

import abc

import equinox as eqx

from .._lcs import SDLCS
from .._options import Method
from .._plan import Plan
from .._task import Task


class AbstractPlanner(eqx.Module):
    """A planning method and its settings: `planner.plan(system, task) -> Plan`.

    A concrete planner is final and small: its fields are its settings, validated once when
    it is made (errors name the field), and `plan` runs the method. Heavy dependencies
    (cvxpy, CasADi) are imported by `plan`, not by the class, so that making a planner and
    reading its settings are light. `method` is the name the plan records (`Plan.method`).
    """

    method: eqx.AbstractClassVar[Method]

    @abc.abstractmethod
    def plan(self, system: SDLCS, task: Task) -> Plan:
        """Plan for `system` under `task`."""
