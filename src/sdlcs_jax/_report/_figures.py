"""The report's figures, drawn with matplotlib's object API on the Agg canvas: the plan's
inputs, forces and modes (here), its samples' fans and violations (`_sample_figures`), the
summary's obtained-vs-planned figure, and `PAGE_FIGURES`, what a plan's page shows. The
layouts, colours and `save` are in `_layout`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from .._results import NO_DELTA
from ._data import PlanView, quantity
from ._layout import (
    BAND_COLOUR,
    BOUND_COLOUR,
    MIN_SPAN,
    PLAN_COLOUR,
    REPLAY_COLOUR,
    SYSTEM_MARKERS,
    TITLE_Y,
    VERDICT_COLOURS,
    Canvases,
    Grid,
    canvas,
    log_axis,
    min_span,
    new_figure,
    step_axis,
)
from ._layout import require_matplotlib as require_matplotlib
from ._layout import save as save
from ._sample_figures import fans, violations


def _plan_steps(ax, values, colour: str, ls="-") -> None:
    """u_k (or lambda_{k+1}) held over step k: a stair from k to k + 1."""
    k = np.arange(values.shape[0] + 1)
    ax.stairs(values, k, color=colour, lw=1.5, ls=ls, baseline=None)


PLAN_GRID = Grid(width=4.6, height=1.9, top=0.35, legend=0.3)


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
    fig, axes = canvas(canvases, "inputs", system.nu, 2, PLAN_GRID)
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
        min_span(ax, MIN_SPAN)
        step_axis(ax, view)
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
    fig, axes = canvas(canvases, "forces", system.nc, 2, PLAN_GRID)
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
        step_axis(ax, view)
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
    grid = Grid(width=7.2, height=0.32 * len(names), left=1.45, right=0.6, top=0.15)
    fig, axes = canvas(canvases, "modes", 1, 1, grid)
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


SUMMARY_GRID = Grid(width=4.6, height=4.6, left=0.9, right=2.0, top=0.2, bottom=0.6)


def obtained_vs_planned(views: Sequence[PlanView]):
    """Every plan that promises a Delta: the obtained probability against the promise."""
    promised = [v for v in views if v.report.planned_delta is not None]
    delta = {id(v): float(v.report.planned_delta or 0.0) for v in promised}  # not None here
    fig, axes = new_figure(1, 1, SUMMARY_GRID)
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
    log_axis(ax.xaxis)
    log_axis(ax.yaxis)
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
