"""`sdlcs`: plan, verify, check and compare from the command line (thin over the public API)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import textwrap
import time
from collections.abc import Callable, Iterable
from pathlib import Path

EXAMPLES = {
    "plan": "sdlcs plan sliding_box --delta 0.1 -o verify/plans/sliding_box_miqpcc_d0.1.json",
    "verify": "sdlcs verify verify/plans --samples 100000 --json report.json",
    "report": "sdlcs report verify/plans -o report",
    "check": "sdlcs check verify/checks.toml",
    "compare": "sdlcs compare cartpole_softwalls --samples 100000 --out docs/results",
    "systems": "sdlcs systems",
    "paper-plans": "sdlcs paper-plans --out verify/plans",
}

DESCRIPTION = """\
Chance-constrained plans for stochastic linear complementarity systems, and their honest
Monte Carlo verification.

  plan     solve the paper's MIQPCC (or a baseline) for a benchmark and store the plan
  verify   estimate each stored plan's violation probability with an exact interval
  report   verify plans and write a static HTML report with figures
  check    CI gate: sequential PASS/FAIL tests listed in a checks.toml
  compare  the paper's Tables I-III: every method, one verifier, one seed
  systems  the benchmark systems and every value the paper leaves unstated
  paper-plans  (re)generate the stored plans of verify/plans at the paper's settings

Exit status: 0 all good; 1 a plan FAILS (verify) or a decided verdict differs from the
expected one (check), or planning failed (plan); 2 unusable input (a malformed plan or checks
file, an unknown system, a bad option); 3 undecided: a plan is INCONCLUSIVE (verify) or a check
spent its budget without deciding where a decision was expected (check), and nothing failed;
4 an internal error (a crash: never a verdict's status; one line on stderr, the traceback
with --verbose, which every command takes).
"""

#: Exit statuses (see DESCRIPTION).
EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_UNDECIDED = 0, 1, 2, 3
#: An unexpected exception (a bug or an environment failure): never a verdict's status.
EXIT_CRASH = 4


class UsageError(Exception):
    """Bad input: reported on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, like every other error of `sdlcs`."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


# --- option types: a bad value is a one-line usage error naming the option, exit status 2 ---

from ._checks import MAX_SAMPLES, MAX_SEED  # noqa: E402  (one definition for CLI and files)
from ._options import (  # noqa: E402
    CONTACT_FORMS,
    EVENTS,
    FAMILYWISE,
    FEEDBACK_MODES,
    METHODS,
    SIGMA_X_MODES,
    SIGMA_Y_MODES,
)


def _number(what: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if math.isnan(value) or not ok(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    return parse


def _integer(what: str, lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"expected {what} at most {hi}, got {text}")
        return value

    return parse


_positive = _number("a positive number", lambda v: 0 < v < math.inf)
_seconds = _number("a positive number of seconds", lambda v: 0 < v < math.inf)
_nonneg = _number("a non-negative number", lambda v: 0 <= v < math.inf)


def _time_limit(text: str) -> float | None:
    """Seconds, or "none" for no limit (sdlcs plan)."""
    if text.strip().lower() == "none":
        return None
    return _number("a positive number of seconds or 'none'", lambda v: 0 < v < math.inf)(text)


_delta = _number("a probability in (0, 0.5]", lambda v: 0 < v <= 0.5)
_unit = _number("a number in (0, 1)", lambda v: 0 < v < 1)
_gap = _number("a relative gap in [0, 1)", lambda v: 0 <= v < 1)
# CCC's bounds -sigma Phi^-1(Dz) <= y <= sigma Phi^-1(Dz) are empty below Dz = 0.5
_delta_z = _number("a number in [0.5, 1)", lambda v: 0.5 <= v < 1)
_samples = _integer("a positive integer", 1, MAX_SAMPLES)
_seed = _integer("a non-negative integer", 0, MAX_SEED)


def _contact_model(text: str):
    from .contact import parse

    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("contact_model: ")) from None


_CONTACT_MODEL_HELP = (
    "how the simulated system resolves contact: exact (default: the exact LCP, the paper's "
    "model and the verdict CI checks), margin:M (contact acts within M of the surface; "
    "margin:M1,M2,... one per channel) or regularised:CFM (constraint-force mixing, F + CFM "
    "I), as physics engines do; a sensitivity study, not the planner's --contact form"
)


def _horizon(text: str) -> int:
    from ._task import MAX_HORIZON

    return _integer("a positive integer", 1, MAX_HORIZON)(text)


def _parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(
        prog="sdlcs",
        description=DESCRIPTION,
        epilog="examples:\n" + "\n".join(f"  {v}" for v in EXAMPLES.values()),
        formatter_class=fmt,
    )
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--verbose", action="store_true", help="on an internal error, print the traceback"
    )

    def add(name, help_, description):
        return sub.add_parser(
            name,
            help=help_,
            description=textwrap.dedent(description),
            epilog=f"example:\n  {EXAMPLES[name]}",
            formatter_class=fmt,
            parents=[common],
            conflict_handler="resolve",  # a command may define its own --verbose
        )

    pl = add(
        "plan",
        "plan a benchmark and write the plan file",
        """\
        Plan SYSTEM at joint violation probability DELTA and write a self-contained plan
        file (JSON, format sdlcs-plan/1). Methods: miqpcc (the paper's chance-constrained
        MIQP, default), nominal (noise-free contact-implicit MIQP), erm (Drnach and Zhao
        2021), ccc (Drnach, Zhang and Zhao 2021).""",
    )
    pl.add_argument("system", help="benchmark name (see `sdlcs systems`)")
    pl.add_argument("--delta", type=_delta, required=True, help="joint violation probability")
    pl.add_argument("--method", default="miqpcc", choices=METHODS)
    pl.add_argument("--solver", default="SCIP", help="cvxpy MIQP solver (default SCIP)")
    pl.add_argument(
        "--time-limit",
        type=_time_limit,
        default=60.0,
        metavar="SECONDS",
        help="solver time limit in all (default 60, as paper-plans; 'none': no limit); at the "
        "limit the best plan found is written with its gap (status time_limit)",
    )
    pl.add_argument("--mip-gap", type=_gap, default=1e-4, help="relative MIP gap (1e-4)")
    pl.add_argument("--beta", type=_nonneg, default=1e3, help="ERM weight (erm, ccc)")
    pl.add_argument(
        "--delta-z",
        type=_delta_z,
        default=0.5,
        help="CCC risk Delta_z (ccc; in [0.5, 1): below 0.5 no contact is possible)",
    )
    pl.add_argument("--sigma-y", choices=SIGMA_Y_MODES, default=None)
    pl.add_argument(
        "--contact",
        choices=CONTACT_FORMS,
        default="paper",
        help="contact form: the paper's epsilon band, or y = 0 as the exact LCP",
    )
    pl.add_argument(
        "--sigma-x",
        choices=SIGMA_X_MODES,
        default="paper",
        help="state covariance: the paper's (lambda deterministic), or along the plan's own "
        "contact modes, re-planned to a fixed point (miqpcc)",
    )
    pl.add_argument(
        "--feedback",
        choices=FEEDBACK_MODES,
        default="none",
        help="none: the paper's open-loop inputs; lqr: a policy, inputs planned with TV-LQR "
        "gains along the plan's modes (closed-loop covariance, input chance constraints; "
        "miqpcc; docs/feedback.md)",
    )
    pl.add_argument("--u-bound", type=_positive, default=None, help="override the input bound")
    pl.add_argument(
        "--lambda-u",
        type=_positive,
        nargs="+",
        default=None,
        metavar="L",
        help="lambda upper bound, one value or one per channel",
    )
    pl.add_argument("--horizon", type=_horizon, default=None, help="override the horizon N")
    pl.add_argument("-o", "--output", required=True, help="plan file to write")
    pl.add_argument(
        "--quiet", action="store_true", help="no progress and no summary line (errors only)"
    )
    pl.add_argument(
        "--verbose", action="store_true", help="the solvers' own logs (CVXPY, SCIP) on stdout"
    )
    cg = pl.add_argument_group(
        "certified plans (miqpcc)",
        "--certify: calibrate the plan's back-offs on samples of calibration seeds, then "
        "certify P(violation) <= DELTA on fresh samples of an independent certificate seed "
        "(docs/certify.md). A plan that fails its certificate is not written (exit 1).",
    )
    cg.add_argument("--certify", action="store_true", help="calibrate and certify the plan")
    cg.add_argument(
        "--calibration-samples", type=_samples, default=50_000, help="per calibration (5e4)"
    )
    cg.add_argument("--calibration-seed", type=_seed, default=1, help="first calibration seed")
    cg.add_argument(
        "--certificate-samples", type=_samples, default=100_000, help="certificate rollouts"
    )
    cg.add_argument("--certificate-seed", type=_seed, default=1_000_003)
    cg.add_argument(
        "--certificate-method", choices=("clopper_pearson", "sequential"), default="clopper_pearson"
    )
    cg.add_argument(
        "--certify-iterations", type=_horizon, default=6, help="most re-plans of the loop (6)"
    )

    ve = add(
        "verify",
        "Monte Carlo verification of stored plans",
        """\
        Verify every plan file given (directories are searched for *.json). Prints one row
        per plan: the planned Delta, the estimated violation probability with its exact
        (Clopper-Pearson) interval, and the verdict: PASS if the interval lies below Delta,
        FAIL if above, INCONCLUSIVE otherwise; NO_DELTA for nominal, ERM and CCC plans,
        which promise no violation probability (test them with `sdlcs check` and a delta).
        Each plan draws its own random numbers, derived from --seed and the plan's content.
        Exit status 1 if any plan FAILS, else 3 if any is INCONCLUSIVE (raise --samples),
        else 0; 2 on unusable input.""",
    )
    ve.add_argument("paths", nargs="+", metavar="PLAN_OR_DIR")
    ve.add_argument("--samples", type=_samples, default=100_000, help="rollouts per plan (1e5)")
    ve.add_argument("--seed", type=_seed, default=0)
    ve.add_argument("--confidence", type=_unit, default=0.95)
    ve.add_argument(
        "--events",
        choices=EVENTS,
        default="all",
        help="which constraints count: all (default) or the terminal set",
    )
    ve.add_argument(
        "--json",
        dest="json_out",
        default=None,
        metavar="OUT",
        help="also write a JSON report (format sdlcs-report/1)",
    )
    ve.add_argument(
        "--recheck-certificate",
        action="store_true",
        help="re-run each certified plan's certificate samples and compare the counts "
        "(exit 1 on a mismatch)",
    )
    ve.add_argument(
        "--count-solutions",
        action="store_true",
        help="count LCPs with several solutions (slower; enumeration)",
    )
    ve.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="also write the HTML report of `sdlcs report` to DIR (exact contact model only)",
    )
    ve.add_argument(
        "--contact-model",
        type=_contact_model,
        default=None,
        metavar="MODEL",
        help=_CONTACT_MODEL_HELP,
    )
    ve.add_argument("--quiet", action="store_true", help="no progress bars")
    where = ve.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="count the samples on the Dask cluster of this scheduler, e.g. tls://host:8786 "
        "(needs sdlcs_jax[cluster]; same numbers; see docs/cluster.md: never expose an "
        "unsecured scheduler)",
    )
    where.add_argument(
        "--local-cluster",
        type=_integer("a positive number of workers", 1, 1024),
        default=None,
        metavar="N",
        help="count the samples on a local Dask cluster of N worker processes (127.0.0.1 only)",
    )

    rp = add(
        "report",
        "verify plans and write a static HTML report",
        """\
        Verify every plan file given (directories are searched for *.json) as `sdlcs
        verify` does, and write a self-contained HTML report to DIR: DIR/index.html lists
        the plans, FAILs first, and plots the obtained against the planned Delta; a page
        per plan shows the sampled trajectories against the state bounds, where and when
        the violations happen, the input and contact-force plans, mode agreement, the
        noise-free replay against the plan, and the plan's settings and provenance. It
        opens from the file: no server, no network. Every plan file is validated before
        any work; the report is written whole or not at all, and DIR must be new, empty
        or an earlier report. Needs matplotlib: pip install 'sdlcs_jax[report]'.
        Exit status 0 once written, FAILs included (gate CI with `sdlcs check`).""",
    )
    rp.add_argument("paths", nargs="+", metavar="PLAN_OR_DIR")
    rp.add_argument("-o", "--output", required=True, metavar="DIR", help="report directory")
    rp.add_argument("--samples", type=_samples, default=100_000, help="rollouts per plan (1e5)")
    rp.add_argument("--seed", type=_seed, default=0)
    rp.add_argument("--quiet", action="store_true", help="no progress bars, no summary line")

    ch = add(
        "check",
        "run the sequential CI checks of a checks.toml",
        """\
        Each [[check]] entry names a plan (relative to the TOML file), the bound delta
        (default: the plan's Delta), confidence, max_samples, seed, events and the
        expected verdict (PASS, FAIL or INCONCLUSIVE). The anytime-valid sequential test
        looks at fixed sample counts (1024 * ceil(2^(j/4)), then max_samples) and stops as
        soon as it decides; a decision is wrong with probability at most 1 - confidence.
        Each row shows the samples and looks used and the confidence sequence's interval
        at the stopping time (each end a one-sided bound at the confidence, valid although
        the test stopped when it had decided).

        Exit status: 0 every verdict as expected; 1 a decided verdict (PASS or FAIL) differs
        from the expected one; 3 no contradiction, but an entry ran out of budget
        (INCONCLUSIVE) where a decision was expected: raise its max_samples and re-run with
        the same seed (that continues the same test, and keeps its guarantee). Do not
        re-run with new seeds until it passes: each new seed is a new chance of a wrong
        verdict, and the guarantee is void.""",
    )
    ch.add_argument("checks", help="path to checks.toml")
    ch.add_argument(
        "--familywise",
        choices=FAMILYWISE,
        default="none",
        help="bonferroni: test each of the m entries at (1 - confidence) / m, so that the "
        "probability of any wrong verdict in the file is at most 1 - confidence",
    )
    ch.add_argument(
        "--json",
        dest="json_out",
        default=None,
        metavar="OUT",
        help="also write the results as JSON (format sdlcs-check/1)",
    )
    ch.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="also write a static HTML report: each entry's interval at the stopping time "
        "against its delta, MISMATCHes first (needs matplotlib)",
    )
    ch.add_argument("--quiet", action="store_true", help="no progress bars")

    co = add(
        "compare",
        "the paper's comparison table for one benchmark",
        """\
        Plan every method at the paper's settings (MIQPCC at the paper's Delta values, the
        nominal noise-free plan, ERM at beta = 1e3, 1e4, 1e5, CCC at Delta_z = 0.5), or
        load them from --plans,
        verify each with the same sample count and seed, on all constraints and on the
        terminal set alone (as the paper judges its baselines), and write Markdown and
        JSON tables.""",
    )
    co.add_argument("system")
    co.add_argument("--samples", type=_samples, default=100_000)
    co.add_argument("--seed", type=_seed, default=0)
    co.add_argument("--plans", default=None, help="directory of stored plans to reuse")
    co.add_argument("--time-limit", type=_seconds, default=60.0, help="per MIQP solve [s]")
    co.add_argument("--out", default=".", help="directory for <system>.md and <system>.json")
    co.add_argument(
        "--contact-model",
        type=_contact_model,
        default=None,
        metavar="MODEL",
        help=_CONTACT_MODEL_HELP,
    )
    co.add_argument("--quiet", action="store_true", help="no progress bars")

    add("systems", "list the benchmark systems", "List the benchmarks and their chosen values.")

    pp = add(
        "paper-plans",
        "plan every benchmark at the paper's settings",
        """\
        Plan the three benchmarks at every Delta of the paper's tables (MIQPCC), the
        nominal noise-free plan and the baselines (ERM at beta = 1e3, 1e4, 1e5; CCC at
        Delta_z = 0.5), writing one plan file each, named
        <system>_<method>[_lcp]_<d|b|z><value>.json (<system>_nominal[_lcp].json for the
        nominal plan; _lcp: contact="lcp"). This is how verify/plans is made.""",
    )
    pp.add_argument("--out", default="verify/plans", help="directory (default verify/plans)")
    pp.add_argument("--systems", nargs="+", default=None, metavar="SYSTEM")
    pp.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        choices=METHODS,
        help="methods to plan (default all four)",
    )
    pp.add_argument(
        "--contacts",
        nargs="+",
        default=list(CONTACT_FORMS),
        choices=CONTACT_FORMS,
        help="MIQPCC and nominal contact forms to plan (default both)",
    )
    pp.add_argument("--time-limit", type=_seconds, default=60.0, help="per MIQP solve [s] (60)")
    pp.add_argument("--quiet", action="store_true", help="no line per plan written")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    from ._devices import use_host_devices

    use_host_devices()  # one XLA device per core: verify shards its samples over them
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0), or a usage error argparse has reported (2)
        return exc.code if isinstance(exc.code, int) else 2
    if args.version:
        from . import __version__

        print(f"sdlcs {__version__}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return {
            "plan": _cmd_plan,
            "verify": _cmd_verify,
            "report": _cmd_report,
            "check": _cmd_check,
            "compare": _cmd_compare,
            "systems": _cmd_systems,
            "paper-plans": _cmd_paper_plans,
        }[args.command](args)
    except UsageError as exc:
        print(f"sdlcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # a crash: its own status, never a verdict's
        if getattr(args, "verbose", False):
            import traceback

            traceback.print_exc()
        line = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"sdlcs {args.command}: internal error: {type(exc).__name__}: {line}"
            + ("" if getattr(args, "verbose", False) else " (--verbose for the traceback)"),
            file=sys.stderr,
        )
        return EXIT_CRASH


# --- helpers -------------------------------------------------------------------------------


def _progress(args) -> bool | None:
    return False if getattr(args, "quiet", False) else None


def _collect_plans(paths: list[str]) -> list[Path]:
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.rglob("*.json"))
            if not found:
                raise UsageError(f"{p}: no *.json plan files in this directory")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise UsageError(f"{p}: no such file or directory")
    return files


def _load_all(files: list[Path]):
    from ._errors import PlanFileError
    from ._plan_io import load_plan

    plans = []
    for f in files:
        try:
            plans.append(load_plan(f))
        except PlanFileError as exc:
            raise UsageError(str(exc)) from None
    return plans


def _write(write, *args) -> None:
    try:
        write(*args)
    except OSError as exc:
        raise UsageError(f"cannot write: {exc}") from None


def _fmt_p(p: float) -> str:
    return f"{p:.4f}" if p >= 1e-3 or p == 0 else f"{p:.2e}"


def _table(rows: list[list[str]], header: list[str]) -> str:
    """The rows under their header, in aligned columns (rich), plain text at any width."""
    import io

    from rich.box import Box
    from rich.console import Console
    from rich.table import Table

    rule = Box("    \n    \n -- \n    \n    \n    \n    \n    \n", ascii=True)
    table = Table(box=rule, show_edge=False, pad_edge=False, padding=(0, 1, 0, 0), header_style="")
    for name in header:
        table.add_column(name, no_wrap=True)
    for row in rows:
        table.add_row(*(str(c) for c in row))
    out = io.StringIO()  # no terminal: no colour, no wrapping, the same text in a pipe
    Console(file=out, width=10_000, color_system=None, emoji=False, markup=False).print(table)
    return "\n".join(line.rstrip() for line in out.getvalue().splitlines())


# --- commands ------------------------------------------------------------------------------


def _task_options(args) -> dict:
    opts = {}
    if args.sigma_y is not None:
        opts["sigma_y"] = args.sigma_y
    if args.lambda_u is not None:
        opts["lambda_u"] = args.lambda_u[0] if len(args.lambda_u) == 1 else tuple(args.lambda_u)
    if args.horizon is not None:
        opts["horizon"] = args.horizon
    if args.u_bound is not None:
        opts["u_bound"] = args.u_bound
    return opts


def _cmd_plan(args) -> int:
    from . import systems
    from ._errors import PlanningError
    from ._plan_io import save_plan
    from .planners import make_plan

    if args.system not in systems.names():
        raise UsageError(f"unknown system {args.system!r}; expected one of {systems.names()}")
    try:
        system, task = systems.get(args.system, args.delta, **_task_options(args))
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None
    if args.certify:
        return _certify_plan(args, system, task)
    try:
        plan = make_plan(
            system,
            task,
            args.method,
            solver=args.solver,
            time_limit=args.time_limit,
            mip_gap=args.mip_gap,
            beta=args.beta,
            delta_z=args.delta_z,
            contact=args.contact,
            sigma_x=args.sigma_x,
            feedback=args.feedback,
            verbose=args.verbose,
            **_plan_progress(args),
        )
    except PlanningError as exc:
        # the message carries the pre-check's summary (`exc.diagnosis` has every finding)
        _ProgressLine.close(args)
        print(f"sdlcs plan: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:  # a setting the option types above do not catch
        raise UsageError(str(exc)) from None
    finally:
        _ProgressLine.close(args)
    _write(save_plan, plan, args.output)
    if not args.quiet:
        print(
            f"{args.output}: {plan.method} {args.system} delta={task.delta} "
            f"status={plan.status} objective={plan.objective:.6g} gap={plan.gap:.2g} "
            f"time={plan.solve_time:.1f}s solver={plan.solver}"
        )
    return 0


def _certify_plan(args, system, task) -> int:
    """`sdlcs plan --certify`: the certified plan is written only where it PASSes."""
    from ._certify import certify
    from ._errors import PlanningError
    from ._plan_io import save_plan

    if args.method != "miqpcc":
        raise UsageError("--certify: only --method miqpcc plans are calibrated and certified")
    try:
        result = certify(
            system,
            task,
            contact=args.contact,
            time_limit=20.0 if args.time_limit is None else args.time_limit,
            calibration_samples=args.calibration_samples,
            calibration_seed=args.calibration_seed,
            certificate_samples=args.certificate_samples,
            certificate_seed=args.certificate_seed,
            method=args.certificate_method,
            iterations=args.certify_iterations,
            solver=args.solver,
            mip_gap=args.mip_gap,
        )
    except PlanningError as exc:
        print(f"sdlcs plan: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    c = result.certificate
    line = (
        f"certificate {c.verdict}: {c.violations} of {c.samples:,} violated (seed {c.seed}), "
        f"{c.confidence:.0%} interval [{_fmt_p(c.interval[0])}, {_fmt_p(c.interval[1])}] vs "
        f"delta={task.delta}; {c.iterations} planner runs, stop: {result.stop_reason}; "
        f"cost {result.plan.objective:.6g} (uniform plan {result.uniform.objective:.6g})"
    )
    if not result.certified:
        print(f"sdlcs plan: not certified, no plan written: {line}", file=sys.stderr)
        return EXIT_FAIL
    _write(save_plan, result.plan, args.output)
    if not args.quiet:
        print(f"{args.output}: {line}")
    return 0


def _certificate_lines(files, plans, recheck: bool) -> tuple[list[str], bool]:
    """One line per plan with a certificate (and its re-check where asked); any mismatch?"""
    from ._certify import recheck as recheck_plan

    lines, bad = [], False
    for path, plan in zip(files, plans, strict=True):
        c = plan.certificate
        if c is None:
            continue
        lines.append(
            f"certificate {path.stem}: {c.verdict} ({c.method}) {c.violations} of "
            f"{c.samples:,}, seed {c.seed}, {c.confidence:.0%} interval "
            f"[{_fmt_p(c.interval[0])}, {_fmt_p(c.interval[1])}] vs delta {c.delta:g}; "
            f"calibration seeds {list(c.calibration_seeds)}, {c.iterations} runs"
        )
        if recheck:
            same, msg = recheck_plan(plan)
            bad |= not same
            lines.append(f"  {msg}")
    return lines, bad


class _ProgressLine:
    """One line on stderr, rewritten in place while the MIQP solver runs (a terminal only):
    elapsed seconds, the incumbent's cost, the dual bound and the gap."""

    def __init__(self, stream):
        self.stream, self.start, self.width = stream, time.perf_counter(), 0

    def __call__(self, p) -> None:
        cost = "-" if not math.isfinite(p.incumbent) else f"{p.incumbent:.6g}"
        bound = "-" if not math.isfinite(p.bound) else f"{p.bound:.6g}"
        gap = "-" if not math.isfinite(p.gap) else f"{100 * p.gap:.2f} %"
        text = (
            f"sdlcs plan: {time.perf_counter() - self.start:6.1f} s  incumbent {cost}  "
            f"bound {bound}  gap {gap}"
        )
        self.stream.write("\r" + text.ljust(self.width))
        self.stream.flush()
        self.width = len(text)

    @staticmethod
    def close(args) -> None:
        line = getattr(args, "_progress_line", None)
        if line is not None and line.width:
            line.stream.write("\r" + " " * line.width + "\r")
            line.stream.flush()
            line.width = 0


def _plan_progress(args) -> dict:
    """The `progress` option of `sdlcs plan`: a line on stderr where it is a terminal (and
    neither --quiet nor --verbose), else none (the MIQP planners only)."""
    if args.quiet or args.verbose or args.method not in ("miqpcc", "nominal"):
        return {}
    if not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return {}
    args._progress_line = _ProgressLine(sys.stderr)
    return {"progress": args._progress_line}


def _verify_row(path: Path, plan, report) -> list[str]:
    lo, hi = report.ci
    return [
        path.stem,
        plan.system.name,
        plan.method,
        "-" if report.planned_delta is None else f"{report.planned_delta:g}",
        f"{report.samples:,}",
        _fmt_p(report.probability),
        f"[{_fmt_p(lo)}, {_fmt_p(hi)}]",
        report.verdict,
        str(report.lcp_failures),
        f"{report.mode_agreement_acting:.3f}",
        f"{report.replay_max_dev:.2e}",
        f"{report.rollouts_per_s / 1e3:,.0f}k",
    ]


_VERIFY_HEADER = [
    "plan",
    "system",
    "method",
    "delta",
    "samples",
    "P(viol)",
    "CI",
    "verdict",
    "lcp_fail",
    "modes",
    "replay_dev",
    "rollouts/s",
]


def _cmd_verify(args) -> int:
    from ._report import VerifyRecord, verify_document, write_document
    from ._verify import FAIL, INCONCLUSIVE, verify
    from .contact import parse

    files = _collect_plans(args.paths)
    plans = _load_all(files)  # everything validated before any work or output
    model = parse(args.contact_model)
    for path, plan in zip(files, plans, strict=True):
        try:
            model.validate(plan.system.nc, f"--contact-model {model.name}")
        except ValueError as exc:
            raise UsageError(f"{path}: {exc}") from None
    if args.report and not model.is_exact:
        raise UsageError(
            f"--report: the HTML report shows the exact contact model; drop --report or "
            f"--contact-model {model.name}"
        )
    keep = _report_ready(args.report, args.samples) if args.report else {}
    rows, records, reports = [], [], []
    settings = dict(
        confidence=args.confidence,
        events=args.events,
        count_solutions=args.count_solutions,
        progress=_progress(args),
        **keep,
    )
    verified: Iterable
    if args.scheduler or args.local_cluster:
        if not model.is_exact:
            raise UsageError(
                f"--scheduler/--local-cluster: the cluster counts the exact contact model; "
                f"drop --contact-model {model.name} or run it locally"
            )
        verified = _verify_on_cluster(args, files, settings)  # validated: sent as text
    else:
        verified = (
            verify(plan, args.samples, args.seed, contact_model=model, **settings) for plan in plans
        )
    for path, plan, report in zip(files, plans, verified, strict=True):
        row = _verify_row(path, plan, report)
        rows.append(row if model.is_exact else [*row, report.contact_model])
        records.append(VerifyRecord(str(path), plan, report))
        reports.append(report)
    print(_table(rows, _VERIFY_HEADER if model.is_exact else [*_VERIFY_HEADER, "contact"]))
    print(
        f"\n{args.samples:,} samples per plan, seed {args.seed}, events={args.events}, "
        f"{args.confidence:.0%} Clopper-Pearson intervals; verdict vs the planned delta."
    )
    if not model.is_exact:
        print(
            f"Contact model {model.name}: not the exact LCP the plans are judged on (a "
            "sensitivity study of the simulator; the verdicts CI checks use contact model exact)."
        )
    cert_lines, cert_bad = _certificate_lines(files, plans, args.recheck_certificate)
    if cert_lines:
        print("\n" + "\n".join(cert_lines))
    slacks = sorted({c for r in reports for c in r.mode_channels_left_out})
    if slacks:
        print(
            "modes: samples whose contact modes equal the plan's at every step, jointly over "
            "the channels whose force acts on the state (left out: the slack(s) "
            f"{', '.join(slacks)}, "
            "whose mode a sticking LCP leaves free; per channel in --json and the report)."
        )
    if any(r.report.planned_delta is None for r in records):
        print(
            "NO_DELTA: the method (nominal, ERM, CCC) promises no violation probability; "
            "judge it with `sdlcs check` and a delta of your own."
        )
    if args.json_out:
        document = verify_document(
            records,
            samples=args.samples,
            seed=args.seed,
            confidence=args.confidence,
            events=args.events,
            contact_model=model.name,
        )
        _write(write_document, args.json_out, document)
    if args.report:
        print(f"HTML report: {_write_report(args.report, files, plans, reports)}")
    if any(r.verdict == FAIL for r in reports) or cert_bad:
        return EXIT_FAIL
    return EXIT_UNDECIDED if any(r.verdict == INCONCLUSIVE for r in reports) else EXIT_OK


def _verify_on_cluster(args, files, settings: dict) -> list:
    """`verify_many` on the Dask scheduler of --scheduler, or a --local-cluster of N workers."""
    if not args.verbose:  # Dask logs at INFO; read before distributed is imported, inherited
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")  # by the local workers
    try:
        from distributed import Client
    except ImportError:
        raise UsageError(
            "--scheduler and --local-cluster need dask.distributed: "
            "pip install 'sdlcs_jax[cluster]'"
        ) from None
    from ._cluster import local_cluster, verify_many

    cluster = local_cluster(args.local_cluster) if args.local_cluster else None
    try:
        try:
            client = Client(cluster if cluster is not None else args.scheduler, timeout="20s")
        except (OSError, ValueError, TypeError) as exc:
            raise UsageError(f"--scheduler {args.scheduler}: cannot connect: {exc}") from None
        with client:
            return verify_many(files, args.samples, args.seed, client=client, **settings)
    finally:
        if cluster is not None:
            cluster.close()


def _report_ready(out_dir: str, samples: int) -> dict:
    """Fail before any work if the report cannot be written (no matplotlib, DIR in use);
    return the `verify` arguments that keep what the report draws."""
    from ._errors import MissingDependencyError
    from ._report import check_output_dir, report_sampling, require_matplotlib

    try:
        require_matplotlib()
        check_output_dir(out_dir)
    except (MissingDependencyError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    return report_sampling(samples)


def _write_report(out_dir: str, files: list[Path], plans, reports: Iterable) -> Path:
    """Write the report; `reports` may be a generator that verifies as the pages are drawn."""
    from ._report import ReportEntry, write_report

    entries = (
        ReportEntry(f.stem, plan, report, str(f))
        for f, plan, report in zip(files, plans, reports, strict=True)
    )
    try:
        return write_report(out_dir, entries)
    except OSError as exc:
        raise UsageError(f"cannot write the report: {exc}") from None


def _write_check_report(out_dir: str, path: Path, outcomes, args, bound: float) -> Path:
    from ._report import write_check_report

    try:
        return write_check_report(
            out_dir,
            outcomes,
            checks_file=path,
            familywise=args.familywise,
            family_error_bound=bound,
        )
    except OSError as exc:
        raise UsageError(f"cannot write the report: {exc}") from None


def _cmd_report(args) -> int:
    from ._report import VERDICT_ORDER
    from ._verify import verify

    files = _collect_plans(args.paths)
    plans = _load_all(files)  # everything validated before any work or output
    keep = _report_ready(args.output, args.samples)
    reports = []

    def verified():  # one plan at a time: its page is drawn while the next is verified
        for plan in plans:
            reports.append(verify(plan, args.samples, args.seed, progress=_progress(args), **keep))
            yield reports[-1]

    index = _write_report(args.output, files, plans, verified())
    if not args.quiet:
        tally = [(v, sum(r.verdict == v for r in reports)) for v in VERDICT_ORDER]
        print(f"{index}: {len(reports)} plan(s): " + ", ".join(f"{n} {v}" for v, n in tally if n))
    return 0


def _cmd_check(args) -> int:
    from ._checks import ChecksFileError, family_error_bound, read_checks, run_checks
    from ._report import check_document, write_document
    from ._verify import planned_delta

    path = Path(args.checks)
    try:
        specs = read_checks(path)
    except ChecksFileError as exc:
        raise UsageError(str(exc)) from None
    for spec in specs:
        if not spec.plan.is_file():
            raise UsageError(f"{path}: plan {spec.plan} does not exist")
    plans = _load_all([s.plan for s in specs])
    for i, (spec, plan) in enumerate(zip(specs, plans, strict=True)):
        if spec.delta is None and planned_delta(plan) is None:
            raise UsageError(
                f"{path}: check[{i}]: a {plan.method!r} plan promises no violation "
                "probability; give the bound to test as delta"
            )
    if args.report:
        _report_ready(args.report, 0)
    outcomes = run_checks(specs, plans, familywise=args.familywise, progress=_progress(args))
    rows = []
    for o in outcomes:
        r = o.result
        rows.append(
            [
                o.spec.plan.stem,
                f"{r.delta:g}",
                r.events,
                f"{r.samples:,}",
                str(r.looks),
                _fmt_p(r.probability),
                f"[{_fmt_p(r.ci[0])}, {_fmt_p(r.ci[1])}]",
                r.verdict,
                o.spec.expect,
                "ok" if o.as_expected else ("MISMATCH" if o.contradicts else "UNDECIDED"),
            ]
        )
    header = [
        "plan",
        "delta",
        "events",
        "samples",
        "looks",
        "P(viol)",
        "interval",
        "verdict",
        "expected",
        "",
    ]
    print(_table(rows, header))
    matched = sum(o.as_expected for o in outcomes)
    contradictions = sum(o.contradicts for o in outcomes)
    undecided = len(outcomes) - matched - contradictions
    bound = family_error_bound(outcomes)
    print(
        f"\n{matched}/{len(outcomes)} checks as expected"
        + (f", {contradictions} contradicted" if contradictions else "")
        + (f", {undecided} undecided (raise max_samples, same seed)" if undecided else "")
        + f". Interval: the confidence sequence at the stopping time. Family-wise "
        f"({args.familywise}): P(any wrong verdict) <= {bound:.3g}."
    )
    if args.json_out:
        document = check_document(
            path, outcomes, familywise=args.familywise, family_error_bound=bound
        )
        _write(write_document, args.json_out, document)
    if args.report:
        print(f"HTML report: {_write_check_report(args.report, path, outcomes, args, bound)}")
    if contradictions:
        return EXIT_FAIL
    return EXIT_UNDECIDED if undecided else EXIT_OK


def _cmd_compare(args) -> int:
    from . import systems
    from .paper import compare

    if args.system not in systems.names():
        raise UsageError(f"unknown system {args.system!r}; expected one of {systems.names()}")
    if args.contact_model is not None:
        try:
            args.contact_model.validate(systems.get(args.system)[0].nc, "--contact-model")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    md, _ = compare(
        args.system,
        samples=args.samples,
        seed=args.seed,
        plans_dir=args.plans,
        out_dir=args.out,
        time_limit=args.time_limit,
        progress=_progress(args),
        contact_model=args.contact_model,
    )
    print(md)
    return 0


def _cmd_systems(args) -> int:
    from . import systems

    for name in systems.names():
        b = systems.benchmark(name)
        print(f"{name}  (paper Table {b.table}): {b.summary}")
        print(f"  paper Delta values: {', '.join(f'{d:g}' for d in b.paper_deltas)}")
        for key, (value, why) in b.unstated.items():
            shown = "none" if value is None else value
            print(f"  unstated {key} = {shown}: {why}")
    return 0


def _cmd_paper_plans(args) -> int:
    from . import systems
    from .paper import write_paper_plans

    for name in args.systems or ():
        if name not in systems.names():
            raise UsageError(f"unknown system {name!r}; expected one of {systems.names()}")
    write_paper_plans(
        args.out,
        args.systems,
        args.methods,
        contacts=args.contacts,
        time_limit=args.time_limit,
        log=(lambda *_: None) if args.quiet else print,
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
