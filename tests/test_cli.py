"""The `sdlcs` command line: through main(argv) and one real subprocess run."""

import argparse
import io
import json
import os
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from helpers import MALFORMED_FILES

from sdlcs_jax import load_plan, plan_from_inputs, save_plan, systems
from sdlcs_jax._cli import UsageError, _parser, _subparsers, main


def _cartpole_plan(delta=0.5):
    system, task = systems.get("cartpole_softwalls", delta=delta)
    u = np.zeros((task.horizon, 1))
    u[:3], u[3:10] = -3.0, 3.0
    return plan_from_inputs(system, task, u)


@pytest.fixture
def plan_dir(tmp_path):
    d = tmp_path / "plans"
    save_plan(_cartpole_plan(0.5), d / "a.json")
    save_plan(_cartpole_plan(0.2), d / "b.json")
    return d


def _subcommands() -> list[str]:
    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return list(sub.choices)


def test_help_lists_subcommands_and_examples(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert len(_subcommands()) == 7
    for cmd in _subcommands():
        assert re.search(rf"^  {cmd} ", out, re.M), cmd
    assert "sdlcs verify verify/plans" in out


@pytest.mark.parametrize("cmd", _subcommands())
def test_each_help_shows_an_example(capsys, cmd):
    assert main([cmd, "--help"]) == 0
    out = capsys.readouterr().out
    # an example of this very command, and it parses
    example = re.search(rf"example:\n  (sdlcs {cmd}\b.*)", out)
    assert example, out
    _parser().parse_args(example.group(1).split()[1:])


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_systems_lists_unstated_values(capsys):
    assert main(["systems"]) == 0
    out = capsys.readouterr().out
    assert "cartpole_softwalls" in out and "unstated u_bound" in out and "alpha" in out


def test_verify_table_and_json(plan_dir, tmp_path, capsys):
    """Catches: a report missing a field, or verify exiting 0 although its plans FAIL."""
    out_json = tmp_path / "report.json"
    status = main(
        ["verify", str(plan_dir), "--samples", "2000", "--quiet", "--json", str(out_json)]
    )
    out = capsys.readouterr().out
    assert "a  " in out and "cartpole_softwalls" in out and "verdict" in out
    report = json.loads(out_json.read_text())
    assert report["format"] == "sdlcs-report/1" and len(report["results"]) == 2
    required = {
        "plan",
        "system",
        "method",
        "delta",
        "samples",
        "violations",
        "violation_probability",
        "ci",
        "confidence",
        "verdict",
        "lcp_failures",
        "mode_agreement",
        "nominal_replay_max_dev",
        "wall_s",
        "rollouts_per_s",
        "seed",
    }
    for rec in report["results"]:
        assert required <= set(rec)
        assert rec["samples"] == 2000 and len(rec["ci"]) == 2
    # this open-loop input drives the cart past its bound in every sample (see
    # test_check_runs_entries): both plans FAIL, and so does the command
    assert [r["verdict"] for r in report["results"]] == ["FAIL", "FAIL"]
    assert [r["violation_probability"] for r in report["results"]] == [1.0, 1.0]
    assert status == 1


STORED = Path(__file__).resolve().parents[1] / "verify" / "plans"
PASSES = "cartpole_softwalls_miqpcc_lcp_d0.5.json"  # P = 0.115, planned 0.5
FAILS = "cartpole_softwalls_miqpcc_d0.5.json"  # P = 1: the paper form on the exact LCP
NO_DELTA = "sliding_box_erm_b1000.json"  # ERM promises no Delta (P = 0.50)


@pytest.mark.parametrize(
    "names, verdicts, status",
    [
        ([PASSES], ["PASS"], 0),
        ([FAILS], ["FAIL"], 1),
        ([NO_DELTA], ["NO_DELTA"], 0),
        ([PASSES, NO_DELTA], ["PASS", "NO_DELTA"], 0),
        ([PASSES, FAILS], ["PASS", "FAIL"], 1),
    ],
)
def test_verify_exit_status_follows_the_verdicts(tmp_path, capsys, names, verdicts, status):
    """PASS and NO_DELTA exit 0, any FAIL exits 1 (the stored plans' verdicts are far from
    their Delta at 2000 samples: the CI is [0.10, 0.13] or [0.998, 1]).

    Catches: the exit status computed from the first plan only, or a FAIL that exits 0.
    """
    out_json = tmp_path / "r.json"
    argv = ["verify", *(str(STORED / n) for n in names), "--samples", "2000", "--quiet"]
    assert main([*argv, "--json", str(out_json)]) == status
    assert [r["verdict"] for r in json.loads(out_json.read_text())["results"]] == verdicts
    capsys.readouterr()


def test_verify_malformed_file_exit_2_names_field_and_writes_nothing(plan_dir, tmp_path, capsys):
    data = json.loads((plan_dir / "a.json").read_text())
    data["task"]["horizon"] = -3
    (plan_dir / "c.json").write_text(json.dumps(data))
    out_json = tmp_path / "r.json"
    status = main(["verify", str(plan_dir), "--samples", "100", "--json", str(out_json)])
    assert status == 2
    err = capsys.readouterr().err
    assert "c.json: task.horizon: expected a positive integer, got -3" in err
    assert not out_json.exists()


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize("text, message", MALFORMED_FILES)
def test_verify_every_malformed_case_exit_2(plan_dir, tmp_path, capsys, text, message):
    # the loader's table of malformed files (tests/helpers.py), through the command line
    bad = plan_dir / "c.json"
    bad.write_text(text)
    before = _files(tmp_path)
    out_json = tmp_path / "r.json"
    assert main(["verify", str(plan_dir), "--samples", "100", "--json", str(out_json)]) == 2
    out, err = capsys.readouterr()
    assert re.fullmatch(rf"sdlcs verify: error: {re.escape(str(bad))}: {message}.*\n", err), err
    assert out == ""  # nothing verified, no table
    assert _files(tmp_path) == before  # no report, no temporary file


@pytest.mark.parametrize("text, message", MALFORMED_FILES[::4])
def test_check_malformed_plan_exit_2(plan_dir, tmp_path, capsys, text, message):
    bad = plan_dir / "c.json"
    bad.write_text(text)
    f = _write_checks(
        tmp_path,
        '[[check]]\nplan = "plans/a.json"\nexpect = "FAIL"\n\n'
        '[[check]]\nplan = "plans/c.json"\nexpect = "PASS"\n',
    )
    assert main(["check", str(f), "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert re.fullmatch(rf"sdlcs check: error: {re.escape(str(bad))}: {message}.*\n", err), err
    assert out == ""  # a.json was not checked either: every plan is read first


def test_verify_missing_path(capsys):
    assert main(["verify", "/nonexistent/plan.json"]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--samples", "0", "expected a positive integer, got 0"),
        ("--samples", "1e5", "expected a positive integer, got '1e5'"),
        ("--samples", str(10**13), f"expected a positive integer at most {10**12}, got {10**13}"),
        ("--seed", "-1", "expected a non-negative integer, got -1"),
        ("--seed", str(2**64), f"expected a non-negative integer at most {2**63 - 1}, got {2**64}"),
        ("--confidence", "1", "expected a number in (0, 1), got 1"),
        ("--confidence", "nan", "expected a number in (0, 1), got nan"),
    ],
)
def test_verify_bad_option(plan_dir, capsys, option, value, message):
    assert main(["verify", str(plan_dir), option, value]) == 2
    out, err = capsys.readouterr()
    assert err == (
        f"sdlcs verify: error: argument {option}: {message} (see `sdlcs verify --help`)\n"
    )
    assert out == ""


def _write_checks(tmp_path, body):
    f = tmp_path / "checks.toml"
    f.write_text(body)
    return f


def test_check_runs_entries(plan_dir, tmp_path, capsys):
    f = _write_checks(
        tmp_path,
        """
[[check]]
plan = "plans/a.json"
delta = 0.5
max_samples = 20000
expect = "FAIL"

[[check]]
plan = "plans/a.json"
delta = 0.5
max_samples = 20000
expect = "PASS"
""",
    )
    # this open-loop input drives the cart past its bound in every sample: the second
    # entry's expectation is wrong and must be reported
    assert main(["check", str(f), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "MISMATCH" in out and "1/2 checks as expected" in out


@pytest.mark.parametrize("expect, status", [("FAIL", 0), ("PASS", 1)])
def test_check_exit_status(plan_dir, tmp_path, capsys, expect, status):
    """One entry: 0 when the verdict is the expected one, 1 when it differs.

    Catches: a check command that exits 0 on a mismatch, or 1 on a match.
    """
    f = _write_checks(
        tmp_path,
        '[[check]]\nplan = "plans/a.json"\ndelta = 0.5\nmax_samples = 20000\n'
        f'expect = "{expect}"\n',
    )
    assert main(["check", str(f), "--quiet"]) == status
    out = capsys.readouterr().out
    (row,) = [line for line in out.splitlines() if line.startswith("a ")]
    mark = "MISMATCH" if status else "ok"
    assert re.search(rf"^a\s+0\.5\s+all\s.*\s1\.0000\s.*\sFAIL\s+{expect}\s+{mark}\s*$", row), row


@pytest.mark.parametrize(
    "body, message",
    [
        ("[[check]]\nplan = 'plans/a.json'\n", "missing key 'expect'"),
        ("[[check]]\nplan = 'plans/a.json'\nexpect = 'MAYBE'\n", "expect: expected PASS"),
        ("[[check]]\nplan = 'plans/zz.json'\nexpect = 'PASS'\n", "check[0].plan: expected a plan"),
        ("[[check]]\nplan = 'plans/a.json'\nexpect = 'PASS'\ncolour = 1\n", "unknown key"),
        ("this is = = not toml", "not valid TOML"),
    ],
)
def test_check_malformed_toml(plan_dir, tmp_path, capsys, body, message):
    f = _write_checks(tmp_path, body)
    assert main(["check", str(f)]) == 2
    assert message in capsys.readouterr().err


def test_plan_unknown_system(capsys, tmp_path):
    assert main(["plan", "pendulum", "--delta", "0.1", "-o", str(tmp_path / "p.json")]) == 2
    assert "unknown system 'pendulum'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, option, message",
    [
        (["--delta", "0.9"], "--delta", "expected a probability in (0, 0.5], got 0.9"),
        (
            ["--time-limit", "-1"],
            "--time-limit",
            "expected a positive number of seconds or 'none', got -1",
        ),
        (["--time-limit", "0"], "--time-limit", "expected a positive number of seconds or 'n"),
        (["--time-limit", "soon"], "--time-limit", "expected a positive number of seconds or"),
        (["--time-limit", "nan"], "--time-limit", "expected a positive number of seconds or"),
        (["--method", "ccc", "--delta-z", "0.3"], "--delta-z", "expected a number in [0.5, 1)"),
        (["--mip-gap", "1"], "--mip-gap", "expected a relative gap in [0, 1), got 1"),
        (["--horizon", "1000000"], "--horizon", "expected a positive integer at most 100000"),
        (["--lambda-u", "1", "-2"], "--lambda-u", "expected a positive number, got -2"),
        (["--threads", "0"], "--threads", "expected a positive integer, got 0"),
        (["--first-point", "lp"], "--first-point", "invalid choice: 'lp'"),
        (["--race", "erm"], "--race", "expected two or more different runs of solver, erm"),
        (["--race", "erm,fast"], "--race", "expected two or more different runs of solver"),
    ],
)
def test_plan_bad_option_exit_2_one_line(capsys, tmp_path, extra, option, message):
    out = tmp_path / "p.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", *extra, "-o", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"sdlcs plan: error: argument {option}: {message}"), err
    assert not out.exists()


def _no_work(monkeypatch):
    """Planning or certifying fails the test: what is refused must be refused before."""
    import sdlcs_jax._certify
    import sdlcs_jax.paper
    import sdlcs_jax.planners

    def work(*args, **kwargs):
        pytest.fail("planned although the command should have been refused first")

    for module, name in [
        (sdlcs_jax.planners, "make_plan"),
        (sdlcs_jax._certify, "certify"),
        (sdlcs_jax.paper, "write_paper_plans"),
    ]:
        monkeypatch.setattr(module, name, work)


def test_plan_refuses_bad_input_before_any_work(monkeypatch, capsys, tmp_path):
    """An unknown --solver (exit 2, the MIQP solvers named; it was "planning failed", exit 1),
    --lambda-u of neither one value nor one per channel (it was a broadcasting message), an
    -o that is a directory or lies under a file (it was found after the solve), with and
    without --certify: one line, exit 2, nothing planned. Catches: a check removed or moved
    after the solve (the patched planner fails the test)."""
    _no_work(monkeypatch)
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    out = tmp_path / "p.json"
    base = ["plan", "cartpole_softwalls", "--delta", "0.5"]
    solver = "argument --solver: solver 'NOPE' cannot solve a mixed-integer QP through cvxpy"
    for extra, message in [
        (["--solver", "NOPE", "-o", str(out)], solver),
        (["--solver", "NOPE", "--certify", "-o", str(out)], solver),
        (["--method", "nominal", "--solver", "NOPE", "-o", str(out)], solver),
        (
            ["--lambda-u", "1", "2", "3", "4", "-o", str(out)],
            "argument --lambda-u: expected one value, or 2 (one per contact channel of "
            "cartpole_softwalls), got 4",
        ),
        (["-o", str(tmp_path)], f"-o {tmp_path}: expected a file to write, got a directory"),
        (
            ["-o", str(a_file / "p.json")],
            f"-o {a_file / 'p.json'}: cannot write under {a_file}: not a directory",
        ),
        (["--certify", "-o", str(a_file / "p.json")], f"-o {a_file / 'p.json'}: cannot write"),
    ]:
        assert main([*base, *extra]) == 2, extra
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1, captured.err
        assert captured.err.startswith(f"sdlcs plan: error: {message}"), captured.err
        if "--solver" in extra:  # the choices are named
            assert "use one of SCIP" in captured.err and "GUROBI via pip install" in captured.err
    assert not out.exists()


def test_plan_checks_pass_what_is_valid(monkeypatch, tmp_path):
    """The same checks let valid input through to the planner: --solver in any case, one
    --lambda-u or one per channel, --solver ignored by erm (IPOPT). Catches: a check that
    refuses every --solver or every --lambda-u list."""
    import sdlcs_jax.planners

    seen = []

    def record(system, task, method, **options):
        seen.append((method, options.get("solver"), np.asarray(task.lambda_u).tolist()))
        raise ValueError("recorded")

    monkeypatch.setattr(sdlcs_jax.planners, "make_plan", record)
    base = ["plan", "cartpole_softwalls", "--delta", "0.5", "-o", str(tmp_path / "p.json")]
    for extra in [
        ["--solver", "scip", "--lambda-u", "5", "6"],
        ["--lambda-u", "7"],
        ["--method", "erm", "--solver", "NOPE"],
    ]:
        assert main([*base, *extra]) == 2
    assert seen == [
        ("miqpcc", "scip", [5.0, 6.0]),
        ("miqpcc", "SCIP", [7.0, 7.0]),
        ("erm", "NOPE", [10.0, 10.0]),
    ]


def test_paper_plans_out_is_refused_before_any_work(monkeypatch, capsys, tmp_path):
    """paper-plans --out under a file: exit 2 naming it, nothing planned. Catches: the
    directory found only when the first plan is written (after its solve)."""
    _no_work(monkeypatch)
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for target in (a_file, a_file / "plans"):
        argv = ["paper-plans", "--out", str(target), "--systems", "cartpole_softwalls"]
        assert main([*argv, "--quiet"]) == 2
        captured = capsys.readouterr()
        assert captured.out == "", captured.out
        assert captured.err.startswith(
            f"sdlcs paper-plans: error: --out {target}: cannot make the directory: "
        ), captured.err


def test_plan_infeasible_exit_1_with_the_diagnosis(capsys, tmp_path):
    """The paper's lambda_u = M = 100 makes the cartpole infeasible (Lemma 1, README): exit
    status 1, the pre-check's diagnosis on stderr, no file.

    Catches: an infeasible plan reported as a usage error (2) or as success (0).
    """
    out = tmp_path / "p.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--lambda-u", "100", "-o", str(out)]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(
        "sdlcs plan: InfeasibleError: the MIQPCC is infeasible (pre-check, Lemma 1)"
    )
    assert "possible with lambda_u <= 36.6" in captured.err
    # each finding once (the summary), not again as a list of every finding
    assert captured.err.count("contact at step 0, channel wall_1 needs psi") == 1
    assert not out.exists()


def test_plan_value_error_from_planner_is_usage_error(monkeypatch, capsys, tmp_path):
    # options the parser cannot judge alone still end as one line and exit status 2
    import sdlcs_jax.planners

    def refuse(*args, **kwargs):
        raise ValueError("contact: expected paper or lcp, got 'x'")

    monkeypatch.setattr(sdlcs_jax.planners, "make_plan", refuse)
    out = tmp_path / "p.json"
    assert main(["plan", "cartpole_softwalls", "--delta", "0.5", "-o", str(out)]) == 2
    assert capsys.readouterr().err == "sdlcs plan: error: contact: expected paper or lcp, got 'x'\n"
    assert not out.exists()


def test_plan_cartpole_writes_a_loadable_plan(capfd, tmp_path):
    """Default `sdlcs plan`: the 60 s limit applied, no solver log (SCIP writes to the file
    descriptor, hence capfd), no progress on a stderr that is no terminal, one summary line.

    Catches: no default limit (runs without end), verbose logs by default, progress printed to
    a file or pipe, a missing or repeated summary line.
    """
    out = tmp_path / "tmp.json"
    assert main(["plan", "cartpole_softwalls", "--delta", "0.5", "-o", str(out)]) == 0
    captured = capfd.readouterr()
    summary = captured.out
    assert summary.count("\n") == 1 and "SCIP Status" not in summary, summary
    assert captured.err == ""
    assert load_plan(out).settings["time_limit"] == 60.0
    plan = load_plan(out)
    assert plan.system.name == "cartpole_softwalls" and plan.method == "miqpcc"
    assert plan.task.delta == 0.5 and plan.status == "optimal"
    assert f"{out}: miqpcc cartpole_softwalls delta=0.5 status=optimal" in summary
    # the stored plan is the one the benchmark defines, at the requested Delta
    _, task = systems.get("cartpole_softwalls", delta=0.5)
    assert plan.task.horizon == task.horizon and plan.task.constraints == task.constraints
    np.testing.assert_array_equal(plan.task.x0, task.x0)


def test_plan_summary_time_is_the_commands_wall_time(monkeypatch, capsys, tmp_path):
    """The summary's time= is the command's wall time, solve_time= the plan's solver seconds
    (a planner that takes 0.5 s of wall time for a plan that records 0.1 solver seconds).
    Catches: the solver's seconds reported as the time (time=0.1s)."""
    import time

    import sdlcs_jax.planners

    def slow(system, task, method, **options):
        time.sleep(0.5)
        plan = plan_from_inputs(system, task, np.zeros((task.horizon, system.nu)))
        return plan.replace(solve_time=0.1)

    monkeypatch.setattr(sdlcs_jax.planners, "make_plan", slow)
    out = tmp_path / "p.json"
    assert main(["plan", "cartpole_softwalls", "--delta", "0.5", "-o", str(out)]) == 0
    fields = dict(f.split("=", 1) for f in capsys.readouterr().out.split() if "=" in f)
    assert 0.5 <= float(fields["time"].removesuffix("s")) < 30.0
    assert fields["solve_time"] == "0.1s" and load_plan(out).solve_time == 0.1


def test_plan_sigma_x_modes(tmp_path, capsys):
    out = tmp_path / "m.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--contact", "lcp"]
    argv += ["--u-bound", "6", "--sigma-x", "modes", "--quiet", "-o", str(out)]
    assert main(argv) == 0
    plan = load_plan(out)
    assert plan.settings["sigma_x"] == "modes" and plan.settings["contact"] == "lcp"
    nominal = ["plan", "cartpole_softwalls", "--delta", "0.5", "--method", "nominal"]
    assert main([*nominal, "--sigma-x", "modes", "-o", str(tmp_path / "n.json")]) == 2
    assert "the nominal plan is noise-free" in capsys.readouterr().err
    assert not (tmp_path / "n.json").exists()


def test_plan_first_point_and_threads_reach_the_planner(tmp_path, capsys):
    """Catches: the options parsed but not passed on (the plan's record lacks them)."""
    out = tmp_path / "f.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--first-point", "nominal"]
    assert main([*argv, "--threads", "2", "--quiet", "-o", str(out)]) == 0
    settings = load_plan(out).settings
    assert settings["first_point"] == "nominal" and settings["threads"] == 2
    assert settings["first_point_record"]["seed"] in ("nominal", "erm")


def test_plan_feedback_forces_reaches_the_planner(monkeypatch, capsys, tmp_path):
    """`--feedback-forces planned` with `--feedback lqr` reaches the planner (and the
    registry gives it to the MIQPCC); without `--feedback lqr`, or with `--certify`, it is a
    usage error naming both flags, and no plan is written.
    Catches: the flag parsed but not passed on, the registry dropping it (the planner would
    keep "lambda_u"), the flag silently ignored for an open-loop plan."""
    import sdlcs_jax.planners
    from sdlcs_jax.planners import planner_for

    assert planner_for("miqpcc", feedback="lqr", feedback_forces="planned").feedback_forces == (
        "planned"
    )
    seen = {}

    def record(system, task, method, **options):
        seen.update(options)
        return plan_from_inputs(system, task, np.zeros((task.horizon, system.nu)))

    monkeypatch.setattr(sdlcs_jax.planners, "make_plan", record)
    out = tmp_path / "p.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--quiet", "-o", str(out)]
    assert main([*argv, "--feedback", "lqr", "--feedback-forces", "planned"]) == 0
    assert seen["feedback"] == "lqr" and seen["feedback_forces"] == "planned"
    seen.clear()
    assert main([*argv, "--feedback", "lqr"]) == 0
    assert "feedback_forces" not in seen  # the planner's default (lambda_u)
    out.unlink()
    for extra in (["--feedback-forces", "planned"], ["--feedback", "lqr", "--certify"]):
        more = ["--feedback-forces", "lambda_u"] if "--certify" in extra else []
        assert main([*argv, *extra, *more]) == 2
        err = capsys.readouterr().err
        assert "--feedback-forces: applies to --feedback lqr without --certify" in err, err
        assert not out.exists()


def _planner_options_seen(monkeypatch) -> list[dict]:
    """The options each `sdlcs plan` call hands to `make_plan` (which then stops it)."""
    import sdlcs_jax.planners as planners
    from sdlcs_jax import PlanningError

    seen: list[dict] = []

    def fake(system, task, method, **options):
        seen.append(options)
        raise PlanningError("stop here")

    monkeypatch.setattr(planners, "make_plan", fake)
    return seen


def test_plan_race_reaches_the_planner(tmp_path, monkeypatch):
    """Catches: --race parsed but not passed on, or passed where it is not asked for."""
    seen = _planner_options_seen(monkeypatch)
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "-o", str(tmp_path / "r.json")]
    assert main([*argv, "--race", "erm,nominal"]) == 1
    assert main(argv) == 1
    assert seen[0]["race"] == ("erm", "nominal") and "race" not in seen[1]
    assert main([*argv, "--race", "erm,nominal", "--certify"]) == 2


def test_plan_branching_reaches_the_settings(tmp_path, monkeypatch, capsys):
    """Catches: --branching parsed but not passed on (the settings keep "scip"), the
    registry not taking it (planner_for's TypeError: a crash, exit 4), passed when not asked
    for (the default plan's record would gain the key), not passed to --certify's planner, or
    a bad value refused only by the planner (exit 2 after the set-up) instead of the parser."""
    import sdlcs_jax._certify as certify_module
    import sdlcs_jax.planners as planners
    from sdlcs_jax import PlanningError

    seen: list[tuple[dict, object]] = []

    def fake(system, task, method, **options):  # the real settings, no SCIP solve
        seen.append((options, planners.planner_for(method, **options).settings))
        raise PlanningError("stop here")

    def fake_certify(system, task, **options):
        seen.append((options, None))
        raise PlanningError("stop here")

    monkeypatch.setattr(planners, "make_plan", fake)
    monkeypatch.setattr(certify_module, "certify", fake_certify)
    argv = ["plan", "dual_manipulators", "--delta", "0.3", "-o", str(tmp_path / "d.json")]
    assert main([*argv, "--branching", "state_first"]) == 1
    assert main([*argv, "--method", "nominal", "--branching", "state_first"]) == 1
    assert main(argv) == 1
    assert main([*argv, "--branching", "scip"]) == 1
    assert [s.branching for _, s in seen] == ["state_first", "state_first", "scip", "scip"]
    assert "branching" not in seen[2][0] and "branching" not in seen[3][0]
    assert main([*argv, "--certify", "--branching", "state_first"]) == 1
    assert seen[4][0]["branching"] == "state_first"
    capsys.readouterr()
    assert main([*argv, "--branching", "arms_first"]) == 2
    assert len(seen) == 5  # refused by the parser: no planner made
    err = capsys.readouterr().err
    assert "--branching" in err and "invalid choice" in err and "state_first" in err, err
    assert not (tmp_path / "d.json").exists()


def test_plan_formulation_and_mode_counts_reach_the_planner(tmp_path, monkeypatch):
    """Catches: --formulation / --mode-counts parsed but not passed on (or the registry
    dropping them: the MIQPCC would keep "big_m"), or passed when not asked for (the default
    plan's settings record would change)."""
    from sdlcs_jax.planners import planner_for

    p = planner_for("miqpcc", formulation="hull", mode_counts=True)
    assert p.settings.formulation == "hull" and p.settings.mode_counts is True
    seen = _planner_options_seen(monkeypatch)
    argv = ["plan", "sliding_box", "--delta", "0.5", "-o", str(tmp_path / "b.json")]
    assert main([*argv, "--formulation", "hull", "--mode-counts"]) == 1
    assert main(argv) == 1
    assert seen[0]["formulation"] == "hull" and seen[0]["mode_counts"] is True
    assert "formulation" not in seen[1] and "mode_counts" not in seen[1]
    assert main([*argv, "--formulation", "auto", "--mode-counts-auto"]) == 1
    assert seen[2]["formulation"] == "auto" and seen[2]["mode_counts"] == "auto"
    assert main([*argv, "--mode-counts", "--mode-counts-auto"]) == 2  # one or the other
    assert len(seen) == 3  # refused by the parser: no planner made


def test_plan_mode_counts_is_a_flag_before_the_system():
    """`--mode-counts` takes no value: the system after it is the positional one, and with
    `--mode-counts-auto` it is a usage error. Catches: `--mode-counts` with an optional value
    (nargs="?" swallowing "sliding_box"), the two flags not exclusive."""
    from sdlcs_jax._cli import _parser

    args = _parser().parse_args(
        ["plan", "--mode-counts", "sliding_box", "--delta", "0.1", "-o", "x.json"]
    )
    assert (args.system, args.mode_counts) == ("sliding_box", True)
    args = _parser().parse_args(
        ["plan", "--mode-counts-auto", "sliding_box", "--delta", "0.1", "-o", "x.json"]
    )
    assert (args.system, args.mode_counts) == ("sliding_box", "auto")
    assert (
        _parser().parse_args(["plan", "sliding_box", "--delta", "0.1", "-o", "x"]).mode_counts
        is False
    )
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(
            ["plan", "sliding_box", "-o", "x", "--mode-counts", "--mode-counts-auto"]
        )
    assert exc.value.code == 2


def test_plan_quiet_prints_nothing(capsys, tmp_path):
    out = tmp_path / "q.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--quiet", "-o", str(out)]
    assert main(argv) == 0
    assert capsys.readouterr() == ("", "")
    assert load_plan(out).task.delta == 0.5


def test_verify_quiet_suppresses_progress(plan_dir, capsys, monkeypatch):
    """Catches: --quiet ignored, or changing the results or the exit status (1: a.json FAILs)."""
    # progress bars go to stderr when it is a terminal: pretend it is one
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    argv = ["verify", str(plan_dir / "a.json"), "--samples", "2000"]
    assert main(argv) == 1  # a.json FAILs (test_verify_table_and_json)
    loud = capsys.readouterr()
    assert "verify cartpole_softwalls" in loud.err and "2,000/2,000" in loud.err
    assert main([*argv, "--quiet"]) == 1
    quiet = capsys.readouterr()
    assert quiet.err == ""

    def table(out):  # all but the timing column
        return [line.rsplit(None, 1)[0] for line in out.splitlines() if line.strip()]

    assert table(quiet.out) == table(loud.out)  # the same results, no progress


@pytest.mark.parametrize("quiet", [False, True])
def test_paper_plans_for_real(capsys, tmp_path, quiet):
    """The cheapest entry of the paper's set, planned for real (the cartpole's nominal plan in
    the paper's contact form, about 2 s): one file, named as the stored one, with the stored
    plan's optimum; one line per plan written unless --quiet.

    Catches: --systems/--methods/--contacts not narrowing the set, a wrong file name, or
    --quiet ignored (or the line lost without it).
    """
    argv = ["paper-plans", "--out", str(tmp_path), "--systems", "cartpole_softwalls"]
    argv += ["--methods", "nominal", "--contacts", "paper"]
    assert main(argv + ["--quiet"] * quiet) == 0
    out = capsys.readouterr().out
    path = tmp_path / "cartpole_softwalls_nominal.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    if quiet:
        assert out == ""
    else:
        assert re.fullmatch(
            rf"{re.escape(str(path))}: status=optimal objective=\S+ gap=\S+ \(\S+ s\)\n", out
        )
    plan, stored = load_plan(path), load_plan(STORED / path.name)
    assert plan.method == "nominal" and plan.settings["contact"] == "paper"
    assert plan.objective == pytest.approx(stored.objective, rel=2e-4)


@pytest.mark.parametrize(
    "argv, prog", [(["systems", "extra"], "sdlcs systems"), (["--bogus"], "sdlcs")]
)
def test_an_unknown_argument_is_named_by_its_command(argv, prog, capsys):
    """Catches: `sdlcs systems extra` reported by the top-level parser ("sdlcs: error", its
    --help pointing to the list of commands instead of the command's own options)."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == f"{prog}: error: unrecognized arguments: {argv[-1]} (see `{prog} --help`)\n"


@pytest.mark.parametrize(
    "command", ["plan", "verify", "report", "check", "compare", "systems", "paper-plans"]
)
def test_every_option_says_what_it_does(command):
    """Each argument of every command has its own help line (a new user reads what --seed
    or --confidence mean from `--help`, not from the code). Catches: an option added bare, as
    --seed, --confidence and compare's --samples were, and plan's --method, --sigma-y,
    --certificate-seed, --certificate-method and paper-plans' --systems."""
    assert command in _subparsers(_parser())  # every command is listed here
    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    bare = [a.dest for a in sub.choices[command]._actions if not a.help]
    assert bare == []


def test_an_output_that_cannot_be_written_is_refused_before_any_work(plan_dir, tmp_path, capsys):
    """`--json` that is a directory or lies under a file, `compare --out` under a file: exit 2
    naming the option and the path, before anything is verified (no table). Catches: the
    error found only at the end of the run (what there was for --json: after every plan was
    verified; for compare --out an internal error, exit 4)."""
    from sdlcs_jax._cli._common import write_or_fail
    from sdlcs_jax._report import write_document

    a_file = tmp_path / "a_file"
    a_file.write_text("")
    plan = str(plan_dir / "a.json")
    for target, message in [
        (tmp_path, f"--json {tmp_path}: expected a file to write, got a directory"),
        (a_file / "r.json", f"--json {a_file / 'r.json'}: cannot write under {a_file}"),
    ]:
        assert main(["verify", plan, "--samples", "100", "--json", str(target)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and message in err, err
    checks = _write_checks(tmp_path, '[[check]]\nplan = "plans/a.json"\nexpect = "FAIL"\n')
    assert main(["check", str(checks), "--json", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "--json" in err and "got a directory" in err
    argv = ["compare", "cartpole_softwalls", "--plans", str(STORED), "--samples", "100"]
    assert main([*argv, "--out", str(a_file / "out")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"--out {a_file / 'out'}: cannot make the directory" in err
    # a write that fails late names the file asked for, not the writer's temporary file
    with pytest.raises(UsageError, match=rf"^{re.escape(str(a_file / 'r.json'))}: cannot write"):
        write_or_fail(write_document, a_file / "r.json", {})


def test_compare_refuses_bad_plans_before_any_work(tmp_path, capsys):
    """`--plans` that is not a directory, or holds a malformed plan under a name compare
    reuses: exit 2 naming it, nothing planned or verified (no table). Catches: the missing
    directory silently ignored (every method planned anew, minutes of SCIP: what there was),
    a malformed stored plan found only after the plans before it were verified (exit 4)."""
    argv = ["compare", "cartpole_softwalls", "--samples", "100", "--quiet"]
    assert main([*argv, "--plans", str(tmp_path / "none")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "--plans: expected a directory of stored plans" in err
    last = sorted(STORED.glob("cartpole_softwalls_*.json"))[-1].name  # read after the others
    (tmp_path / last).write_text('{"format": "sdlcs-plan/1"}')
    assert main([*argv, "--plans", str(tmp_path), "--out", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"{tmp_path / last}: top level: missing field(s)" in err


def test_compare_for_real(tmp_path, capsys):
    """`sdlcs compare` on the stored cartpole plans at 300 samples: the Markdown it prints is
    the file it writes, and its numbers are the verifier's (one row recomputed here).

    Catches: compare ignoring --samples or --seed, or printing a table other than the one it
    writes.
    """
    from sdlcs_jax import verify

    argv = ["compare", "cartpole_softwalls", "--plans", str(STORED), "--samples", "300"]
    assert main([*argv, "--seed", "3", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "cartpole_softwalls.md").read_text() == out
    data = json.loads((tmp_path / "cartpole_softwalls.json").read_text())
    assert data["samples"] == 300 and data["seed"] == 3 and len(data["rows"]) == 14
    row = next(
        r for r in data["rows"] if r["method"] == "miqpcc (contact=lcp)" and r["value"] == 0.5
    )
    report = verify(load_plan(STORED / PASSES), 300, 3)
    assert row["all"] == {"p": report.probability, "ci": list(report.ci)}
    assert row["objective"] == load_plan(STORED / PASSES).objective
    assert f"| miqpcc (contact=lcp) | Delta = 0.5 | optimal | {report.probability:.3f} [" in out


def _sdlcs() -> Path:
    """The console script installed next to this interpreter."""
    script = Path(sys.executable).parent / "sdlcs"
    assert script.is_file() and os.access(script, os.X_OK), script
    return script


def test_console_script():
    proc = subprocess.run([str(_sdlcs()), "systems"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    listed = re.findall(r"^(\w+)  \(paper Table", proc.stdout, re.M)
    assert listed == list(systems.names())


@pytest.mark.parametrize("unbuffered", ["1", ""], ids=["unbuffered", "buffered"])
def test_closed_stdout_exits_as_sigpipe(unbuffered):
    """`sdlcs systems | head -1`: no message, status 141 (128 + SIGPIPE), as a process killed
    by SIGPIPE; unbuffered, the command's own print meets the closed pipe, buffered, the flush
    at the end. The reader closes before the first line: a reader that closes after one line
    races the writer (the whole output can be in the pipe before it closes: status 0).

    Catches: the BrokenPipeError catch removed (internal error, status 4; or a traceback at
    exit, status 1 or 120), or the flush left to the interpreter (status 120, a message)."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # every write to write_end now fails with EPIPE
    env = {**os.environ, "PYTHONUNBUFFERED": unbuffered}
    try:
        proc = subprocess.run(
            [str(_sdlcs()), "systems"], stdout=write_end, stderr=subprocess.PIPE, text=True, env=env
        )
    finally:
        os.close(write_end)
    assert (proc.returncode, proc.stderr) == (141, "")


def test_a_broken_pipe_not_on_stdout_is_a_crash():
    """A BrokenPipeError from another pipe (a worker's stdin, a socket) while stdout is open:
    a crash, one line on stderr, status 4, and stdout still written after it. Catches: every
    BrokenPipeError taken for a closed stdout (status 141, the later output lost)."""
    code = (
        "import sys, sdlcs_jax._cli as c, sdlcs_jax._devices as d; "
        "d.use_host_devices = lambda *a, **k: None; "
        "c.cmd_systems = lambda a: (_ for _ in ()).throw(BrokenPipeError(32, 'Broken pipe')); "
        "print('status', c.main(['systems']), file=sys.stderr); print('kept')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout == "kept\n", proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[-1] == "status 4" and len(lines) == 2, proc.stderr
    assert lines[0].startswith("sdlcs systems: internal error: BrokenPipeError"), lines


@pytest.mark.parametrize("command", ["verify", "check"])
def test_closed_stdout_keeps_the_json_file(tmp_path, command):
    """`sdlcs verify|check ... --json F | head -0`: the samples' file is written before the
    table meets the closed pipe (status 141). Catches: the table printed before the file is
    written (the BrokenPipeError ends the command first: no file), in either command."""
    out = tmp_path / "v.json"
    plan = STORED / "cartpole_softwalls_miqpcc_d0.02.json"
    if command == "verify":
        argv = ["verify", str(plan), "--samples", "2000", "--json", str(out)]
    else:
        checks = tmp_path / "checks.toml"
        checks.write_text(
            f'[[check]]\nplan = "{plan}"\ndelta = 0.5\nmax_samples = 4000\nexpect = "PASS"\n'
        )
        argv = ["check", str(checks), "--json", str(out)]
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # the table's first line meets the pipe
    try:
        proc = subprocess.run(
            [str(_sdlcs()), *argv], stdout=write_end, stderr=subprocess.PIPE, text=True, env=env
        )
    finally:
        os.close(write_end)
    assert (proc.returncode, proc.stderr) == (141, "")
    document = json.loads(out.read_text())
    assert document["format"] == f"sdlcs-{'report' if command == 'verify' else 'check'}/1"
    if command == "verify":
        assert document["samples"] == 2000 and len(document["results"]) == 1, document


def test_solver_help_lists_the_miqp_solvers_without_cvxpy(capsys):
    """`plan --help` names every MIQP solver, from `_options.MIQP_SOLVER_NAMES`, which equals
    the planner's `MIQP_SOLVERS` (same names, same order), and imports no cvxpy (a fresh
    interpreter: this one has it already). Catches: a solver added to the planner only, a
    --solver help without the names, or the names read from MIQP_SOLVERS at --help time."""
    from sdlcs_jax._options import MIQP_SOLVER_NAMES
    from sdlcs_jax.planners.miqp import MIQP_SOLVERS

    assert MIQP_SOLVER_NAMES == tuple(MIQP_SOLVERS)
    assert main(["plan", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    shown = re.search(
        r"--solver NAME cvxpy MIQP solver for miqpcc and nominal: ([A-Z, ]+) \(", text
    )
    assert shown, text[:300]
    assert shown.group(1).split(", ") == list(MIQP_SOLVERS)
    code = "import sys; from sdlcs_jax._cli import main; main(['plan', '--help']); "
    code += "print(sorted(m for m in sys.modules if m.split('.')[0] == 'cvxpy'), file=sys.stderr)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (proc.returncode, proc.stderr) == (0, "[]\n"), proc.stderr[:300]
    assert "--solver NAME" in proc.stdout


def test_help_and_usage_errors_import_neither_jax_nor_cvxpy():
    """`sdlcs --help`, a command's --help and the usage errors argparse reports (exit 2) run
    in a fresh interpreter without importing JAX, cvxpy or SciPy (the parser parses first;
    the host devices and the work come after; `import sdlcs_jax` is light). Catches:
    `use_host_devices` (it imports JAX) or an import of the API moved back before parsing, a
    package `__init__` importing JAX, the parser's module importing `_checks` (SciPy)."""
    code = "import contextlib, io, sys; from sdlcs_jax._cli import main; s = []\n"
    code += "out, err = io.StringIO(), io.StringIO()\n"
    code += "with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):\n"
    for argv in (
        ["--help"],
        ["verify", "--help"],
        ["verify"],
        ["plan", "cartpole", "--delta", "2"],
    ):
        code += f"    s.append(main({argv!r}))\n"
    code += "print(s, sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'cvxpy', 'scipy'}))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "[0, 0, 2, 2] []\n", "")


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"sdlcs {version('sdlcs_jax')}\n"


def test_subprocess_verify(plan_dir, tmp_path):
    """Through the interpreter: the row and exit status 1 (a.json FAILs), on one XLA device
    per core (XLA_FLAGS unset: `main` asks for them before the command imports JAX).

    Catches: verify exiting 0 although a plan FAILs; `use_host_devices` not called, or
    called after the command's work has started JAX's backend (one device).
    """
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sdlcs_jax._cli",
            "verify",
            str(plan_dir / "a.json"),
            "--samples",
            "1000",
            "--quiet",
            "--json",
            str(tmp_path / "r.json"),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 1, proc.stderr  # a.json FAILs
    (result,) = json.loads((tmp_path / "r.json").read_text())["results"]
    assert result["devices"] == (os.cpu_count() or 1)
    assert "cartpole_softwalls" in proc.stdout and "P(viol)" in proc.stdout
    assert re.search(
        r"^a\s+cartpole_softwalls\s+open_loop\s+0\.5\s+1,000\s+1\.0000", proc.stdout, re.M
    )


def test_unpromised_methods_get_no_verdict(tmp_path, capsys):
    """Nominal, ERM and CCC plans promise no Delta: no verdict, and no FAIL exit status,
    however often they violate (the ERM box plan misses its terminal set half the time)."""
    plans = [STORED / "sliding_box_erm_b1000.json", STORED / "sliding_box_nominal_lcp.json"]
    out_json = tmp_path / "r.json"
    status = main(["verify", *map(str, plans), "--samples", "3000", "--json", str(out_json)])
    out = capsys.readouterr().out
    assert status == 0
    assert "NO_DELTA: the method (nominal, ERM, CCC) promises no violation probability" in out
    results = json.loads(out_json.read_text())["results"]
    assert [r["verdict"] for r in results] == ["NO_DELTA", "NO_DELTA"]
    assert [r["delta"] for r in results] == [None, None]
    assert all(r["violation_probability"] > 0.3 for r in results)
    # with a MIQPCC plan beside them, the verdicts and the exit status are its own
    fail = STORED / "cartpole_softwalls_miqpcc_d0.5.json"  # FAILs on the exact LCP
    assert main(["verify", str(plans[0]), str(fail), "--samples", "3000", "--quiet"]) == 1


def test_check_needs_a_delta_for_unpromised_methods(tmp_path, capsys):
    toml = tmp_path / "checks.toml"
    toml.write_text(
        f'[[check]]\nplan = "{STORED / "sliding_box_erm_b1000.json"}"\nexpect = "FAIL"\n'
    )
    assert main(["check", str(toml)]) == 2
    err = capsys.readouterr().err
    assert f"{toml}: check[0]: a 'erm' plan promises no violation probability" in err
    toml.write_text(toml.read_text() + 'delta = 0.2\nevents = "terminal"\n')
    assert main(["check", str(toml), "--quiet"]) == 0


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_plan_progress_on_a_terminal_and_no_limit(capfd, monkeypatch, tmp_path):
    """On a terminal: progress lines (elapsed, incumbent, bound, gap) rewritten in place with
    \\r and cleared before the summary; `--time-limit none` plans without a limit.

    Catches: progress missing on a terminal, a progress line left behind, "none" not parsed
    as no limit.
    """
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    out = tmp_path / "p.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--time-limit", "none", "-o", str(out)]
    assert main(argv) == 0
    err = terminal.getvalue()
    assert err.startswith("\rsdlcs plan: ") and "incumbent" in err and "gap" in err
    assert "bound" in err and err.endswith("\r") and err.rsplit("\r", 2)[-2].strip() == ""
    assert capfd.readouterr().out.count("\n") == 1
    assert load_plan(out).settings["time_limit"] is None


def test_plan_verbose_shows_the_solver_log(capfd, tmp_path):
    """Catches: --verbose not reaching the solver (its log is the only way to see it)."""
    out = tmp_path / "p.json"
    argv = ["plan", "cartpole_softwalls", "--delta", "0.5", "--verbose", "-o", str(out)]
    assert main(argv) == 0
    captured = capfd.readouterr()
    assert "SCIP Status" in captured.out and "presolving" in captured.out
    assert captured.out.rstrip().splitlines()[-1].startswith(f"{out}: miqpcc cartpole_softwalls")
