"""The report figures' common ground: colours, computed layouts (`Grid`, `new_figure`), figures
reused across pages (`Canvases`), axes helpers and `save`.

No pyplot: no global figure state, no backend switch in the caller's process. matplotlib is
imported on first use (`require_matplotlib`), so `import sdlcs_jax` stays light.
"""

from __future__ import annotations

import dataclasses
import math
import os

from .._errors import MissingDependencyError
from .._results import NO_DELTA
from .._sequential import FAIL, INCONCLUSIVE, PASS
from ._data import PlanView

INSTALL_HINT = "pip install 'sdlcs_jax[report]'"
DPI = 100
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
class Grid:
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

    def figure(self, kind: str, panels: int, ncols: int, grid: Grid):
        """`(fig, axes)` as `new_figure` makes them, cleared of an earlier page's data."""
        key = (kind, panels, ncols, grid)
        if key not in self._figures:
            self._figures[key] = new_figure(panels, ncols, grid)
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


def canvas(canvases: Canvases | None, kind: str, panels: int, ncols: int, grid: Grid):
    if canvases is None:
        return new_figure(panels, ncols, grid)
    return canvases.figure(kind, panels, ncols, grid)


def new_figure(panels: int, ncols: int, grid: Grid):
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


def step_axis(ax, view: PlanView) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(8, integer=True))
    ax.set_xlabel(_step_label(view), fontsize=8)


#: The least span of a state or input axis. Differences below it are solver tolerance (the
#: planner's mean of an arm that never moves can sit at -7e-8), and an axis scaled to them
#: would make them look like motion.
MIN_SPAN = 1e-6


def min_span(ax, span: float) -> None:
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - span / 2, mid + span / 2)
    ax.ticklabel_format(axis="y", useOffset=False)


def _step_label(view: PlanView) -> str:
    return f"step k (dt = {view.plan.task.dt:g}, time unit not stated)"


def log_axis(axis) -> None:
    """One labelled tick per decade, no minor ticks."""
    from matplotlib.ticker import LogLocator, NullLocator

    axis.set_major_locator(LogLocator(numticks=12))
    axis.set_minor_locator(NullLocator())  # minor log ticks cost most of the drawing


#: zlib level of the PNG files: 1 takes half the encoding time of the default 6, for files
#: about 10 % larger (a page's figures are flat colours and compress well either way).
PNG_COMPRESSION = 1


def save(fig, path) -> None:
    """Write `fig`: SVG for a file name ending in .svg, else PNG (also to a binary stream)."""
    if isinstance(path, (str, os.PathLike)) and os.fspath(path).endswith(".svg"):
        fig.savefig(path, dpi=DPI)
    else:
        fig.savefig(path, dpi=DPI, format="png", pil_kwargs={"compress_level": PNG_COMPRESSION})
