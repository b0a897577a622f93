"""The report figures of a plan's samples: state fans (quantile bands, sampled rollouts, the
plan and its replay against the bounds) and violation rates per step and constraint."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ._data import PlanView, quantity
from ._layout import (
    BAND_COLOUR,
    BOUND_COLOUR,
    MIN_SPAN,
    PLAN_COLOUR,
    REPLAY_COLOUR,
    SAMPLE_COLOUR,
    TITLE_Y,
    Canvases,
    Grid,
    canvas,
    log_axis,
    min_span,
    step_axis,
)

SAMPLE_LINES = 30  # sampled trajectories drawn one by one over the bands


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


FAN_GRID = Grid(width=4.6, height=2.1, top=0.35, legend=0.5)


def fans(view: PlanView, canvases: Canvases | None = None):
    """Sampled state trajectories with quantile bands against every state bound."""
    plan, report, system = view.plan, view.report, view.plan.system
    X, report_bands, steps = report.trajectories, report.bands, view.steps
    if X is None or report_bands is None:
        raise ValueError("report: the fans need a report verified with keep > 0 (report_sampling)")
    nx = system.nx
    fig, axes = canvas(canvases, "fans", nx + len(view.other_rows), 2, FAN_GRID)
    for i, ax in enumerate(axes[:nx]):
        bands = {lvl: (lo[:, i], hi[:, i]) for lvl, (lo, hi) in report_bands.items()}
        _fan(ax, steps, X[:, :, i], bands, np.asarray(plan.x)[:, i], view.replay.x[:, i])
        for bound in view.bounds:
            if bound.state == i:
                _draw_bound(ax, bound.steps, bound.value, bound.name, bound.upper)
        ax.set_title(system.state_names[i], y=TITLE_Y, fontsize=10)
        ax.set_ylabel(quantity(system.state_names[i]), fontsize=8)
        min_span(ax, MIN_SPAN)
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
        step_axis(ax, view)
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


def _rate_axis(ax, floor: float, label: str) -> None:
    ax.set_yscale("log")
    ax.set_ylim(floor, 1.5)
    log_axis(ax.yaxis)
    ax.set_ylabel(label, fontsize=8)
    ax.grid(alpha=0.3)


VIOLATION_GRID = Grid(width=8.4, height=1.9, left=1.1, right=1.35, hgap=0.9)


def violations(view: PlanView, canvases: Canvases | None = None):
    """Per-step and per-constraint violation rates with their exact intervals."""
    report, task = view.report, view.plan.task
    n = report.samples
    floor = 0.3 / n
    conf = f"{report.confidence:.0%}"
    fig, axes = canvas(canvases, "violations", 3, 1, VIOLATION_GRID)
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
        step_axis(ax, view)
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
    log_axis(ax.xaxis)
    ax.set_xlabel(
        "violation rate at any step where the row applies [fraction of samples]", fontsize=8
    )
    ax.set_title(f"per constraint, over all steps ({conf} intervals)", y=TITLE_Y, fontsize=9)
    ax.grid(alpha=0.3)
    return fig
