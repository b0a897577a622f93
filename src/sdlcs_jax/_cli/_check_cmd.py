"""`sdlcs check` (and its HTML report) and `sdlcs compare`."""

from __future__ import annotations

from pathlib import Path

from ._common import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_UNDECIDED,
    UsageError,
    fmt_p,
    load_all,
    output_ready,
    progress_arg,
    table,
    write_or_fail,
)
from ._verify_cmd import report_ready


def _write_check_report(out_dir: str, path: Path, outcomes, args, bound: float) -> Path:
    from .._report import write_check_report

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


def cmd_check(args) -> int:
    from .._checks import ChecksFileError, family_error_bound, read_checks, run_checks
    from .._report import check_document, write_document
    from .._verify import planned_delta

    path = Path(args.checks)
    try:
        specs = read_checks(path)
    except ChecksFileError as exc:
        raise UsageError(str(exc)) from None
    for i, spec in enumerate(specs):
        if not spec.plan.is_file():
            raise UsageError(
                f"{path}: check[{i}].plan: expected a plan file (relative to the checks "
                f"file's folder), but {spec.plan} does not exist"
            )
    plans = load_all([s.plan for s in specs])
    output_ready(args.json_out, "--json")
    for i, (spec, plan) in enumerate(zip(specs, plans, strict=True)):
        if spec.delta is None and planned_delta(plan) is None:
            raise UsageError(
                f"{path}: check[{i}]: a {plan.method!r} plan promises no violation "
                "probability; give the bound to test as delta"
            )
    if args.report:
        report_ready(args.report, 0)
    outcomes = run_checks(
        specs, plans, familywise=args.familywise, progress=progress_arg(args), rng=args.rng
    )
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
                fmt_p(r.probability),
                f"[{fmt_p(r.ci[0])}, {fmt_p(r.ci[1])}]",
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
    matched = sum(o.as_expected for o in outcomes)
    contradictions = sum(o.contradicts for o in outcomes)
    undecided = len(outcomes) - matched - contradictions
    bound = family_error_bound(outcomes)
    # the files first: a stdout closed early (`| head`) loses no sampling
    if args.json_out:
        document = check_document(
            path, outcomes, familywise=args.familywise, family_error_bound=bound
        )
        write_or_fail(write_document, args.json_out, document)
    report_file = (
        _write_check_report(args.report, path, outcomes, args, bound) if args.report else None
    )
    print(table(rows, header))
    used = sorted({o.result.rng for o in outcomes})
    if used != ["threefry"]:
        print(f"Random numbers: {', '.join(used)} (docs/generators.md); the default is threefry.")
    print(
        f"\n{matched}/{len(outcomes)} checks as expected"
        + (f", {contradictions} contradicted" if contradictions else "")
        + (f", {undecided} undecided (raise max_samples, same seed)" if undecided else "")
        + f". Interval: the confidence sequence at the stopping time. Family-wise "
        f"({args.familywise}): P(any wrong verdict) <= {bound:.3g}."
    )
    if report_file is not None:
        print(f"HTML report: {report_file}")
    if contradictions:
        return EXIT_FAIL
    return EXIT_UNDECIDED if undecided else EXIT_OK


def cmd_compare(args) -> int:
    from .. import systems
    from ..paper import compare

    if args.system not in systems.names():
        raise UsageError(f"unknown system {args.system!r}; expected one of {systems.names()}")
    if args.contact_model is not None:
        try:
            args.contact_model.validate(systems.get(args.system)[0].nc, "--contact-model")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.plans is not None and not Path(args.plans).is_dir():
        # not silently ignored: without its plans, compare plans every method anew (minutes)
        raise UsageError(f"--plans: expected a directory of stored plans, got {args.plans}")
    if args.plans is not None:  # its stored plans read before any work: a malformed one is 2
        from ..paper import paper_settings, plan_filename

        names = [plan_filename(args.system, *s) for s in paper_settings(args.system)]
        load_all([p for p in (Path(args.plans) / n for n in names) if p.is_file()])
    try:  # where the tables go, before any work (compare writes them at the end)
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot make the directory: {exc.strerror}") from None
    md, _ = compare(
        args.system,
        samples=args.samples,
        seed=args.seed,
        plans_dir=args.plans,
        out_dir=args.out,
        time_limit=args.time_limit,
        progress=progress_arg(args),
        contact_model=args.contact_model,
    )
    print(md)
    return 0
