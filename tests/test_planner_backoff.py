"""`miqp.backed_off` (input bounds moved in by a back-off), shared by the feedback planner
and `_calibration.mode_fixed_plan`."""

import numpy as np
import pytest

from sdlcs_jax import InfeasibleError, load_plan, systems
from sdlcs_jax._allocation import RiskAllocation
from sdlcs_jax._calibration import mode_fixed_plan
from sdlcs_jax.planners.miqp import backed_off, coefficients

STORED = "verify/plans/cartpole_softwalls_miqpcc_d0.5.json"


def test_backed_off_moves_both_bounds_in_and_names_an_empty_interval():
    """Catches: one side moved, the wrong sign, an empty interval accepted."""
    system, task = systems.get("cartpole_softwalls", 0.5)
    coef = coefficients(system, task)
    back = np.zeros_like(coef.u_lo)
    back[3, 0] = 0.25
    moved = backed_off(coef, back)
    assert np.array_equal(moved.u_lo, coef.u_lo + back)
    assert np.array_equal(moved.u_hi, coef.u_hi - back)
    back[5, 0] = 1e6
    with pytest.raises(InfeasibleError, match="no input at step 5, input 0"):
        backed_off(coef, back)


def test_mode_fixed_plan_drops_modes_with_no_input_left():
    """A back-off that leaves no input makes the modes drop out (None, not an error); a
    zero back-off gives the plan without one.

    Catches: the shared helper's error leaking out of `mode_fixed_plan`.
    """
    system, task = systems.get("cartpole_softwalls", 0.5)
    z = np.asarray(load_plan(STORED).z)
    allocation = RiskAllocation.uniform(task, system.nc)
    plain = mode_fixed_plan(system, task, z, allocation, contact="paper")
    zero = mode_fixed_plan(
        system, task, z, allocation, contact="paper", input_backoff=np.zeros((task.horizon, 1))
    )
    assert plain is not None and zero is not None and zero.objective == plain.objective
    huge = np.full((task.horizon, system.nu), 1e6)
    assert mode_fixed_plan(system, task, z, allocation, contact="paper", input_backoff=huge) is None
