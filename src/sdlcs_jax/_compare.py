"""The paper's comparison (Tables I-III): every method planned at the paper's settings and
judged by one verifier, one sample count, one seed."""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

from . import systems
from ._plan import Plan
from ._plan_io import load_plan, save_plan, write_json_atomic, write_text_atomic
from ._planning import make_plan
from ._verify import verify

#: The paper's Monte Carlo results (1000 samples): obtained Delta per setting.
PAPER_RESULTS = {
    "cartpole_softwalls": {
        "miqpcc": {0.5: 0.190, 0.2: 0.147, 0.1: 0.085, 0.02: 0.020},
        "erm": {1e3: 0.75, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 0.91},
    },
    "sliding_box": {
        "miqpcc": {0.5: 0.080, 0.1: 0.051, 0.01: 0.027, 0.002: 0.010},
        "erm": {1e3: 1.0, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 0.91},
    },
    "dual_manipulators": {
        "miqpcc": {0.5: 0.419, 0.4: 0.317, 0.3: 0.257, 0.2: 0.217},
        "erm": {1e3: 1.0, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 1.0},
    },
}
ERM_BETAS = (1e3, 1e4, 1e5)
CCC_DELTA_Z = 0.5
#: Every method of the comparison, in the order of its rows.
METHODS = ("miqpcc", "nominal", "erm", "ccc")
#: Task settings of the contact="lcp" variant that differ from the benchmark's defaults: the
#: cartpole needs more input authority when it cannot use the epsilon band as extra force
#: (measured: infeasible at 4 N, feasible from about 6 N).
LCP_VARIANT_TASK = {"cartpole_softwalls": {"u_bound": 6.0}}
_SETTING = {"miqpcc": "Delta", "nominal": None, "erm": "beta", "ccc": "Delta_z"}


def plan_filename(
    system: str, method: str, value: float | None = None, contact: str = "paper"
) -> str:
    """`<system>_<method>[_lcp]_<d|b|z><value>.json`: d = Delta, b = beta, z = Delta_z.

    `_lcp` marks plans made with `contact="lcp"` (y-bar = 0 in contact). The nominal plan
    has no setting (it is noise-free, so Delta does not change it): `<system>_nominal[_lcp].json`,
    and `value` is ignored.
    """
    variant = "_lcp" if contact == "lcp" else ""
    if method == "nominal":
        return f"{system}_nominal{variant}.json"
    tag = {"miqpcc": "d", "erm": "b", "ccc": "z"}[method]
    return f"{system}_{method}{variant}_{tag}{value:g}.json"


def paper_settings(
    system: str,
    methods: Iterable[str] = METHODS,
    contacts: Iterable[str] = ("paper", "lcp"),
):
    """`(method, value, contact)` of the paper's table for `system`: MIQPCC and the nominal
    plan in each contact form of `contacts` (the nominal plan's value is None)."""
    out = []
    contacts = tuple(contacts)
    for method in methods:
        if method == "miqpcc":
            deltas = systems.benchmark(system).paper_deltas
            out += [("miqpcc", d, c) for c in contacts for d in deltas]
        elif method == "nominal":
            out += [("nominal", None, c) for c in contacts]
        elif method == "erm":
            out += [("erm", b, "paper") for b in ERM_BETAS]
        elif method == "ccc":
            out.append(("ccc", CCC_DELTA_Z, "paper"))
        else:
            raise ValueError(f"methods: unknown method {method!r}")
    return out


def make_paper_plan(
    system_name: str,
    method: str,
    value: float | None,
    *,
    time_limit=None,
    contact: str = "paper",
) -> Plan:
    """Plan one entry of the paper's table (the nominal plan and the baselines at the task of
    the paper's largest Delta; the nominal plan does not depend on Delta)."""
    options = LCP_VARIANT_TASK.get(system_name, {}) if contact == "lcp" else {}
    if method == "miqpcc":
        system, task = systems.get(system_name, value, **options)
        return make_plan(system, task, "miqpcc", time_limit=time_limit, contact=contact)
    if method == "nominal":
        system, task = systems.get(system_name, **options)
        return make_plan(system, task, "nominal", time_limit=time_limit, contact=contact)
    system, task = systems.get(system_name)
    if method == "erm":
        return make_plan(system, task, "erm", beta=value)
    return make_plan(system, task, "ccc", delta_z=value)


def write_paper_plans(
    out_dir: str | Path,
    system_names: Iterable[str] | None = None,
    methods: Iterable[str] = METHODS,
    *,
    contacts: Iterable[str] = ("paper", "lcp"),
    time_limit: float | None = 60.0,
    log=print,
) -> list[Path]:
    """Plan every benchmark at the paper's settings and write the plan files to `out_dir`.

    MIQPCC and nominal plans are made in each contact form of `contacts` ("paper": the
    paper's epsilon band; "lcp": y-bar = 0 in contact). MIQPCC plans are chained
    (`sdlcs_jax.plan.paper_plans`): the smallest Delta is solved first and warm-starts the
    next, reaching the same optima faster. The nominal plan is one per contact form (it is
    noise-free: Delta does not change it).
    """
    from .plan import paper_plans

    methods, contacts = tuple(methods), tuple(contacts)
    written = []

    def store(name, method, value, plan, seconds, contact="paper"):
        path = Path(out_dir) / plan_filename(name, method, value, contact)
        save_plan(plan, path)
        written.append(path)
        log(
            f"{path}: status={plan.status} objective={plan.objective:.6g} gap={plan.gap:.2g} "
            f"({seconds:.1f} s)"
        )

    for name in system_names or systems.names():
        for contact in contacts if "miqpcc" in methods else ():
            options = LCP_VARIANT_TASK.get(name, {}) if contact == "lcp" else {}
            t = time.perf_counter()
            chain = list(paper_plans([name], time_limit=time_limit, contact=contact, **options))
            log(f"{name} miqpcc contact={contact}: {time.perf_counter() - t:.1f} s for the chain")
            for _, delta, plan in chain:
                store(name, "miqpcc", delta, plan, plan.solve_time, contact)
        others = [m for m in methods if m != "miqpcc"]
        for method, value, contact in paper_settings(name, others, contacts):
            t = time.perf_counter()
            plan = make_paper_plan(name, method, value, time_limit=time_limit, contact=contact)
            store(name, method, value, plan, time.perf_counter() - t, contact)
    return written


def _fmt(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 or p == 0 else f"{p:.1e}"


def compare(
    system_name: str,
    *,
    samples: int = 100_000,
    seed: int = 0,
    plans_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    time_limit: float | None = 60.0,
    progress=None,
) -> tuple[str, dict]:
    """Plan (or load) every method, verify each, and return (Markdown, JSON-able dict).

    The methods are those of `METHODS`: MIQPCC at the paper's Delta values and the nominal
    (noise-free) plan, each in both contact forms, ERM at the paper's betas and CCC at
    Delta_z = 0.5. Stored plans in `plans_dir` named by `plan_filename` are reused; missing
    ones are planned. Every plan is verified twice with the same draws: on all constraints and
    on the terminal set alone (the paper judges its baselines by the terminal set). Rows of
    the nominal plan have `setting` and `value` None.
    """
    rows = []
    paper = PAPER_RESULTS[system_name]
    for method, value, contact in paper_settings(system_name):
        name = plan_filename(system_name, method, value, contact)
        stored = Path(plans_dir) / name if plans_dir else None
        if stored is not None and stored.is_file():
            plan = load_plan(stored)
        else:
            plan = make_paper_plan(
                system_name, method, value, time_limit=time_limit, contact=contact
            )
        full = verify(plan, samples, seed, progress=progress)
        term = verify(plan, samples, seed, events="terminal", progress=progress)
        rows.append(
            {
                "method": method if contact == "paper" else f"{method} (contact=lcp)",
                "setting": _SETTING[method],
                "value": value,
                "plan_status": plan.status,
                "objective": plan.objective,
                "all": {"p": full.probability, "ci": list(full.ci)},
                "terminal": {"p": term.probability, "ci": list(term.ci)},
                "lcp_failures": full.lcp_failures,
                "mode_agreement": full.mode_agreement,
                "replay_max_dev": full.replay_max_dev,
                "paper": paper.get(method, {}).get(value) if contact == "paper" else None,
            }
        )
    data = {"system": system_name, "samples": samples, "seed": seed, "rows": rows}
    md = _markdown(data)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / f"{system_name}.md", md + "\n")
        write_json_atomic(out / f"{system_name}.json", data)
    return md, data


def _markdown(data: dict) -> str:
    lines = [
        f"### {data['system']}: obtained violation probability "
        f"({data['samples']:,} samples, seed {data['seed']}, 95 % Clopper-Pearson)",
        "",
        "| method | setting | plan status | all constraints | terminal set | paper (1000) |",
        "|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        a, t = r["all"], r["terminal"]
        paper = "-" if r["paper"] is None else f"{r['paper']:.3f}"
        setting = "-" if r["setting"] is None else f"{r['setting']} = {r['value']:g}"
        lines.append(
            f"| {r['method']} | {setting} | {r['plan_status']} | "
            f"{_fmt(a['p'])} [{_fmt(a['ci'][0])}, {_fmt(a['ci'][1])}] | "
            f"{_fmt(t['p'])} [{_fmt(t['ci'][0])}, {_fmt(t['ci'][1])}] | {paper} |"
        )
    lines.append("")
    lines.append(
        "The paper judges MIQPCC plans on all constraints and ERM/CCC on the terminal set; "
        "both are shown for every plan. The nominal plan (noise-free, no setting) is not in "
        "the paper's tables."
    )
    return "\n".join(lines)
