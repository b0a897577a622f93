"""`write_report`: lay out the report folder, draw every figure, write it all or nothing.

The folder is built next to its destination under a temporary name and renamed into place
at the end, so a failure (a bad entry, a full disk, an interrupt) leaves no half-written
report and an earlier report stays as it was.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from .._plan import Plan
from .._verify import Report
from . import _figures, _html
from ._data import PlanView, plan_view, sort_key

#: Sampled trajectories a report keeps for its fans (the first ones of the verification).
REPORT_KEEP = 2000
#: The central quantile bands of the fans.
REPORT_BANDS = (0.5, 0.9, 0.99)
#: The file that marks a folder as an sdlcs report, which a new report may replace.
MARKER = ".sdlcs-report"
INDEX = "index.html"
SUMMARY_FIGURE = "obtained_vs_planned.png"
PLANS_DIR = "plans"


@dataclasses.dataclass(frozen=True)
class ReportEntry:
    """One plan of a report.

    Arguments:
        name: the page's name (a plan file's stem).
        plan: the plan.
        report: its verification, with sampled trajectories:
            `verify(plan, ..., **report_sampling(samples))`.
        source: where the plan came from (shown on its page), e.g. the plan file.
    """

    name: str
    plan: Plan
    report: Report
    source: str | None = None


def report_sampling(samples: int) -> dict:
    """The `verify` arguments that keep what a report draws: `verify(plan, n, **this)`."""
    return {"keep": min(int(samples), REPORT_KEEP), "band_levels": REPORT_BANDS}


def check_output_dir(out_dir: str | os.PathLike) -> Path:
    """`out_dir` as a Path, if a report may be written there (missing, empty, or a report).

    Raises:
        ValueError: it is a file, or under one, or a folder with other content (never
            overwritten).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    above = next((a for a in out.parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise ValueError(f"{out}: cannot be made under {above}, which is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ValueError(
            f"{out}: the directory has content and is not an sdlcs report ({MARKER} is "
            "missing); choose another directory or empty it"
        )
    return out


def write_report(out_dir: str | os.PathLike, entries: Iterable[ReportEntry]) -> Path:
    """Write a static HTML report of `entries` to `out_dir`; returns the index's path.

    `out_dir/index.html` lists the plans (FAILs first) and plots the obtained against the
    planned Delta; `out_dir/plans/<name>.html` is one plan's page, its figures beside it.
    A previous report in `out_dir` is replaced whole; any other content is never touched.

    `entries` may be a generator that verifies each plan as it is asked for: the page of one
    entry is drawn (in a second thread) while the next is verified.

    Raises:
        MissingDependencyError: matplotlib is not installed (`sdlcs_jax[report]`).
        ValueError: no entries, a report without trajectories, or an unusable `out_dir`.
    """
    return write_folder(out_dir, lambda root: _write_tree(root, entries))


def write_folder(out_dir: str | os.PathLike, fill: Callable[[Path], None]) -> Path:
    """Build a report folder with `fill(root)` beside `out_dir`, then rename it into place
    (marked as a report; an earlier report replaced whole); returns the index's path."""
    _figures.require_matplotlib()
    out = check_output_dir(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        os.chmod(tmp, _dir_mode())
        fill(tmp)
        (tmp / MARKER).write_text("written by `sdlcs`; replaced whole by the next report\n")
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / INDEX


def page_names(names: Iterable[str]) -> list[str]:
    """File-safe, distinct page names (also on a case-insensitive file system)."""
    seen: set[str] = set()
    return [_page_name(name, seen) for name in names]


def _page_name(name: str, seen: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "plan"
    candidate, i = base, 1
    while candidate.lower() in seen:
        i += 1
        candidate = f"{base}-{i}"
    seen.add(candidate.lower())
    return candidate


def _meta(views: Sequence[PlanView]) -> dict:
    from .. import __version__

    samples = sorted({v.report.samples for v in views})
    return {
        "version": __version__,
        "written": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "samples": f"{samples[0]:,}" if len(samples) == 1 else f"{samples[0]:,} to {samples[-1]:,}",
        "seeds": ", ".join(str(s) for s in sorted({v.report.seed for v in views})),
        "confidence": views[0].report.confidence,
        "events": ", ".join(sorted({v.report.events for v in views})),
    }


def _save(fig, path: Path) -> tuple[int, int]:
    _figures.save(fig, path)
    w, h = fig.get_size_inches() * fig.dpi
    return round(w), round(h)


def _write_page(root: Path, view: PlanView, name: str, canvases: _figures.Canvases) -> None:
    """One plan's figures and page (run in the drawing thread: matplotlib stays in it)."""
    (root / PLANS_DIR / name).mkdir()
    figures = []
    for spec in _figures.PAGE_FIGURES:
        src = f"{name}/{spec.name}.png"
        size = _save(spec.draw(view, canvases), root / PLANS_DIR / src)
        figures.append((spec.name, spec.title, spec.caption, src, size))
    page = _html.plan_page(view, figures, f"../{INDEX}", _meta([view]))
    (root / PLANS_DIR / f"{name}.html").write_text(page, encoding="utf-8")


def _write_tree(root: Path, entries: Iterable[ReportEntry]) -> None:
    (root / PLANS_DIR).mkdir()
    views: list = []
    names: list[str] = []
    pages: list = []
    seen: set[str] = set()
    canvases = _figures.Canvases()  # used in the drawing thread alone
    # one drawing thread: the caller's verification (XLA, which releases the GIL) runs on
    # while a page is drawn, and matplotlib is only ever used from that one thread
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as drawer:
        try:
            for e in entries:
                views.append(plan_view(e.name, e.plan, e.report, e.source))
                names.append(_page_name(e.name, seen))
                pages.append(drawer.submit(_write_page, root, views[-1], names[-1], canvases))
        except BaseException:
            for page in pages:
                page.cancel()  # the pages not yet begun; the one being drawn ends first
            raise
        for page in pages:
            page.result()  # re-raise a drawing error here
    if not views:
        raise ValueError("write_report: expected at least one entry")
    order = sorted(range(len(views)), key=lambda i: sort_key(views[i], i))
    views, names = [views[i] for i in order], [names[i] for i in order]
    summary = None
    if any(v.report.planned_delta is not None for v in views):
        fig = _figures.obtained_vs_planned(views)
        summary = (SUMMARY_FIGURE, _save(fig, root / SUMMARY_FIGURE))
    links = [f"{PLANS_DIR}/{n}.html" for n in names]
    (root / INDEX).write_text(
        _html.index_page(views, links, summary, _meta(views)), encoding="utf-8"
    )


def _replace(new: Path, out: Path) -> None:
    """Move the finished folder `new` to `out`, replacing an earlier report there."""
    if not out.exists():
        os.rename(new, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    os.rename(out, old / "report")
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old / "report", out)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _dir_mode() -> int:
    """0o777 less the umask: what `mkdir` would give (mkdtemp makes its folder private)."""
    umask = os.umask(0o077)
    os.umask(umask)
    return 0o777 & ~umask
