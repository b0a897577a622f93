"""The report of a checks file (`sdlcs check --report DIR`, `write_check_report`).

One static page, in the style of the verification report: a sortable table of the entries,
those that contradict their expectation first, then the undecided ones, then the rest; each
with the sequential test's interval at its stopping time, the samples and looks it took; and
a figure of every entry's interval against the delta it was tested at.
"""

from __future__ import annotations

import datetime
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._sequential import FAIL, INCONCLUSIVE, PASS
from ._html import SORTER, esc, fmt_ci, img_tag, page, td, verdict_span
from ._layout import Grid, log_axis, new_figure, save
from ._write import INDEX, write_folder

if TYPE_CHECKING:
    from .._checks import CheckOutcome

FIGURE = "intervals.png"
AS_EXPECTED, MISMATCH, UNDECIDED = "as expected", "MISMATCH", "UNDECIDED"
#: The order of the rows: what needs attention first.
STATUS_ORDER = (MISMATCH, UNDECIDED, AS_EXPECTED)
STATUS_COLOURS = {MISMATCH: "#c01c28", UNDECIDED: "#e5a50a", AS_EXPECTED: "#26a269"}


def status(o: CheckOutcome) -> str:
    """MISMATCH (a decided verdict other than the expected), UNDECIDED (INCONCLUSIVE where a
    decision was expected) or as expected."""
    if o.as_expected:
        return AS_EXPECTED
    return MISMATCH if o.contradicts else UNDECIDED


def write_check_report(
    out_dir: str | os.PathLike,
    outcomes: Sequence[CheckOutcome],
    *,
    checks_file: str | os.PathLike | None = None,
    familywise: str = "none",
    family_error_bound: float | None = None,
) -> Path:
    """Write the static HTML report of a checks file's outcomes to `out_dir`; returns the
    index's path.

    Arguments:
        outcomes: from `run_checks(read_checks(path), plans)`, in the file's order.
        checks_file, familywise, family_error_bound: shown in the report's header.

    The folder is written whole or not at all, as by `write_report` (an earlier report in
    `out_dir` is replaced; other content never).

    Raises:
        MissingDependencyError: matplotlib is not installed (`sdlcs_jax[report]`).
        ValueError: no outcomes, or an unusable `out_dir`.
    """
    if not outcomes:
        raise ValueError("write_check_report: expected at least one outcome")
    order = sorted(range(len(outcomes)), key=lambda i: (STATUS_ORDER.index(status(outcomes[i])), i))

    def fill(root: Path) -> None:
        fig = intervals_figure([outcomes[i] for i in order], [i for i in order])
        save(fig, root / FIGURE)
        w, h = fig.get_size_inches() * fig.dpi
        page = _index(
            outcomes, order, (round(w), round(h)), checks_file, familywise, family_error_bound
        )
        (root / INDEX).write_text(page, encoding="utf-8")

    return write_folder(out_dir, fill)


def _label(o: CheckOutcome, i: int) -> str:
    return f"#{i} {o.spec.plan.stem}"


def intervals_figure(outcomes: Sequence[CheckOutcome], numbers: Sequence[int]):
    """Each entry's interval at the stopping time against its delta (log axis), coloured by
    the verdict against the expectation."""
    labels = [_label(o, i) for o, i in zip(outcomes, numbers, strict=True)]
    left = 0.6 + 0.062 * max(len(s) for s in labels)
    grid = Grid(width=6.0, height=0.26 * len(outcomes) + 0.3, left=left, right=2.6, top=0.5)
    fig, axes = new_figure(1, 1, grid)
    ax = axes[0]
    y = np.arange(len(outcomes))
    floor = min(0.3 / o.result.samples for o in outcomes)
    for yi, o in zip(y, outcomes, strict=True):
        r, st = o.result, status(o)
        colour = STATUS_COLOURS[st]
        lo, hi = r.ci
        ax.hlines(yi, max(lo, floor), hi, color=colour, lw=3, alpha=0.85)
        if lo <= floor:  # the interval reaches 0: an open end at the axis
            ax.plot(floor, yi, "<", ms=5, color=colour)
        ax.plot(r.delta, yi, "|", ms=12, mew=2.2, color="k")
        ax.annotate(
            f"{r.verdict} (expected {o.spec.expect}): {st}",
            (1.0, yi),
            xycoords=("axes fraction", "data"),
            xytext=(6, 0),
            textcoords="offset points",
            va="center",
            fontsize=7,
            color=colour,
        )
    ax.set_yticks(y, labels, fontsize=7)
    ax.set_ylim(len(outcomes) - 0.5, -0.5)
    ax.set_xscale("log")
    hi = max(max(o.result.ci[1] for o in outcomes), max(o.result.delta for o in outcomes))
    ax.set_xlim(floor / 1.5, min(1.5, hi * 2))
    log_axis(ax.xaxis)
    ax.set_xlabel(
        "P(violation) [probability]: the confidence sequence's interval at the stopping "
        "time (bar) and the delta tested (black tick)",
        fontsize=8,
    )
    ax.grid(alpha=0.3, axis="x")
    fig.legend(
        handles=_legend(),
        loc="upper center",
        ncols=4,
        fontsize=8,
        frameon=False,
    )
    return fig


def _legend():
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, lw=3, label=s) for s, c in STATUS_COLOURS.items()]
    handles.append(Line2D([], [], ls="none", marker="|", ms=10, mew=2, color="k", label="delta"))
    return handles


def _index(outcomes, order, size, checks_file, familywise, bound) -> str:
    from .. import __version__

    rows = []
    for i in order:
        o = outcomes[i]
        r, spec, st = o.result, o.spec, status(o)
        rows.append(
            "<tr>"
            + td(str(i), i, True)
            + td(f"<code>{esc(spec.plan)}</code>", spec.plan.stem)
            + td(f"{r.delta:g}", repr(r.delta), True)
            + td(esc(r.events))
            + td(f"{o.confidence_used:.4g}", repr(o.confidence_used), True)
            + td(f"{r.budget:,}", r.budget, True)
            + td(f"{r.samples:,}", r.samples, True)
            + td(str(r.looks), r.looks, True)
            + td(fmt_ci(r.ci), repr(r.ci[1]), True)
            + td(verdict_span(r.verdict), (PASS, FAIL, INCONCLUSIVE).index(r.verdict))
            + td(verdict_span(spec.expect), (PASS, FAIL, INCONCLUSIVE).index(spec.expect))
            + td(f'<span class="v {_STATUS_CLASS[st]}">{esc(st)}</span>', STATUS_ORDER.index(st))
            + td(esc(spec.note))
            + "</tr>"
        )
    header = "".join(
        f"<th>{h}</th>"
        for h in (
            "#",
            "plan",
            "delta",
            "events",
            "confidence",
            "budget",
            "samples",
            "looks",
            "interval at the stop",
            "verdict",
            "expected",
            "",
            "note",
        )
    )
    counts = {s: sum(status(o) == s for o in outcomes) for s in STATUS_ORDER}
    tally = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    source = "" if checks_file is None else f" of <code>{esc(checks_file)}</code>"
    family = (
        ""
        if bound is None
        else f" Family-wise ({esc(familywise)}): P(any wrong verdict) &le; {bound:.3g}."
    )
    written = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    entries = f"{len(outcomes)} entr{'y' if len(outcomes) == 1 else 'ies'}"
    body = f"""<h1>Check report: {entries}{source}</h1>
<p>{tally}.{family} Each entry runs the anytime-valid sequential test of P(violation) &le; delta
at fixed looks and stops as soon as it decides; a PASS or FAIL is wrong with probability at most
1 - confidence. The interval is the confidence sequence's at the stopping time (each end a
one-sided bound at the confidence, valid although the test stopped when it had decided).
MISMATCH: a decided verdict other than the expected one; UNDECIDED: the budget ran out where a
decision was expected (raise max_samples and re-run with the same seed). Rows: MISMATCHes
first, then UNDECIDED; click a column to sort.</p>
<div class="wide"><table class="sortable" id="checks">
<thead><tr>{header}</tr></thead>
<tbody>
{chr(10).join(rows)}
</tbody>
</table></div>
<h2>Intervals against delta</h2>
<figure>{img_tag(FIGURE, "each entry's interval at the stopping time against its delta", size)}
<figcaption>One row per entry, in the table's order: the interval at the stopping time (log
axis; an open triangle: the interval reaches 0) and the delta it was tested at (black tick).
PASS: the interval lies below delta; FAIL: above; INCONCLUSIVE: it contains delta.
Colour: the verdict against the expectation.</figcaption></figure>
<p class=note>Written by sdlcs_jax {esc(__version__)} on {esc(written)}.</p>"""
    return page("sdlcs check report", body, script=SORTER)


_STATUS_CLASS = {MISMATCH: FAIL, UNDECIDED: INCONCLUSIVE, AS_EXPECTED: PASS}
