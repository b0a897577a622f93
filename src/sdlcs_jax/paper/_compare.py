"""The paper's comparison (Tables I-III): every method planned at the paper's settings and
judged by one verifier, one sample count, one seed."""

from __future__ import annotations

from pathlib import Path

from .._atomic import write_json_atomic, write_text_atomic
from .._plan_io import load_plan
from .._probability import clopper_pearson
from .._verify import verify
from ..contact import AbstractContactModel
from ..contact import parse as parse_contact_model
from ._plans import make_paper_plan
from ._tables import PAPER_RESULTS, paper_settings, plan_filename

__all__ = ["compare"]

#: The setting each method's value is, in the table's words.
_SETTING = {"miqpcc": "Delta", "nominal": None, "erm": "beta", "ccc": "Delta_z"}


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
    contact_model: str | AbstractContactModel | None = None,
) -> tuple[str, dict]:
    """Plan (or load) every method, verify each, and return (Markdown, JSON-able dict).

    The methods are every planning method: MIQPCC at the paper's Delta values and the nominal
    (noise-free) plan, each in both contact forms, ERM at the paper's betas and CCC at
    Delta_z = 0.5. Stored plans in `plans_dir` named by `plan_filename` are reused; missing
    ones are planned. Every plan is verified once; its samples are judged on all constraints
    and, in the same pass, on the terminal set alone (the paper judges its baselines by the
    terminal set; the numbers are those of `verify(..., events="terminal")`). Rows of
    the nominal plan have `setting` and `value` None. `contact_model` is the verifier's
    (default exact; see `sdlcs_jax.verify`): the table's title and the JSON (`contact_model`)
    name a non-exact one.
    """
    model = parse_contact_model(contact_model)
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
        full = verify(plan, samples, seed, progress=progress, contact_model=model)
        k_term = full.terminal_violations  # events="terminal" counted in the same pass
        rows.append(
            {
                "method": method if contact == "paper" else f"{method} (contact=lcp)",
                "setting": _SETTING[method],
                "value": value,
                "plan_status": plan.status,
                "objective": plan.objective,
                "all": {"p": full.probability, "ci": list(full.ci)},
                "terminal": {
                    "p": k_term / full.samples,
                    "ci": list(clopper_pearson(k_term, full.samples, full.confidence)),
                },
                "lcp_failures": full.lcp_failures,
                "mode_agreement": full.mode_agreement,
                # jointly over the channels whose force acts on the state (a nonzero column
                # of C): the friction slack (gamma) of the box and the dual manipulators is
                # left out, its realised mode being one of a sticking LCP's many solutions
                "mode_agreement_acting": full.mode_agreement_acting,
                "mode_channels_left_out": list(full.mode_channels_left_out),
                "mode_agreement_per_channel": dict(full.mode_agreement_per_channel),
                "replay_max_dev": full.replay_max_dev,
                "paper": (
                    paper.get(method, {}).get(value)
                    if contact == "paper" and value is not None  # nominal: no value
                    else None
                ),
            }
        )
    data: dict = {"system": system_name, "samples": samples, "seed": seed, "rows": rows}
    if not model.is_exact:  # the exact model's JSON stays as it was
        data["contact_model"] = model.name
    md = _markdown(data)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / f"{system_name}.md", md + "\n")
        write_json_atomic(out / f"{system_name}.json", data)
    return md, data


def _markdown(data: dict) -> str:
    model = data.get("contact_model", "exact")
    lines = [
        f"### {data['system']}: obtained violation probability "
        f"({data['samples']:,} samples, seed {data['seed']}, 95 % Clopper-Pearson"
        + ("" if model == "exact" else f"; contact model {model}, not the exact LCP")
        + ")",
        "",
        "| method | setting | plan status | all constraints | terminal set | paper (1000) "
        "| mode agreement (acting channels) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        a, t = r["all"], r["terminal"]
        paper = "-" if r["paper"] is None else f"{r['paper']:.3f}"
        setting = "-" if r["setting"] is None else f"{r['setting']} = {r['value']:g}"
        lines.append(
            f"| {r['method']} | {setting} | {r['plan_status']} | "
            f"{_fmt(a['p'])} [{_fmt(a['ci'][0])}, {_fmt(a['ci'][1])}] | "
            f"{_fmt(t['p'])} [{_fmt(t['ci'][0])}, {_fmt(t['ci'][1])}] | {paper} | "
            f"{r['mode_agreement_acting']:.3f} |"
        )
    left_out = sorted({c for r in data["rows"] for c in r["mode_channels_left_out"]})
    lines.append("")
    lines.append(
        "The paper judges MIQPCC plans on all constraints and ERM/CCC on the terminal set; "
        "both are shown for every plan. The nominal plan (noise-free, no setting) is not in "
        "the paper's tables. Mode agreement: the fraction of samples whose realised contact "
        "modes equal the plan's at every step, jointly over the channels whose force acts on "
        "the state"
        + (
            f" ({', '.join(left_out)} left out: a slack, whose realised mode is one of a "
            "sticking LCP's many solutions; all channels and each channel in the JSON)."
            if left_out
            else " (here every channel; each channel in the JSON)."
        )
    )
    return "\n".join(lines)
