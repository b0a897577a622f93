"""`sdlcs plan` (with `--certify` and the progress line), `sdlcs systems`, `sdlcs paper-plans`."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from ._common import EXIT_FAIL, EXIT_INTERRUPTED, UsageError, fmt_p, output_ready, write_or_fail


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


def cmd_plan(args) -> int:
    start = time.perf_counter()  # the summary's time: the command's wall time
    from .. import systems
    from .._errors import PlanningError
    from .._plan_io import save_plan
    from ..planners import make_plan

    if args.system not in systems.names():
        raise UsageError(f"unknown system {args.system!r}; expected one of {systems.names()}")
    output_ready(args.output, "-o")  # before any work: the plan is written after the solve
    _check_lambda_u(args, systems.benchmark(args.system))
    try:
        system, task = systems.get(args.system, args.delta, **_task_options(args))
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None
    feedback_forces = _feedback_forces(args)
    _check_solver(args)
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
            **feedback_forces,
            first_point=args.first_point,
            threads=args.threads,
            **({"race": args.race} if args.race else {}),
            **_formulation(args),
            verbose=args.verbose,
            **_plan_progress(args),
        )
    except PlanningError as exc:
        # the message carries the pre-check's summary (`exc.diagnosis` has every finding)
        _ProgressLine.close(args)
        print(f"sdlcs plan: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # before a point, or between the solves of a fixed point
        _ProgressLine.close(args)
        print("sdlcs plan: interrupted (SIGINT) without a plan; none written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:  # a setting the option types above do not catch
        raise UsageError(str(exc)) from None
    finally:
        _ProgressLine.close(args)
    write_or_fail(save_plan, plan, args.output)
    if plan.status == "interrupted":  # SCIP took the Ctrl-C itself and returned its point
        print(
            f"sdlcs plan: interrupted (SIGINT); the plan so far written to {args.output} "
            f"(status=interrupted objective={plan.objective:.6g} gap={plan.gap:.2g})",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(
            f"{args.output}: {plan.method} {args.system} delta={task.delta} "
            f"status={plan.status} objective={plan.objective:.6g} gap={plan.gap:.2g} "
            f"time={time.perf_counter() - start:.1f}s solve_time={plan.solve_time:.1f}s "
            f"solver={plan.solver}"
        )
    return 0


def _formulation(args) -> dict:
    """`--formulation` / `--mode-counts` / `--branching`, passed on only where taken (the
    default plan's record stays as it was)."""
    options: dict = {}
    if args.formulation != "big_m":
        options["formulation"] = args.formulation
    if args.mode_counts:
        options["mode_counts"] = args.mode_counts  # True, or "auto" (with the hull only)
    if args.branching != "scip":
        options["branching"] = args.branching
    return options


def _check_lambda_u(args, benchmark) -> None:
    """`--lambda-u`: one value, or one per contact channel of the system."""
    if args.lambda_u is None or len(args.lambda_u) == 1:
        return
    nc = benchmark.system().nc
    if len(args.lambda_u) != nc:
        raise UsageError(
            f"argument --lambda-u: expected one value, or {nc} (one per contact channel of "
            f"{args.system}), got {len(args.lambda_u)}"
        )


def _check_solver(args) -> None:
    """`--solver`, where the method takes it (miqpcc, nominal): a cvxpy MIQP solver that is
    installed, refused before any work (it was "planning failed", exit 1, after the set-up)."""
    from .._errors import SolverMissingError
    from ..planners.miqp import check_solver

    if args.method not in ("miqpcc", "nominal"):
        return  # erm and ccc ignore it (IPOPT through CasADi)
    try:
        check_solver(args.solver)
    except SolverMissingError as exc:
        if str(args.solver).upper() == "SCIP":  # the default: the environment, not an argument
            raise UsageError(
                f"the default solver SCIP is not installed: pip install pyscipopt ({exc}; or "
                "name an installed one with --solver)"
            ) from None
        raise UsageError(f"argument --solver: {exc}") from None


def _feedback_forces(args) -> dict:
    """`--feedback-forces`, which only a planned policy (`--feedback lqr`) takes."""
    if args.feedback_forces is None:
        return {}
    if args.feedback != "lqr" or args.certify:
        raise UsageError(
            "--feedback-forces: applies to --feedback lqr without --certify only (the "
            "closed-loop covariance of a planned policy); drop it or add --feedback lqr"
        )
    return {"feedback_forces": args.feedback_forces}


def _certify_plan(args, system, task) -> int:
    """`sdlcs plan --certify`: the certified plan is written only where it PASSes."""
    from .._certify import certify
    from .._errors import PlanningError
    from .._plan_io import save_plan

    if args.method != "miqpcc":
        raise UsageError("--certify: only --method miqpcc plans are calibrated and certified")
    if args.race:
        raise UsageError("--race: not with --certify (its MIQPs run in this process)")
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
            replan=args.replan,
            first_point=args.first_point,
            threads=args.threads,
            **_formulation(args),
            feedback=args.feedback,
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
        f"{c.confidence:.0%} interval [{fmt_p(c.interval[0])}, {fmt_p(c.interval[1])}] vs "
        f"delta={task.delta}; {c.iterations} planner runs, stop: {result.stop_reason}; "
        f"cost {result.plan.objective:.6g} (uniform plan {result.uniform.objective:.6g})"
    )
    if not result.certified:
        print(f"sdlcs plan: not certified, no plan written: {line}", file=sys.stderr)
        return EXIT_FAIL
    write_or_fail(save_plan, result.plan, args.output)
    if not args.quiet:
        print(f"{args.output}: {line}")
    return 0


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


def cmd_systems(args) -> int:
    from .. import systems

    for name in systems.names():
        b = systems.benchmark(name)
        print(f"{name}  (paper Table {b.table}): {b.summary}")
        print(f"  paper Delta values: {', '.join(f'{d:g}' for d in b.paper_deltas)}")
        for key, (value, why) in b.unstated.items():
            shown = "none" if value is None else value
            print(f"  unstated {key} = {shown}: {why}")
    return 0


def cmd_paper_plans(args) -> int:
    from .. import systems
    from ..paper import write_paper_plans

    for name in args.systems or ():
        if name not in systems.names():
            raise UsageError(f"unknown system {name!r}; expected one of {systems.names()}")
    try:  # where the plans go, before any work (each is written after its solve)
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot make the directory: {exc.strerror}") from None
    write_paper_plans(
        args.out,
        args.systems,
        args.methods,
        contacts=args.contacts,
        time_limit=args.time_limit,
        log=(lambda *_: None) if args.quiet else print,
    )
    return 0
