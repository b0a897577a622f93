"""`sdlcs plan` around the planner's outcomes: a Ctrl-C (exit 130) and a missing default
solver (an environment problem, named as one). The planner is patched: no SCIP solve."""

import pytest

from sdlcs_jax import load_plan
from sdlcs_jax._cli import main

STORED = "verify/plans/cartpole_softwalls_miqpcc_d0.5.json"
ARGV = ["plan", "cartpole_softwalls", "--delta", "0.5"]


def test_an_interrupted_plan_is_written_and_exits_130(tmp_path, monkeypatch, capsys):
    """SCIP took the Ctrl-C and returned its point (status "interrupted"): the plan is
    written, stderr says it was interrupted, and the status is 130 (128 + SIGINT), neither
    0 nor a verdict's; a Ctrl-C before any point (`KeyboardInterrupt` out of the planner,
    e.g. between the solves of `--sigma-x modes`): 130 too, a line, no file written.

    Catches: the interrupted plan saved with exit 0 (review #2), the interrupt escaping as a
    traceback, or a plan file written where there is none.
    """
    import sdlcs_jax.planners as planners

    interrupted = load_plan(STORED).replace(status="interrupted")
    monkeypatch.setattr(planners, "make_plan", lambda *a, **k: interrupted)
    out = tmp_path / "p.json"
    assert main([*ARGV, "-o", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted (SIGINT)" in err and str(out) in err
    saved = load_plan(out)
    assert saved.status == "interrupted" and saved.objective == interrupted.objective

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt("sigma_x='modes': interrupted (SIGINT) during a solve")

    monkeypatch.setattr(planners, "make_plan", stopped)
    none = tmp_path / "none.json"
    assert main([*ARGV, "--sigma-x", "modes", "-o", str(none)]) == 130
    assert "interrupted (SIGINT) without a plan; none written" in capsys.readouterr().err
    assert not none.exists()
    # an uninterrupted plan still exits 0
    monkeypatch.setattr(planners, "make_plan", lambda *a, **k: load_plan(STORED))
    assert main([*ARGV, "--quiet", "-o", str(tmp_path / "ok.json")]) == 0


def test_a_missing_default_solver_is_named_as_the_environment(tmp_path, monkeypatch, capsys):
    """No --solver and SCIP not installed (cvxpy's list patched): one line that says the
    default solver is missing and what to install, exit 2 before any work, not "argument
    --solver: ..." (no such argument was given); a named solver that is missing keeps the
    argument's wording.

    Catches: the old message blaming an argument the user never gave (review #9), the check
    moved after the set-up (the patched planner fails the test).
    """
    import cvxpy as cp

    import sdlcs_jax.planners as planners

    def work(*args, **kwargs):
        pytest.fail("planned although the command should have been refused first")

    monkeypatch.setattr(planners, "make_plan", work)
    monkeypatch.setattr(cp, "installed_solvers", lambda: ["CLARABEL", "OSQP"])
    assert main([*ARGV, "-o", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(
        "sdlcs plan: error: the default solver SCIP is not installed: pip install pyscipopt"
    )
    assert "argument --solver" not in err and len(err.splitlines()) == 1
    assert main([*ARGV, "--solver", "GUROBI", "-o", str(tmp_path / "p.json")]) == 2
    assert "argument --solver: solver GUROBI is not installed" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


def test_any_command_stopped_by_ctrl_c_exits_130(monkeypatch, capsys):
    """A Ctrl-C in a command that does not handle it itself (compare, paper-plans, verify,
    check: `KeyboardInterrupt` out of the command): one line on stderr and 130, not Python's
    traceback and death by SIGINT, nor a crash's 4.

    Catches: the `except KeyboardInterrupt` in `_cli._main` removed (the test then sees the
    exception), or the status written as EXIT_CRASH.
    """
    import sdlcs_jax._cli as cli
    import sdlcs_jax._devices as devices

    monkeypatch.setattr(devices, "use_host_devices", lambda *a, **k: None)

    def stopped(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_systems", stopped)
    assert cli.main(["systems"]) == 130
    assert capsys.readouterr().err.strip() == "sdlcs systems: interrupted"
