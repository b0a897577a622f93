"""The report's figures, drawn with matplotlib's object API on the Agg canvas.

No pyplot: no global figure state, no backend switch in the caller's process. matplotlib is
imported on first use (`require_matplotlib`), so `import sdlcs_jax` stays light.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence

import numpy as np

from .._errors import MissingDependencyError
from .._results import NO_DELTA
from .._sequential import FAIL, INCONCLUSIVE, PASS
from ._data import PlanView, quantity

INSTALL_HINT = "pip install 'sdlcs_jax[report]'"
DPI = 100
SAMPLE_LINES = 30  # sampled trajectories drawn one by one over the bands
#: Titles sit at the top of their axes (nothing is drawn above an axes): given explicitly, so
#: that matplotlib does not measure every tick label to place them (a fifth of a figure's time).
TITLE_Y = 1.0

PLAN_COLOUR = "black"
REPLAY_COLOUR = "#e66100"
BOUND_COLOUR = "#c01c28"
BAND_COLOUR = "#1c71d8"
SAMPLE_COLOUR = "#77767b"
VERDICT_COLOURS = {
    FAIL: "#c01c28",
    PASS: "#26a269",
    INCONCLUSIVE: "#e5a50a",
    NO_DELTA: "#77767b",
}
SYSTEM_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def require_matplotlib():
    """`matplotlib.figure.Figure`, or an error that says how to install it."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingDependencyError(
            f"the HTML report draws its figures with matplotlib, which is not installed: "
            f"{INSTALL_HINT}"
        ) from None
    return Figure


@dataclasses.dataclass(frozen=True)
class _Grid:
    """A grid of equal panels with fixed margins in inches.

    The layout is computed, not measured: matplotlib's constrained layout draws every figure
    twice to measure its text, and that was half the time of a report.
    """

    width: float  # one panel
    height: float
    left: float = 0.85
    right: float = 0.25
    top: float = 0.4  # above the first row: its titles
    bottom: float = 0.55  # below the last row: its tick labels and x label
    wgap: float = 0.95  # between columns: tick labels and y label
    hgap: float = 0.85  # between rows: x label, then the next row's title
    legend: float = 0.0  # a band for a figure legend above the first row


class Canvases:
    """Figures kept for reuse, one per figure kind and layout: a page's figure is drawn on the
    previous page's figure of the same kind and layout, its data artists removed.

    Most of a figure's time is matplotlib building axes and ticks, not drawing data; the plans
    of one system share every layout, so a report builds each figure once per system. A figure
    a `Canvases` returns is valid until the next figure of its kind and layout is drawn: save
    it first. Not thread-safe: one per drawing thread.
    """

    def __init__(self) -> None:
        self._figures: dict[tuple, tuple] = {}

    def figure(self, kind: str, panels: int, ncols: int, grid: _Grid):
        """`(fig, axes)` as `_figure` makes them, cleared of an earlier page's data."""
        key = (kind, panels, ncols, grid)
        if key not in self._figures:
            self._figures[key] = _figure(panels, ncols, grid)
            return self._figures[key]
        fig, axes = self._figures[key]
        for legend in list(fig.legends):
            legend.remove()
        for ax in axes:
            _clear_data(ax)
        return fig, axes


def _clear_data(ax) -> None:
    """Remove what a figure function added to `ax` (its data, texts and legend), and let it
    scale to the next data; the axes, ticks, labels and scales stay (the caller sets them)."""
    for group in (ax.lines, ax.collections, ax.patches, ax.texts, ax.images, ax.artists):
        for artist in list(group):
            artist.remove()
    ax.containers.clear()
    if ax.legend_ is not None:
        ax.legend_.remove()
    ax.relim()  # no artists left: empty data limits, ignored by the next artist's update
    ax.set_autoscale_on(True)  # set_xlim/set_ylim of the previous page switched it off


def _canvas(canvases: Canvases | None, kind: str, panels: int, ncols: int, grid: _Grid):
    if canvases is None:
        return _figure(panels, ncols, grid)
    return canvases.figure(kind, panels, ncols, grid)


def _figure(panels: int, ncols: int, grid: _Grid):
    Figure = require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    ncols = min(ncols, panels)
    nrows = math.ceil(panels / ncols)
    W = grid.left + grid.right + ncols * grid.width + (ncols - 1) * grid.wgap
    H = grid.top + grid.legend + grid.bottom + nrows * grid.height + (nrows - 1) * grid.hgap
    fig = Figure(figsize=(W, H), dpi=DPI)
    # its own Agg canvas: `savefig` would make a new one for every file, and with it a new
    # renderer, whose text-metrics cache (a tenth of the drawing time) then starts empty
    FigureCanvasAgg(fig)
    gridspec = {
        "left": grid.left / W,
        "right": 1 - grid.right / W,
        "bottom": grid.bottom / H,
        "top": 1 - (grid.top + grid.legend) / H,
        "wspace": grid.wgap / grid.width,
        "hspace": grid.hgap / grid.height,
    }
    axes = fig.subplots(nrows, ncols, squeeze=False, gridspec_kw=gridspec).ravel()
    for ax in axes[panels:]:
        ax.set_axis_off()
    for ax in axes[:panels]:
        ax.tick_params(labelsize=8)
    return fig, axes[:panels]


def _step_axis(ax, view: PlanView) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(8, integer=True))
    ax.set_xlabel(_step_label(view), fontsize=8)


#: The least span of a state or input axis. Differences below it are solver tolerance (the
#: planner's mean of an arm that never moves can sit at -7e-8), and an axis scaled to them
#: would make them look like motion.
MIN_SPAN = 1e-6


def _min_span(ax, span: float) -> None:
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - span / 2, mid + span / 2)
    ax.ticklabel_format(axis="y", useOffset=False)


def _step_label(view: PlanView) -> str:
    return f"step k (dt = {view.plan.task.dt:g}, time unit not stated)"


def _runs(steps: np.ndarray) -> list[np.ndarray]:
    """Split sorted step indices into runs of consecutive steps."""
    if steps.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(steps) > 1) + 1
    return np.split(steps, cuts)


def _draw_bound(ax, steps: np.ndarray, value: float, label: str, upper: bool) -> None:
    """A bound where it applies: a dashed line over each run of steps, a bar on a lone step.

    The label goes on the feasible side of a line, so that it stays inside the axes.
    """
    if steps.size == 0:
        return
    for run in _runs(steps):
        if run.size == 1:
            ax.plot(run, [value], ls="none", marker="_", ms=18, mew=2.5, color=BOUND_COLOUR)
        else:
            ax.plot(run, np.full(run.size, value), ls="--", lw=1.4, color=BOUND_COLOUR)
    lone = steps.size == 1
    ax.annotate(
        label,
        (steps[0], value),
        xytext=(-12, 0) if lone else (2, -3 if upper else 3),
        textcoords="offset points",
        ha="right" if lone else "left",
        va="center" if lone else ("top" if upper else "bottom"),
        fontsize=7,
        color=BOUND_COLOUR,
    )


def _fan(ax, steps, samples, bands, planned, replay) -> None:
    """Quantile bands (widest first), a few sampled paths, the plan and its replay."""
    from matplotlib.collections import LineCollection

    for level in sorted(bands, reverse=True):
        lo, hi = bands[level]
        ax.fill_between(steps, lo, hi, color=BAND_COLOUR, alpha=_band_alpha(level), lw=0)
    paths = samples[:SAMPLE_LINES]
    segments = np.stack([np.broadcast_to(steps, paths.shape), paths], axis=-1)
    ax.add_collection(LineCollection(list(segments), colors=SAMPLE_COLOUR, lw=0.4, alpha=0.45))
    ax.plot(steps, planned, color=PLAN_COLOUR, lw=1.6)
    ax.plot(steps, replay, color=REPLAY_COLOUR, lw=1.4, ls=(0, (4, 2)))


def _band_alpha(level: float) -> float:
    return 0.13 + 0.12 * (level < 0.95)


def _fan_legend(fig, levels: Sequence[float], paths: int) -> None:
    from matplotlib.artist import Artist
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Artist] = [
        Line2D([], [], color=PLAN_COLOUR, lw=1.6, label="planned mean x-bar"),
        Line2D([], [], color=REPLAY_COLOUR, lw=1.4, ls=(0, (4, 2)), label="noise-free replay"),
        Line2D([], [], color=SAMPLE_COLOUR, lw=0.6, label=f"{paths} sampled rollouts"),
        Line2D([], [], color=BOUND_COLOUR, lw=1.4, ls="--", label="chance-constraint bound"),
    ]
    for level in sorted(levels, reverse=True):
        handles.append(
            Patch(color=BAND_COLOUR, alpha=_band_alpha(level), label=f"central {level:.0%} band")
        )
    fig.legend(handles=handles, loc="upper center", ncols=4, fontsize=8, frameon=False)


FAN_GRID = _Grid(width=4.6, height=2.1, top=0.35, legend=0.5)


def fans(view: PlanView, canvases: Canvases | None = None):
    """Sampled state trajectories with quantile bands against every state bound."""
    plan, report, system = view.plan, view.report, view.plan.system
    X, report_bands, steps = report.trajectories, report.bands, view.steps
    if X is None or report_bands is None:
        raise ValueError("report: the fans need a report verified with keep > 0 (report_sampling)")
    nx = system.nx
    fig, axes = _canvas(canvases, "fans", nx + len(view.other_rows), 2, FAN_GRID)
    for i, ax in enumerate(axes[:nx]):
        bands = {lvl: (lo[:, i], hi[:, i]) for lvl, (lo, hi) in report_bands.items()}
        _fan(ax, steps, X[:, :, i], bands, np.asarray(plan.x)[:, i], view.replay.x[:, i])
        for bound in view.bounds:
            if bound.state == i:
                _draw_bound(ax, bound.steps, bound.value, bound.name, bound.upper)
        ax.set_title(system.state_names[i], y=TITLE_Y, fontsize=10)
        ax.set_ylabel(quantity(system.state_names[i]), fontsize=8)
        _min_span(ax, MIN_SPAN)
    G, b, _, active = plan.task.constraint_arrays()
    for ax, l in zip(axes[nx:], view.other_rows, strict=True):
        values = X @ G[l]
        bands = {
            lvl: tuple(np.quantile(values, q, axis=0) for q in ((1 - lvl) / 2, (1 + lvl) / 2))
            for lvl in report_bands
        }
        _fan(ax, steps, values, bands, np.asarray(plan.x) @ G[l], view.replay.x @ G[l])
        name = plan.task.constraints[l].name
        _draw_bound(ax, np.flatnonzero(active[l]), b[l], name, True)
        ax.set_title(f"{name}: a . x <= b", y=TITLE_Y, fontsize=10)
        ax.set_ylabel(quantity("a . x"), fontsize=8)
    for ax in axes:
        _step_axis(ax, view)
        ax.grid(alpha=0.3)
    _fan_legend(fig, list(report_bands), min(SAMPLE_LINES, X.shape[0]))
    return fig


def _log_rates(ax, x, rates, idx, colour, label, floor) -> None:
    """Estimates with their intervals on a log axis; a count of 0 shows its upper end only."""
    rate, lo, hi = rates.rate[idx], rates.lo[idx], rates.hi[idx]
    seen = rate > 0
    ax.vlines(x[seen], np.maximum(lo[seen], floor), hi[seen], color=colour, lw=1.2)
    ax.plot(x[seen], rate[seen], "o", ms=4, color=colour, label=label)
    ax.plot(x[~seen], hi[~seen], "v", ms=5, mfc="white", color=colour, alpha=0.7)


def _log_axis(axis) -> None:
    """One labelled tick per decade, no minor ticks."""
    from matplotlib.ticker import LogLocator, NullLocator

    axis.set_major_locator(LogLocator(numticks=12))
    axis.set_minor_locator(NullLocator())  # minor log ticks cost most of the drawing


def _rate_axis(ax, floor: float, label: str) -> None:
    ax.set_yscale("log")
    ax.set_ylim(floor, 1.5)
    _log_axis(ax.yaxis)
    ax.set_ylabel(label, fontsize=8)
    ax.grid(alpha=0.3)


VIOLATION_GRID = _Grid(width=8.4, height=1.9, left=1.1, right=1.35, hgap=0.9)


def violations(view: PlanView, canvases: Canvases | None = None):
    """Per-step and per-constraint violation rates with their exact intervals."""
    report, task = view.report, view.plan.task
    n = report.samples
    floor = 0.3 / n
    conf = f"{report.confidence:.0%}"
    fig, axes = _canvas(canvases, "violations", 3, 1, VIOLATION_GRID)
    steps = view.steps

    ax = axes[0]
    counted = view.counted.any(axis=0)
    _log_rates(ax, steps[counted], view.per_step, counted, BAND_COLOUR, "estimate", floor)
    ax.set_title(
        f"any counted constraint violated at step k ({conf} Clopper-Pearson intervals; "
        "open triangle: none seen, at the interval's upper end)",
        y=TITLE_Y,
        fontsize=9,
    )
    _rate_axis(ax, floor, "violation rate\n[fraction of samples]")

    ax = axes[1]
    L = len(task.constraints)
    colours = [f"C{l % 10}" for l in range(L)]
    pcs = view.per_constraint_step
    for l, c in enumerate(task.constraints):
        idx = np.flatnonzero(view.counted[l])
        if idx.size == 0:
            continue
        x = idx + 0.7 * (l - (L - 1) / 2) / max(L, 1)  # dodge the rows sharing a step
        rates = dataclasses.replace(pcs, rate=pcs.rate[l], lo=pcs.lo[l], hi=pcs.hi[l])
        _log_rates(ax, x, rates, idx, colours[l], c.name, floor)
        if idx.size == 1:
            ax.plot(x, [c.risk], ls="none", marker="_", ms=14, mew=2, color=colours[l])
        else:
            ax.plot(x, np.full(idx.size, c.risk), ls=":", lw=1.2, color=colours[l])
    ax.set_title(
        "each chance constraint at each step it applies; dotted line or bar: the risk the "
        "plan allotted to that row and step",
        y=TITLE_Y,
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), frameon=False)
    _rate_axis(ax, floor, "violation rate\n[fraction of samples]")
    for ax in axes[:2]:
        _step_axis(ax, view)
        ax.set_xlim(-0.7, task.horizon + 0.7)

    ax = axes[2]
    y = np.arange(L)
    pc = view.per_constraint
    seen = pc.rate > 0
    colours_seen = [c for c, s in zip(colours, seen, strict=True) if s]
    ax.hlines(y[seen], np.maximum(pc.lo[seen], floor), pc.hi[seen], color=colours_seen, lw=2)
    ax.scatter(pc.rate[seen], y[seen], c=colours_seen, s=20, zorder=3)
    ax.scatter(pc.hi[~seen], y[~seen], marker="<", facecolors="white", edgecolors="k", zorder=3)
    ax.set_yticks(y, task.constraint_names, fontsize=8)
    ax.set_ylim(max(L, 1) - 0.5, -0.5)
    ax.set_xscale("log")
    ax.set_xlim(floor, 1.5)
    _log_axis(ax.xaxis)
    ax.set_xlabel(
        "violation rate at any step where the row applies [fraction of samples]", fontsize=8
    )
    ax.set_title(f"per constraint, over all steps ({conf} intervals)", y=TITLE_Y, fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def _plan_steps(ax, values, colour: str, ls="-") -> None:
    """u_k (or lambda_{k+1}) held over step k: a stair from k to k + 1."""
    k = np.arange(values.shape[0] + 1)
    ax.stairs(values, k, color=colour, lw=1.5, ls=ls, baseline=None)


PLAN_GRID = _Grid(width=4.6, height=1.9, top=0.35, legend=0.3)


def _plan_legend(fig, entries) -> None:
    from matplotlib.artist import Artist
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Artist] = [
        Patch(color=c, alpha=0.35, label=label)
        if ls is None
        else Line2D([], [], color=c, lw=1.5, ls=ls, label=label)
        for label, c, ls in entries
    ]
    fig.legend(handles=handles, loc="upper center", ncols=len(handles), fontsize=8, frameon=False)


def inputs(view: PlanView, canvases: Canvases | None = None):
    """The planned inputs u_k with the task's input bounds."""
    plan, system = view.plan, view.plan.system
    u = np.asarray(plan.u)
    lo, hi = np.asarray(plan.task.u_min), np.asarray(plan.task.u_max)
    fig, axes = _canvas(canvases, "inputs", system.nu, 2, PLAN_GRID)
    for j, ax in enumerate(axes):
        _plan_steps(ax, u[:, j], PLAN_COLOUR)
        for value in (lo[j], hi[j]):
            if np.isfinite(value):
                ax.axhline(value, color=BOUND_COLOUR, ls="--", lw=1.2)
        name = system.input_names[j]
        bounded = np.isfinite([lo[j], hi[j]]).any()
        ax.set_title(
            f"{name} ({f'[{lo[j]:g}, {hi[j]:g}]' if bounded else 'no bound'})",
            y=TITLE_Y,
            fontsize=10,
        )
        ax.set_ylabel(quantity(name), fontsize=8)
        _min_span(ax, MIN_SPAN)
        _step_axis(ax, view)
        ax.grid(alpha=0.3)
    entries = [("planned u_k", PLAN_COLOUR, "-")]
    if np.isfinite(np.concatenate([lo, hi])).any():
        entries.append(("input bound", BOUND_COLOUR, "--"))
    _plan_legend(fig, entries)
    return fig


def forces(view: PlanView, canvases: Canvases | None = None):
    """The planned contact forces against the noise-free replay's, with the planned modes."""
    plan, system = view.plan, view.plan.system
    lam, z, replayed = np.asarray(plan.lam), np.asarray(plan.z), view.replay.lam
    # a channel's axis spans at least 5 % of the largest force of any channel, so that a
    # force of 1e-13 reads as nothing rather than filling its panel
    scale = 0.05 * max(np.abs(lam).max(), np.abs(replayed).max(), 1e-12)
    fig, axes = _canvas(canvases, "forces", system.nc, 2, PLAN_GRID)
    for i, ax in enumerate(axes):
        for k in np.flatnonzero(z[:, i]):
            ax.axvspan(k, k + 1, color="#c0bfbc", alpha=0.35, lw=0)
        _plan_steps(ax, lam[:, i], PLAN_COLOUR)
        _plan_steps(ax, replayed[:, i], REPLAY_COLOUR, "--")
        lo = min(lam[:, i].min(), replayed[:, i].min(), 0.0)
        hi = max(lam[:, i].max(), replayed[:, i].max(), scale)
        ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.08 * (hi - lo))
        ax.ticklabel_format(axis="y", useOffset=False)
        name = system.contact_names[i]
        ax.set_title(name, y=TITLE_Y, fontsize=10)
        ax.set_ylabel(quantity(f"lambda {name}"), fontsize=8)
        _step_axis(ax, view)
        ax.grid(alpha=0.3)
    _plan_legend(
        fig,
        [
            ("planned lambda-bar", PLAN_COLOUR, "-"),
            ("noise-free replay (exact LCP)", REPLAY_COLOUR, "--"),
            ("planned in contact (z)", "#c0bfbc", None),
        ],
    )
    return fig


def modes(view: PlanView, canvases: Canvases | None = None):
    """Mode agreement per contact channel and jointly, with exact intervals."""
    system, m = view.plan.system, view.modes
    names = view.mode_names
    grid = _Grid(width=7.2, height=0.32 * len(names), left=1.45, right=0.6, top=0.15)
    fig, axes = _canvas(canvases, "modes", 1, 1, grid)
    ax = axes[0]
    y = np.arange(len(names))
    colours = [BAND_COLOUR] * system.nc + [REPLAY_COLOUR, PLAN_COLOUR]
    ax.barh(y, m.rate, color=colours, alpha=0.75)
    ax.hlines(y, m.lo, m.hi, color="k", lw=1.5)
    for yi, r in zip(y, m.rate, strict=True):
        ax.annotate(f"{r:.3f}", (1.0, yi), xytext=(4, 0), textcoords="offset points", va="center")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_ylim(len(names) - 0.5, -0.5)
    ax.set_xlim(0, 1)
    ax.set_xlabel(
        "samples whose realised mode (y <= epsilon) equals the plan's z at every step "
        f"[fraction of samples; {view.report.confidence:.0%} intervals]",
        fontsize=8,
    )
    ax.grid(alpha=0.3, axis="x")
    return fig


SUMMARY_GRID = _Grid(width=4.6, height=4.6, left=0.9, right=2.0, top=0.2, bottom=0.6)


def obtained_vs_planned(views: Sequence[PlanView]):
    """Every plan that promises a Delta: the obtained probability against the promise."""
    promised = [v for v in views if v.report.planned_delta is not None]
    delta = {id(v): float(v.report.planned_delta or 0.0) for v in promised}  # not None here
    fig, axes = _figure(1, 1, SUMMARY_GRID)
    ax = axes[0]
    floor = min((0.3 / v.report.samples for v in promised), default=1e-5)
    systems = sorted({v.plan.system.name for v in promised})
    forms = sorted({v.contact_form for v in promised})
    dodge = {f: 1.0 + 0.06 * (i - (len(forms) - 1) / 2) for i, f in enumerate(forms)}
    for v in promised:
        r = v.report
        x = delta[id(v)] * dodge[v.contact_form]
        colour = VERDICT_COLOURS[r.verdict]
        marker = SYSTEM_MARKERS[systems.index(v.plan.system.name) % len(SYSTEM_MARKERS)]
        ax.vlines(x, max(r.ci[0], floor), r.ci[1], color=colour, lw=1.2)
        filled = v.contact_form == forms[0]
        ax.plot(
            x,
            max(r.probability, floor),
            marker,
            ms=7,
            color=colour,
            mfc=colour if filled else "white",
        )
    lo = min([floor] + [delta[id(v)] / 2 for v in promised])
    ax.plot([lo, 1.5], [lo, 1.5], color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, 1.5)
    ax.set_ylim(lo, 1.5)
    _log_axis(ax.xaxis)
    _log_axis(ax.yaxis)
    ax.set_xlabel("planned Delta [probability]", fontsize=9)
    ax.set_ylabel("obtained P(violation) [fraction of samples]", fontsize=9)
    ax.grid(alpha=0.3)
    _summary_legend(ax, systems, forms)
    return fig


def _summary_legend(ax, systems: Sequence[str], forms: Sequence[str]) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="none", marker="o", color=c, label=verdict)
        for verdict, c in VERDICT_COLOURS.items()
        if verdict != NO_DELTA
    ]
    markers = [SYSTEM_MARKERS[i % len(SYSTEM_MARKERS)] for i in range(len(systems))]
    handles += [
        Line2D([], [], ls="none", marker=m, color="k", label=s)
        for m, s in zip(markers, systems, strict=True)
    ]
    handles += [
        Line2D([], [], ls="none", marker="o", color="k", mfc="k" if i == 0 else "white", label=f)
        for i, f in enumerate(forms)
    ]
    handles.append(Line2D([], [], color="k", lw=0.8, ls="--", label="obtained = planned"))
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))


@dataclasses.dataclass(frozen=True)
class PageFigure:
    """One figure of a plan's page: its file name, heading and caption."""

    name: str
    title: str
    caption: str
    draw: Callable[..., object]  # (view, canvases=None) -> Figure


PAGE_FIGURES = (
    PageFigure(
        "fans",
        "Sampled trajectories against the state bounds",
        "Shaded: central quantile bands over the first sampled rollouts of this very "
        "verification (same seed, same draws); grey: individual rollouts; black: the planned "
        "mean; orange, dashed: the noise-free replay (nominal parameters, exact LCP); red: "
        "the chance-constraint bounds where they apply (a bar: one step).",
        fans,
    ),
    PageFigure(
        "violations",
        "Where and when the violations happen",
        "Rates from all samples, with exact intervals. Top: at each step, any counted "
        "constraint. Middle: each constraint row at each step where it counts, against the "
        "risk the plan allotted to it. Bottom: each row over all its steps.",
        violations,
    ),
    PageFigure("inputs", "Input plan", "The planned open-loop inputs.", inputs),
    PageFigure(
        "forces",
        "Contact-force plan",
        "The planned contact forces against those of the noise-free replay on the exact LCP; "
        "grey: the steps the plan puts the channel in contact.",
        forces,
    ),
    PageFigure(
        "modes",
        "Mode agreement",
        "Per channel: the fraction of samples whose realised contact mode matches the plan's "
        "at every step; then jointly over the channels whose force acts on the state (a "
        "nonzero column of C), the figure of the verify table; last bar: all channels at "
        "once. Where an LCP has several solutions (a sticking friction cone), a slack "
        "channel's realised y (gamma: its force enters no state) depends on which solution "
        "the solver returns, so its disagreement is one of representation, not of motion: "
        "it is left out of the acting channels' joint figure, not derived from the friction "
        "channels.",
        modes,
    ),
)


#: zlib level of the PNG files: 1 takes half the encoding time of the default 6, for files
#: about 10 % larger (a page's figures are flat colours and compress well either way).
PNG_COMPRESSION = 1


def save(fig, path) -> None:
    """Write `fig`: SVG for a file name ending in .svg, else PNG (also to a binary stream)."""
    if isinstance(path, (str, os.PathLike)) and os.fspath(path).endswith(".svg"):
        fig.savefig(path, dpi=DPI)
    else:
        fig.savefig(path, dpi=DPI, format="png", pil_kwargs={"compress_level": PNG_COMPRESSION})
