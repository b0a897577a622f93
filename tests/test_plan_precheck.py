"""The Lemma-1 pre-check finds the known infeasibilities before any solver runs."""

import cvxpy as cp
import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import systems
from sdlcs_jax.planners import plan_miqpcc
from sdlcs_jax.planners.miqp import _tighten, precheck


@pytest.fixture
def no_solver(monkeypatch):
    """Any MIP/QP solve or bound-tightening LP fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError("a solver ran before the pre-check decided")

    monkeypatch.setattr(cp.Problem, "solve", forbidden)
    monkeypatch.setattr(_tighten.Relaxation, "maximise", forbidden)


def test_cartpole_with_lambda_u_equal_big_m_is_infeasible_at_the_start(no_solver):
    system, task = systems.get("cartpole_softwalls", 0.5, lambda_u=100.0)
    diagnosis = precheck(system, task)
    assert diagnosis.infeasible
    assert (0, "wall_2") in diagnosis.conflicts
    modes = {f.mode for f in diagnosis.findings if (f.step, f.channel) == (0, "wall_2")}
    assert modes == {"contact", "no_contact"}
    with pytest.raises(sj.InfeasibleError, match="pre-check") as err:
        plan_miqpcc(system, task)
    text = "\n".join(err.value.diagnosis)
    assert "contact at step 0, channel wall_2 needs psi <= 0.000366" in text
    assert "have 0.001 from F lambda at lambda_u = 100" in text
    assert "lambda_u <= 36.6" in text  # what would make contact possible
    assert "no contact at step 0, channel wall_2" in text


def test_cartpole_full_sigma_y_loses_contact_after_a_few_steps(no_solver):
    system, task = systems.get("cartpole_softwalls", 0.5, sigma_y="full")
    diagnosis = precheck(system, task)
    psi_contact = {
        (f.step, f.channel) for f in diagnosis.findings if f.mode == "contact" and f.reason == "psi"
    }
    first = min(k for k, _ in psi_contact)
    assert 1 <= first <= 3
    # from there on, contact with either wall is impossible at every step
    for k in range(first, task.horizon):
        assert (k, "wall_1") in psi_contact and (k, "wall_2") in psi_contact
    # the paper's reading keeps contact possible everywhere
    paper = precheck(*systems.get("cartpole_softwalls", 0.5))
    assert not any(f.reason == "psi" for f in paper.findings)


@pytest.mark.parametrize("delta", [0.5, 0.4, 0.3, 0.2])
def test_dual_manipulators_parametric_cannot_slide(no_solver, delta):
    system, task = systems.get("dual_manipulators", delta, sigma_y="parametric")
    diagnosis = precheck(system, task)
    sliding = [f for f in diagnosis.findings if f.channel == "gamma" and f.mode == "contact"]
    assert sorted(f.step for f in sliding) == list(range(task.horizon))
    assert all(f.reason == "psi" for f in sliding)
    psi = 1e-4 * 9.81
    assert all(f"have {psi:.3g}" in f.message for f in sliding)
    zeta = float(np.max([float(f.message.split("zeta = ")[1].split(")")[0]) for f in sliding]))
    assert 2 * zeta * psi > task.epsilon


def test_findings_force_the_only_possible_mode():
    system, task = systems.get("cartpole_softwalls", 0.5)
    diagnosis = precheck(system, task)
    assert not diagnosis.infeasible
    forced = diagnosis.forced
    # touching wall 2 at k = 0, 1 (y fixed by x0): contact forced; wall 1 is 0.3 away
    assert forced[0, 1] == 1 and forced[1, 1] == 1
    assert forced[0, 0] == 0


@pytest.mark.parametrize(
    "name, sigma_y, finding",
    [
        ("cartpole_softwalls", "full", "contact at step 3, channel wall_1 needs psi"),
        ("dual_manipulators", "parametric", "contact at step 0, channel gamma needs psi"),
    ],
)
def test_forced_modes_make_the_lp_relaxation_empty(monkeypatch, name, sigma_y, finding):
    """The pre-check forces the only possible modes; the LP relaxation is then empty, so the
    problem is proven infeasible before the MIP solver runs."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the MIP solver ran")

    monkeypatch.setattr(cp.Problem, "solve", forbidden)
    system, task = systems.get(name, 0.5, sigma_y=sigma_y)
    with pytest.raises(sj.InfeasibleError, match="LP relaxation") as err:
        plan_miqpcc(system, task)
    assert any(finding in m for m in err.value.diagnosis)
