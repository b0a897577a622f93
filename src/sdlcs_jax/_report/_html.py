"""The report's HTML: an index and one page per plan; static, self-contained, no network.

The pages carry their CSS and the index's table sorter inline; images are relative links, so
the folder opens from a file and can be moved or archived whole.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence

import numpy as np

from .._options import UNPROMISED_METHODS
from .._results import NO_DELTA
from ._data import NO_UNIT, VERDICT_ORDER, PlanView

CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0 auto;max-width:1180px;
padding:0 1.2em 3em;color:#1e1e1e;background:#fff}
h1{font-size:1.5em;margin:.8em 0 .2em}h2{font-size:1.15em;margin:1.6em 0 .3em;
border-bottom:1px solid #ddd}h3{font-size:1em;margin:1.1em 0 .2em}
div.wide{overflow-x:auto}p.note,figcaption{color:#555;font-size:.9em}
table{border-collapse:collapse;font-size:.86em;margin:.4em 0}
th,td{padding:.25em .6em;border-bottom:1px solid #e4e4e4;text-align:left;vertical-align:top}
th{background:#f4f4f4}table.sortable th{cursor:pointer;user-select:none}
table.sortable th:after{content:"\\00a0\\2195";color:#aaa}td.num{text-align:right;
white-space:nowrap;font-variant-numeric:tabular-nums}
.v{font-weight:600;padding:.05em .45em;border-radius:.3em;color:#fff}
.FAIL{background:#c01c28}.PASS{background:#26a269}.INCONCLUSIVE{background:#e5a50a}
.NO_DELTA{background:#77767b}img{max-width:100%;height:auto;border:1px solid #eee}
figure{margin:.6em 0}code{font-size:.88em;word-break:break-all}nav{margin-top:.8em}
"""

# Click a header to sort by it (again: reverse). Cells sort by data-sort when they have one.
SORTER = """
document.querySelectorAll("table.sortable").forEach(function (t) {
  t.querySelectorAll("th").forEach(function (th, col) {
    th.addEventListener("click", function () {
      var body = t.tBodies[0], rows = Array.from(body.rows);
      var dir = th.dataset.dir === "asc" ? -1 : 1;
      t.querySelectorAll("th").forEach(function (h) { delete h.dataset.dir; });
      th.dataset.dir = dir === 1 ? "asc" : "desc";
      function key(r) {
        var c = r.cells[col], s = c.dataset.sort !== undefined ? c.dataset.sort : c.textContent;
        var x = parseFloat(s);
        return s === "" ? null : (isNaN(x) ? s : x);
      }
      rows.sort(function (a, b) {
        var x = key(a), y = key(b);
        if (x === null || y === null) { return x === y ? 0 : (x === null ? 1 : -1); }
        return (x < y ? -1 : x > y ? 1 : 0) * dir;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def esc(value) -> str:
    return html.escape(str(value), quote=True)


def fmt_p(p: float) -> str:
    """A probability as the CLI prints it."""
    return f"{p:.4f}" if p >= 1e-3 or p == 0 else f"{p:.2e}"


def fmt_ci(ci: Sequence[float]) -> str:
    return f"[{fmt_p(ci[0])}, {fmt_p(ci[1])}]"


def page(title: str, body: str, *, script: str = "") -> str:
    tail = f"<script>{script}</script>\n" if script else ""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        '<meta name="generator" content="sdlcs report">\n'
        f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        f"{body}\n{tail}</body>\n</html>\n"
    )


def verdict_span(v: str) -> str:
    return f'<span class="v {esc(v)}">{esc(v)}</span>'


def td(text, sort=None, num=False) -> str:
    attrs = (' class="num"' if num else "") + ("" if sort is None else f' data-sort="{esc(sort)}"')
    return f"<td{attrs}>{text}</td>"


def img_tag(src: str, alt: str, size: tuple[int, int]) -> str:
    w, h = size
    return f'<img src="{esc(src)}" alt="{esc(alt)}" width="{w}" height="{h}">'


def _kv_table(rows: Sequence[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{esc(k)}</th><td>{v}</td></tr>\n" for k, v in rows)
    return f"<table>\n{body}</table>"


def index_page(
    views: Sequence[PlanView],
    links: Sequence[str],
    summary: tuple[str, tuple[int, int]] | None,
    meta: dict,
) -> str:
    """The index: one row per plan (in the order given), the obtained-vs-planned plot."""
    rows = []
    for view, link in zip(views, links, strict=True):
        r, plan = view.report, view.plan
        delta = r.planned_delta
        rows.append(
            "<tr>"
            + td(f'<a href="{esc(link)}">{esc(view.name)}</a>', view.name)
            + td(esc(plan.system.name))
            + td(esc(plan.method))
            + td(esc(view.contact_form))
            + td("-" if delta is None else f"{delta:g}", "" if delta is None else repr(delta), True)
            + td(fmt_p(r.probability), repr(r.probability), True)
            + td(fmt_ci(r.ci), repr(r.ci[1]), True)
            + td(verdict_span(r.verdict), VERDICT_ORDER.index(r.verdict))
            + td(f"{r.lcp_failures:,}", r.lcp_failures, True)
            + td(f"{r.replay_max_dev:.2e}", repr(r.replay_max_dev), True)
            + "</tr>"
        )
    header = "".join(
        f"<th>{h}</th>"
        for h in (
            "plan",
            "system",
            "method",
            "contact form",
            "planned &Delta;",
            "P(violation)",
            f"{meta['confidence']:.0%} interval",
            "verdict",
            "LCP failures",
            "replay max&nbsp;|dev|",
        )
    )
    counts = {v: sum(x.report.verdict == v for x in views) for v in VERDICT_ORDER}
    tally = ", ".join(f"{n} {v}" for v, n in counts.items() if n)
    no_delta = [v.name for v in views if v.report.verdict == NO_DELTA]
    if summary is None:
        plot = "<p class=note>No plan promises a Delta: no obtained-vs-planned plot.</p>"
    else:
        src, size = summary
        omitted = (
            f" Not in the plot: the {len(no_delta)} plan(s) whose method promises no Delta "
            f"(NO_DELTA: {', '.join(UNPROMISED_METHODS)}): {esc(', '.join(no_delta))}."
            if no_delta
            else ""
        )
        plot = (
            f"<figure>{img_tag(src, 'obtained against planned violation probability', size)}"
            "<figcaption>Obtained P(violation) against the planned Delta, log axes, with "
            f"{meta['confidence']:.0%} Clopper-Pearson intervals. Below the dashed diagonal "
            "the plan keeps its promise. Plans at the same Delta are set slightly apart by "
            "contact form (filled and open markers); an estimate of 0 is drawn at the "
            f"bottom of the axis.{omitted}</figcaption></figure>"
        )
    body = f"""<h1>Verification report: {len(views)} plan(s)</h1>
<p>{tally}. {meta["samples"]} samples per plan, seed {esc(meta["seeds"])},
events = {esc(meta["events"])}; verdict against the planned Delta: PASS if the interval lies
below it, FAIL if above, INCONCLUSIVE otherwise, NO_DELTA where the method promises none.
Rows: FAILs first; click a column to sort.</p>
<div class="wide"><table class="sortable" id="plans">
<thead><tr>{header}</tr></thead>
<tbody>
{chr(10).join(rows)}
</tbody>
</table></div>
<h2>Obtained against planned</h2>
{plot}
<p class=note>{_footer(meta)}</p>"""
    return page("sdlcs report", body, script=SORTER)


def _footer(meta: dict) -> str:
    return (
        f"Written by sdlcs_jax {esc(meta['version'])} on {esc(meta['written'])}. "
        f"The system models define no units: axes say &ldquo;{NO_UNIT}&rdquo;."
    )


def _json(value) -> str:
    text = json.dumps(value, sort_keys=True, default=_plain)
    return f"<code>{esc(text)}</code>"


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def _row_text(view: PlanView, l: int) -> str:
    """A constraint row in words: `cart_pos <= 0.05`, or `a . x <= b` on several states."""
    c = view.plan.task.constraints[l]
    names = view.plan.system.state_names
    nz = [i for i, a in enumerate(c.a) if a != 0]
    if len(nz) == 1:
        (i,) = nz
        a = c.a[i]
        return f"{names[i]} {'&le;' if a > 0 else '&ge;'} {c.b / a:g}"
    terms = " + ".join(f"{c.a[i]:g}&middot;{esc(names[i])}" for i in nz)
    return f"{terms} &le; {c.b:g}"


def _when(view: PlanView, l: int) -> str:
    c = view.plan.task.constraints[l]
    return c.when if isinstance(c.when, str) else "steps " + ", ".join(map(str, c.when))


def _num(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.4g}" if 1e-3 <= abs(x) < 1e5 else f"{x:.3e}"


def plan_page(
    view: PlanView,
    figures: Sequence[tuple[str, str, str, str, tuple[int, int]]],
    index_link: str,
    meta: dict,
) -> str:
    """One plan's page; `figures` are (name, title, caption, src, (width, height)) in order."""
    r, plan, system = view.report, view.plan, view.plan.system
    multi = r.multiple_solution_lcps
    delta = "none (NO_DELTA)" if r.planned_delta is None else f"{r.planned_delta:g}"
    summary = _kv_table(
        [
            ("verdict", verdict_span(r.verdict)),
            ("P(violation)", f"{fmt_p(r.probability)} ({r.violations:,} of {r.samples:,})"),
            (f"{r.confidence:.0%} Clopper-Pearson", fmt_ci(r.ci)),
            (f"{r.confidence:.0%} Wilson", fmt_ci(r.wilson)),
            ("planned Delta", delta),
            ("events counted", esc(r.events)),
            (
                "terminal set violated or an LCP failed",
                f"{fmt_p(r.terminal_violations / r.samples)} "
                f"({r.terminal_violations:,} of {r.samples:,})",
            ),
            ("LCP failures", f"{r.lcp_failures:,} samples ({r.failed_solves:,} solves)"),
            (
                "LCPs with several solutions",
                "not counted" if multi is None else f"{multi:,}",
            ),
            (f"mode agreement, {view.mode_names[-2]}", f"{view.modes.rate[-2]:.4f}"),
            ("mode agreement (all channels)", f"{r.mode_agreement:.4f}"),
            ("noise-free replay: max |x - x-bar|", f"{r.replay_max_dev:.3e}"),
            ("noise-free replay violates", "yes" if r.replay_violates else "no"),
        ]
    )
    sections = []
    for name, title, caption, src, size in figures:
        sections.append(
            f"<h2>{esc(title)}</h2>\n<figure>{img_tag(src, title, size)}"
            f"<figcaption>{esc(caption)}</figcaption></figure>"
        )
        if name in _TABLES:
            sections.append(_TABLES[name](view))
    sections.append(_replay_section(view))
    body = f"""<nav><a href="{esc(index_link)}">&larr; all plans</a></nav>
<h1>{esc(view.name)}</h1>
<p>{esc(system.name)}, {esc(plan.method)}, contact form {esc(view.contact_form)}:
P(violation) = {fmt_p(r.probability)}, interval {fmt_ci(r.ci)}, planned Delta {delta}
&rarr; {verdict_span(r.verdict)}</p>
{summary}
{chr(10).join(sections)}
<h2>Settings and provenance</h2>
{_provenance(view, meta)}
<p class=note>{_footer(meta)}</p>"""
    return page(f"{view.name}: sdlcs report", body)


def _constraints_table(view: PlanView) -> str:
    task, pc = view.plan.task, view.per_constraint
    rows = []
    for l, c in enumerate(task.constraints):
        rows.append(
            f"<tr><td>{esc(c.name)}</td><td>{_row_text(view, l)}</td>"
            f"<td>{esc(_when(view, l))}</td><td class=num>{_num(c.risk)}</td>"
            f"<td class=num>{'yes' if view.counted[l].any() else 'no'}</td>"
            f"<td class=num>{fmt_p(pc.rate[l])}</td>"
            f"<td class=num>{fmt_ci((pc.lo[l], pc.hi[l]))}</td></tr>"
        )
    head = (
        "<tr><th>row</th><th>constraint</th><th>applies</th><th>allotted risk per step</th>"
        "<th>counted</th><th>violated at any step</th><th>interval</th></tr>"
    )
    return f"<table>\n{head}\n{chr(10).join(rows)}\n</table>"


def _modes_table(view: PlanView) -> str:
    m, names = view.modes, view.mode_names
    rows = "".join(
        f"<tr><td>{esc(n)}</td><td class=num>{m.rate[i]:.4f}</td>"
        f"<td class=num>[{m.lo[i]:.4f}, {m.hi[i]:.4f}]</td></tr>\n"
        for i, n in enumerate(names)
    )
    return f"<table>\n<tr><th>channel</th><th>agreement</th><th>interval</th></tr>\n{rows}</table>"


def _replay_section(view: PlanView) -> str:
    r, names = view.report, view.plan.system.state_names
    dev = view.replay.x - np.asarray(view.plan.x)
    rows = "".join(
        f"<tr><td>{esc(n)}</td><td class=num>{r.replay_dev[i]:.3e}</td>"
        f"<td class=num>{dev[-1, i]:+.3e}</td></tr>\n"
        for i, n in enumerate(names)
    )
    verdict = (
        "itself violates a counted constraint (or an LCP fails)"
        if r.replay_violates
        else "keeps every counted constraint"
    )
    return (
        "<h2>Noise-free replay against the plan</h2>\n<p>The plan's inputs run once on the "
        "exact LCP at the nominal parameters with no noise (the orange dashed lines above). "
        f"The replay {verdict}. A large deviation means that the plan's own model of "
        "contact differs from the exact system's.</p>\n"
        "<table>\n<tr><th>state</th><th>max over steps |replay - plan|</th>"
        f"<th>at step N: replay - plan</th></tr>\n{rows}</table>\n"
        f"<p class=note>In the states' own units ({NO_UNIT} by the model).</p>"
    )


#: The numbers shown under the figure of the same name.
_TABLES = {"violations": _constraints_table, "modes": _modes_table}


def _provenance(view: PlanView, meta: dict) -> str:
    plan, task, system, r = view.plan, view.plan.task, view.plan.system, view.report
    planner = _kv_table(
        [
            ("plan file", esc(view.source or "(not from a file)")),
            ("method", esc(plan.method)),
            ("solver", esc(plan.solver)),
            ("status", esc(plan.status)),
            ("relative gap", f"{plan.gap:.3g}"),
            ("objective", f"{plan.objective:.6g}"),
            ("solve time", f"{plan.solve_time:.2f} s"),
        ]
        + [(f"setting: {k}", _json(v)) for k, v in sorted(plan.settings.items())]
    )
    task_rows = _kv_table(
        [
            ("horizon N", str(task.horizon)),
            ("dt", f"{task.dt:g} (time unit not stated)"),
            ("x0 (mean)", _json(np.asarray(task.x0))),
            ("Sigma0 diagonal", _json(np.diag(np.asarray(task.Sigma0)))),
            ("input bounds", _json([np.asarray(task.u_min), np.asarray(task.u_max)])),
            ("epsilon", f"{task.epsilon:g}"),
            ("big-M", f"{task.big_m:g}"),
            ("lambda_u", _json(np.asarray(task.lambda_u))),
            ("Delta", f"{task.delta:g}"),
            ("Sigma_y reading", esc(task.sigma_y)),
        ]
    )
    system_rows = _kv_table(
        [
            ("name", esc(system.name)),
            ("states", esc(", ".join(system.state_names))),
            ("inputs", esc(", ".join(system.input_names))),
            ("contact channels", esc(", ".join(system.contact_names))),
            ("parameters", _json(system.params)),
            ("parameter std", _json(system.param_std)),
            ("W diagonal", _json(np.diag(np.asarray(system.W)))),
            ("V diagonal", _json(np.diag(np.asarray(system.V)))),
        ]
    )
    kept = 0 if r.trajectories is None else r.trajectories.shape[0]
    verification = _kv_table(
        [
            ("samples", f"{r.samples:,}"),
            ("seed", str(r.seed)),
            ("confidence", f"{r.confidence:g}"),
            ("events", esc(r.events)),
            ("LCP solver", esc(r.solver)),
            ("sampled rollouts in the fans", f"{kept:,} (the first ones)"),
            ("devices", str(r.devices)),
            ("wall time", f"{r.wall_s:.2f} s (compile {r.compile_s:.2f} s)"),
            ("rollouts/s", f"{r.rollouts_per_s:,.0f}"),
            ("sdlcs_jax", esc(meta["version"])),
        ]
    )
    return (
        f"<h3>Planner</h3>\n{planner}\n<h3>Task</h3>\n{task_rows}\n"
        f"<h3>System</h3>\n{system_rows}\n<h3>Verification</h3>\n{verification}"
    )
