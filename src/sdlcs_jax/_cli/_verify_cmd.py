"""`sdlcs verify` (locally or on a Dask cluster, certificates, `--report`) and `sdlcs report`."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ._common import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_UNDECIDED,
    UsageError,
    collect_plans,
    fmt_p,
    load_all,
    output_ready,
    progress_arg,
    table,
    write_or_fail,
)


def _certificate_lines(files, plans, recheck: bool) -> tuple[list[str], bool]:
    """One line per plan with a certificate (and its re-check where asked); any mismatch?"""
    from .._certify import recheck as recheck_plan

    lines, bad = [], False
    for path, plan in zip(files, plans, strict=True):
        c = plan.certificate
        if c is None:
            continue
        lines.append(
            f"certificate {path.stem}: {c.verdict} ({c.method}) {c.violations} of "
            f"{c.samples:,}, seed {c.seed}, {c.confidence:.0%} interval "
            f"[{fmt_p(c.interval[0])}, {fmt_p(c.interval[1])}] vs delta {c.delta:g}; "
            f"calibration seeds {list(c.calibration_seeds)}, {c.iterations} runs"
        )
        if recheck:
            same, msg = recheck_plan(plan)
            bad |= not same
            lines.append(f"  {msg}")
    return lines, bad


def _verify_row(path: Path, plan, report) -> list[str]:
    lo, hi = report.ci
    return [
        path.stem,
        plan.system.name,
        plan.method,
        "-" if report.planned_delta is None else f"{report.planned_delta:g}",
        f"{report.samples:,}",
        fmt_p(report.probability),
        f"[{fmt_p(lo)}, {fmt_p(hi)}]",
        report.verdict,
        str(report.lcp_failures),
        f"{report.mode_agreement_acting:.3f}",
        f"{report.replay_max_dev:.2e}",
        f"{report.rollouts_per_s / 1e3:,.0f}k",
    ]


def _saturation_cell(plan, report) -> str:
    """The worst saturation rate of a policy plan over steps and inputs, where it occurs
    ("0.5700 k=3 u1" for input u1 at step 3); "-" for an open-loop plan."""
    import numpy as np

    if report.saturation is None:
        return "-"
    sat = np.asarray(report.saturation)  # (N, nu)
    if sat.size == 0 or not np.any(sat):
        return fmt_p(0.0)
    k, j = np.unravel_index(int(np.argmax(sat)), sat.shape)
    return f"{fmt_p(float(sat[k, j]))} k={k} {plan.system.input_names[j]}"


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


def cmd_verify(args) -> int:
    from .._report import VerifyRecord, verify_document, write_document
    from .._verify import FAIL, INCONCLUSIVE, verify
    from ..contact import parse

    files = collect_plans(args.paths)
    plans = load_all(files)  # everything validated before any work or output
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
    output_ready(args.json_out, "--json")
    keep = report_ready(args.report, args.samples) if args.report else {}
    rows, records, reports = [], [], []
    settings = dict(
        confidence=args.confidence,
        events=args.events,
        count_solutions=args.count_solutions,
        progress=progress_arg(args),
        **keep,
        **({} if args.rng == "threefry" else {"rng": args.rng}),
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
    header = _VERIFY_HEADER if model.is_exact else [*_VERIFY_HEADER, "contact"]
    policies = any(plan.has_feedback for plan in plans)
    if policies:  # a column for feedback plans only: an open-loop table stays as it was
        rows = [
            [*r, _saturation_cell(p, rep)] for r, p, rep in zip(rows, plans, reports, strict=True)
        ]
        header = [*header, "saturated"]
    # the files first: a stdout closed early (`| head`) loses no sampling
    if args.json_out:
        document = verify_document(
            records,
            samples=args.samples,
            seed=args.seed,
            confidence=args.confidence,
            events=args.events,
            contact_model=model.name,
        )
        write_or_fail(write_document, args.json_out, document)
    report_file = _write_report(args.report, files, plans, reports) if args.report else None
    print(table(rows, header))
    print(
        f"\n{args.samples:,} samples per plan, seed {args.seed}, events={args.events}, "
        f"{args.confidence:.0%} Clopper-Pearson intervals; verdict vs the planned delta."
    )
    if args.rng != "threefry":
        print(f"Random numbers: {args.rng} (docs/generators.md), not the default threefry.")
    if not model.is_exact:
        print(
            f"Contact model {model.name}: not the exact LCP the plans are judged on (a "
            "sensitivity study of the simulator; the verdicts CI checks use contact model exact)."
        )
    if policies:
        print(
            "saturated: for a feedback policy, the largest fraction of samples whose input was "
            "clipped to its bounds, at step k for that input (every step and input: "
            "`saturation` in --json); '-': an open-loop plan."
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
    if report_file is not None:
        print(f"HTML report: {report_file}")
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
    from .._cluster import local_cluster, verify_many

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


def report_ready(out_dir: str, samples: int) -> dict:
    """Fail before any work if the report cannot be written (no matplotlib, DIR in use);
    return the `verify` arguments that keep what the report draws."""
    from .._errors import MissingDependencyError
    from .._report import check_output_dir, report_sampling, require_matplotlib

    try:
        require_matplotlib()
        check_output_dir(out_dir)
    except (MissingDependencyError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    return report_sampling(samples)


def _write_report(out_dir: str, files: list[Path], plans, reports: Iterable) -> Path:
    """Write the report; `reports` may be a generator that verifies as the pages are drawn."""
    from .._report import ReportEntry, write_report

    entries = (
        ReportEntry(f.stem, plan, report, str(f))
        for f, plan, report in zip(files, plans, reports, strict=True)
    )
    try:
        return write_report(out_dir, entries)
    except OSError as exc:
        raise UsageError(f"cannot write the report: {exc}") from None


def cmd_report(args) -> int:
    from .._report import VERDICT_ORDER
    from .._verify import verify

    files = collect_plans(args.paths)
    plans = load_all(files)  # everything validated before any work or output
    keep = report_ready(args.output, args.samples)
    reports = []

    def verified():  # one plan at a time: its page is drawn while the next is verified
        for plan in plans:
            progress = progress_arg(args)
            reports.append(verify(plan, args.samples, args.seed, progress=progress, **keep))
            yield reports[-1]

    index = _write_report(args.output, files, plans, verified())
    if not args.quiet:
        tally = [(v, sum(r.verdict == v for r in reports)) for v in VERDICT_ORDER]
        print(f"{index}: {len(reports)} plan(s): " + ", ".join(f"{n} {v}" for v, n in tally if n))
    return 0
