"""Conflict (clique) inequalities between modes (planners/miqp/_conflicts.py): valid for
every feasible point known, and the same optimum with them."""

from pathlib import Path

import numpy as np
import pytest

from sdlcs_jax import load_plan, systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import coefficients, tighten
from sdlcs_jax.planners.miqp._conflicts import conflicts
from sdlcs_jax.planners.miqp._precheck import precheck

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"


def test_conflicts_hold_at_every_stored_plan():
    """The stored sliding-box plans at Delta <= 0.5 are feasible for the Delta = 0.5 problem
    (a smaller Delta only tightens it), so none may meet both literals of a conflict.

    Catches: a literal of the wrong sign (z for 1 - z), a pair from an LP that was feasible.
    """
    system, task = systems.get("sliding_box", delta=0.5)
    coef = coefficients(system, task)
    coef = coef.replace(forced=precheck(system, task, coef=coef).forced)
    coef, _ = tighten(system, task, coef)
    found = conflicts(system, task, coef)
    assert len(found.pairs) >= 20 and found.lp_count > len(found.pairs)
    plans = [load_plan(PLANS / f"sliding_box_miqpcc_d{d}.json") for d in (0.5, 0.1, 0.01, 0.002)]
    for plan in plans:
        z = np.asarray(plan.z, dtype=int)
        met = [(a, b) for a, b in found.pairs if z[a[0], a[1]] == a[2] and z[b[0], b[1]] == b[2]]
        assert not met, (plan.task.delta, met[:3])
    # pairs of two different modes, at one step or at consecutive steps of one channel
    for (k, i, _), (l, j, _) in found.pairs:
        assert (k == l and i != j) or (l == k + 1 and i == j)


def test_same_optimum_with_conflict_cuts():
    """The sliding box at N = 10 is proven in seconds: with and without the inequalities, the
    same proven optimum (to 1e-6).

    Catches: an inequality that cuts off the optimum.
    """
    system, task = systems.get("sliding_box", delta=0.5, horizon=10)
    plain = plan_miqpcc(system, task, time_limit=60)
    cut = plan_miqpcc(system, task, time_limit=60, conflict_cuts=True)
    assert plain.status == cut.status == "optimal"
    assert cut.objective == pytest.approx(plain.objective, rel=1e-6)
    assert cut.settings["conflict_cuts"] is True and "conflict_cuts" not in plain.settings
