"""The notebooks run top to bottom in small mode, are committed without outputs, and their
figures have labelled axes and the legends they need.

Each notebook is executed by nbclient in a kernel of *this* interpreter (a kernel spec written
to a temporary folder, so that no user-level "python3" spec can point elsewhere), with the
working directory `notebooks/` and `SDLCS_NOTEBOOK_SMALL=1`. Warnings raised inside the
kernel stay there (they print to the cell's stderr); only a cell error fails the test. The
notebooks share one persistent JAX compilation cache for the session, so a system structure
compiled by one notebook is reused by the next (measured: 92 s -> 74 s for the four).

The figure check runs in the same execution: a first cell (added in memory only) selects the
Agg backend, under which `plt.show()` neither displays nor closes a figure, and a last cell
runs `figure_problems` (its source sent to the kernel) on every open figure and prints the
result for the test to assert on. A cell after it prints a few of the notebook's own
numbers, which `check_numbers` checks against the library (run here with the notebook's
settings) and independent references.
"""

import inspect
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
Figure = pytest.importorskip("matplotlib.figure").Figure

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "sdlcs-notebook-test"
TIMEOUT_S = 600  # per cell
MARKER = "FIGURE-CHECK "  # starts the line the last injected cell prints


def figure_problems(figures) -> tuple[int, list[str]]:
    """(axes checked, problems): axes with data but no x or y label, or no legend it needs.

    An axes holds data if it has lines, collections, patches or images; hidden axes and
    colorbars (label "<colorbar>") are exempt. Labels: its own, or for the axis it shares
    with a twin (an axes at the same position, e.g. from `twinx`), the twin's. A legend is
    needed where the axes has more than one distinct artist label (not starting with "_"): a
    legend on the axes or on a twin whose entries include every one of those labels.
    Self-contained (it runs inside the notebook's kernel).
    """
    import numpy as np

    checked, problems = 0, []
    for fig in figures:
        name = f"figure {getattr(fig, 'number', '?')} ({fig.get_suptitle()!r})"
        for k, ax in enumerate(fig.axes):
            if not (ax.get_visible() and ax.axison) or ax.get_label() == "<colorbar>":
                continue
            if not (ax.lines or ax.collections or ax.patches or ax.images):
                continue
            checked += 1
            where = f"{name}, axes {k} ({ax.get_title() or ax.get_title('left')!r})"
            bounds = np.asarray(ax.get_position().bounds)
            group = [ax] + [
                other
                for other in fig.axes
                if other is not ax and np.allclose(other.get_position().bounds, bounds)
            ]
            for axis in ("x", "y"):
                shared = getattr(ax, f"get_shared_{axis}_axes")()
                owners = [a for a in group if a is ax or shared.joined(ax, a)]
                if not any(getattr(a, f"get_{axis}label")().strip() for a in owners):
                    problems.append(f"{where}: no {axis} label")
            labels = set(ax.get_legend_handles_labels()[1])
            if len(labels) > 1:
                listed = set()
                for a in group:
                    if a.get_legend() is not None:
                        listed |= {t.get_text() for t in a.get_legend().get_texts()}
                if not labels <= listed:
                    missing = ", ".join(sorted(labels - listed))
                    problems.append(
                        f"{where}: {len(labels)} labelled artists, not in a legend: {missing}"
                    )
    return checked, problems


FIRST_CELL = """\
import warnings

import matplotlib

matplotlib.use("Agg")  # figures stay open for the last cell (plt.show() is a no-op)
warnings.filterwarnings("ignore", "FigureCanvasAgg is non-interactive")
"""
LAST_CELL = f"""\
import json as _json

import matplotlib.pyplot as _plt

{inspect.getsource(figure_problems)}
_checked, _problems = figure_problems([_plt.figure(n) for n in _plt.get_fignums()])
print({MARKER!r} + _json.dumps(dict(axes=_checked, problems=_problems)))
"""


# One number (or a few) of each notebook, read from its kernel after the run and checked in
# this process against the library or an independent reference (`check_numbers`).
PROBE = "NOTEBOOK-NUMBERS "
PROBES = {
    "01_quickstart": """\
_numbers = dict(
    samples=SAMPLES,
    violations=report.violations,
    paper_replay_dev=paper_report.replay_max_dev,
    paper_probability=paper_report.probability,
)
""",
    "02_paper_reproduction": """\
_row = next(
    r
    for r in tables["cartpole_softwalls"]["rows"]
    if r["method"] == "miqpcc (contact=lcp)" and r["value"] == 0.5
)
_numbers = dict(
    samples=TABLE_SAMPLES, p=_row["all"]["p"], ci=_row["all"]["ci"], modes=_row["mode_agreement"]
)
""",
    "03_statistics": """\
import os as _os

_dir = _os.environ["SDLCS_PROBE_DIR"]
for _s in sweep:
    sj.save_plan(_s["plan"], _os.path.join(_dir, f"03_{_s['delta']:g}.json"))
_numbers = dict(
    samples=SAMPLES,
    sweep=[
        dict(delta=s["delta"], p=s["report"].probability, ci=list(s["report"].ci),
             objective=s["plan"].objective)
        for s in sweep
    ],
    coverage=float(exact_coverage(sj.clopper_pearson, 100, np.array([0.1]))[0]),
)
""",
    "04_own_system": """\
import os as _os

sj.save_plan(plans["lcp", 0.1], _os.path.join(_os.environ["SDLCS_PROBE_DIR"], "04.json"))
_numbers = dict(samples=SAMPLES, violations=reports["lcp", 0.1].violations,
                replay_dev=reports["lcp", 0.1].replay_max_dev)
""",
    "07_feedback_policies": """\
import os as _os

sj.save_plan(planned, _os.path.join(_os.environ["SDLCS_PROBE_DIR"], "07.json"))
_numbers = dict(samples=SAMPLES, open=rep_open.violations, after=rep_fb.violations,
                after_saturation=rep_fb.saturation.tolist(), planned=rep_planned.violations)
""",
    "06_why_the_numbers_differ": """\
import os as _os

import numpy as _np

_live = next(
    c for c in cart if c["form"] == "lcp" and c["u_bound"] == 6.0 and c["lambda_u"] == 10.0
)
sj.save_plan(_live["plan"], _os.path.join(_os.environ["SDLCS_PROBE_DIR"], "06.json"))
_dt = next(d for d in dt_rows if d["form"] == "lcp")
sj.save_plan(_dt["plan"], _os.path.join(_os.environ["SDLCS_PROBE_DIR"], "06_dt.json"))
_numbers = dict(samples=SAMPLES, margins=MARGINS, margin_p=margin[0.1], live_p=_live["p"],
                dual=[dict(status=d["status"], left=d["left"]) for d in dual + inertial],
                dt=_dt["dt"], dt_p=_dt["p"],
                coast={k: _np.asarray(v.x)[:, :2].tolist() for k, v in coast.items()})
""",
    "05_certified_planning": """\
import os as _os

_last = sweep[-1]
sj.save_plan(_last["result"].plan, _os.path.join(_os.environ["SDLCS_PROBE_DIR"], "05.json"))
_numbers = dict(delta=_last["delta"], p_certified=_last["p_certified"],
                uniform_objective=_last["result"].uniform.objective,
                rows=len(runs))
""",
}


def probe_cell(stem: str) -> str:
    return PROBES[stem] + f"print({PROBE!r} + _json.dumps(_numbers))\n"


def check_numbers(stem: str, got: dict, probe_dir: Path) -> None:
    """The notebook's numbers against the library, run here with the notebook's settings."""
    from helpers import (
        check_plan_by_hand,
        clopper_pearson_reference,
        exact_coverage,
        independent_replay,
    )

    import sdlcs_jax as sj

    plans = NOTEBOOK_DIR.parent / "verify" / "plans"
    lcp = sj.load_plan(plans / "cartpole_softwalls_miqpcc_lcp_d0.5.json")
    if stem == "01_quickstart":
        # the verified plan's count, and the paper-form plan's replay (0.24 rad/s, README)
        assert got["violations"] == sj.verify(lcp, got["samples"], seed=0).violations
        paper = sj.load_plan(plans / "cartpole_softwalls_miqpcc_d0.5.json")
        dev = np.abs(independent_replay(paper) - np.asarray(paper.x)).max()
        assert got["paper_replay_dev"] == pytest.approx(dev, rel=1e-9) and dev > 0.2
        assert got["paper_probability"] == 1.0
    elif stem == "02_paper_reproduction":
        report = sj.verify(lcp, got["samples"], seed=0)
        assert got["p"] == report.probability and got["ci"] == list(report.ci)
        assert got["modes"] == report.mode_agreement
    elif stem == "03_statistics":
        # the live sweep re-plans the stored contact="lcp" plans (its P is verify's of its own
        # plans: the random key follows the plan's content), and crosses the diagonal
        # between Delta = 0.1 (kept) and 0.02 (not kept), as the README says (near 0.06)
        sweep = {s["delta"]: s for s in got["sweep"]}
        assert set(sweep) >= {0.5, 0.1, 0.02}
        for delta in (0.5, 0.1, 0.02):
            stored = sj.load_plan(plans / f"cartpole_softwalls_miqpcc_lcp_d{delta:g}.json")
            live = sj.load_plan(probe_dir / f"03_{delta:g}.json")
            assert live.objective == pytest.approx(stored.objective, rel=2e-4)
            np.testing.assert_allclose(np.asarray(live.u), np.asarray(stored.u), atol=1e-4)
            assert sweep[delta]["p"] == sj.verify(live, got["samples"], seed=0).probability
        assert sweep[0.1]["ci"][1] < 0.1 and sweep[0.02]["ci"][0] > 0.02
        ref = exact_coverage(clopper_pearson_reference, 100, np.array([0.1]))[0]
        assert got["coverage"] == pytest.approx(ref, abs=1e-9)
    elif stem == "04_own_system":
        plan = sj.load_plan(probe_dir / "04.json")
        check_plan_by_hand(plan)  # the planned block-wall plan, re-derived constraint by constraint
        assert got["violations"] == sj.verify(plan, got["samples"], seed=0).violations
        assert got["replay_dev"] < 1e-6  # contact="lcp" follows its plan
    elif stem == "07_feedback_policies":
        # after the fact: the stored plan with its TV-LQR gains, verified here; planned: the
        # notebook's policy is its own fixed point (its gains are those of its modes)
        stored = sj.load_plan(plans / "cartpole_softwalls_miqpcc_lcp_d0.02.json")
        policy = sj.with_gains(stored, sj.lqr_gains(stored.system, stored.task, stored))
        after = sj.verify(policy, got["samples"], seed=0)
        assert got["after"] == after.violations
        np.testing.assert_array_equal(got["after_saturation"], after.saturation)
        assert got["open"] == sj.verify(stored, got["samples"], seed=0).violations
        assert got["after"] < got["open"]
        planned = sj.load_plan(probe_dir / "07.json")
        np.testing.assert_allclose(
            planned.K, sj.lqr_gains(planned.system, planned.task, planned), rtol=1e-12
        )
        assert got["planned"] == sj.verify(planned, got["samples"], seed=0).violations
    elif stem == "06_why_the_numbers_differ":
        # the live lcp-form cartpole re-plan at the stored plan's settings is the stored plan,
        # and the contact-margin numbers are verify's on the stored paper-form plan
        stored = sj.load_plan(plans / "cartpole_softwalls_miqpcc_lcp_d0.1.json")
        live = sj.load_plan(probe_dir / "06.json")
        assert live.objective == pytest.approx(stored.objective, rel=2e-4)
        assert got["live_p"] == sj.verify(live, got["samples"], seed=0).probability
        paper = sj.load_plan(plans / "cartpole_softwalls_miqpcc_d0.1.json")
        for m, p in zip(got["margins"], got["margin_p"], strict=True):
            assert p == sj.verify(paper, got["samples"], contact_model=f"margin:{m:g}").probability
        assert got["margin_p"][0] == 1.0 and got["margin_p"][-1] < 0.2  # exact: 1; 1.5 mm: ~0.07
        assert all(d["status"] in ("optimal", "time_limit") for d in got["dual"])
        # the dt sweep's model: the registered model's continuous-time matrices, explicit
        # Euler at the new dt (A = I + dt A_c, B = dt B_c; the contact rows unchanged)
        dt, paper_dt = got["dt"], 0.033
        ref = sj.systems.get("cartpole_softwalls", 0.1)[0].nominal.as_dict()
        live = sj.load_plan(probe_dir / "06_dt.json")
        mats = live.system.nominal.as_dict()
        eye = np.eye(4)
        np.testing.assert_allclose(mats["A"], eye + dt * (ref["A"] - eye) / paper_dt, atol=1e-12)
        for f in ("B", "C", "g"):
            np.testing.assert_allclose(mats[f], dt * ref[f] / paper_dt, atol=1e-12)
        for f in ("D", "E", "F", "h"):
            np.testing.assert_array_equal(mats[f], ref[f])
        assert live.task.dt == dt != paper_dt
        assert got["dt_p"] == sj.verify(live, got["samples"], seed=0).probability
        # both arms still: the quasi-static box moves one step on its initial velocity and
        # stops; the box with inertia slides on, slowed by Coulomb friction mu g (mass 1),
        # until it reaches the left arm at x1 = 0 (a numpy recursion of the sliding box)
        quasi, inert = (np.asarray(v) for v in got["coast"].values())
        np.testing.assert_allclose(quasi[1:, 0], 0.1 - 1.1 * paper_dt, atol=1e-12)
        x, v = 0.1, -1.1
        for k in range(4):
            assert inert[k, 0] == pytest.approx(x, abs=1e-12), k
            x, v = x + paper_dt * v, v + paper_dt * 0.1 * 9.81
        assert quasi[:, 0].min() > 0.06 and inert[:, 0].min() < -0.1  # it runs into the arm
    elif stem == "05_certified_planning":
        # the certified plan: its certificate re-checks on its own samples, passes below
        # Delta, and its exact Gaussian P (the notebook's integration) uses the budget
        from sdlcs_jax._certify import recheck

        plan = sj.load_plan(probe_dir / "05.json")
        assert recheck(plan)[0] and plan.certificate.certified
        assert plan.certificate.interval[1] <= got["delta"] == plan.task.delta
        assert 0.5 * got["delta"] <= got["p_certified"] <= got["delta"]
        assert plan.objective < got["uniform_objective"]
    else:
        raise AssertionError(f"no numbers checked for {stem}")


def test_notebooks_exist():
    names = [p.name for p in NOTEBOOKS]
    for expected in (
        "01_quickstart.ipynb",
        "02_paper_reproduction.ipynb",
        "03_statistics.ipynb",
        "04_own_system.ipynb",
        "05_certified_planning.ipynb",
    ):
        assert expected in names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    raw = json.loads(path.read_text(encoding="utf-8"))
    nb = nbformat.from_dict(raw)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name}: cell {i} has outputs (strip them)"
        assert cell.execution_count is None, f"{path.name}: cell {i} has an execution count"
        assert "execution" not in cell.metadata, f"{path.name}: cell {i} has timing metadata"


@pytest.fixture(scope="session")
def notebook_env(tmp_path_factory):
    """(JUPYTER_PATH holding a kernel spec for this interpreter, the kernel's environment)."""
    root = tmp_path_factory.mktemp("jupyter")
    spec_dir = root / "kernels" / KERNEL
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "sdlcs_jax notebook test",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    env = dict(os.environ)
    env.update(
        SDLCS_NOTEBOOK_SMALL="1",
        MPLBACKEND="Agg",
        JAX_PLATFORMS="cpu",
        JAX_NUMPY_RANK_PROMOTION="raise",  # strict JAX, as in the other tests
        JUPYTER_PLATFORM_DIRS="1",
        JAX_COMPILATION_CACHE_DIR=str(root / "jax_cache"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        SDLCS_PROBE_DIR=str(root),
    )
    return str(root), env


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, notebook_env, monkeypatch, record_property):
    """Catches: a cell error, an unlabelled figure, and a notebook whose numbers are not the
    library's: 03's sweep planned at 7 N instead of the stored plans' 6 N, 01 or 02 verifying
    with another seed, 04's contact="lcp" plans made in the paper's form."""
    jupyter_path, env = notebook_env
    # Read when nbclient's kernel manager looks the kernel spec up (it goes first in the path).
    monkeypatch.setenv("JUPYTER_PATH", jupyter_path)
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    nb = nbformat.read(path, as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(FIRST_CELL))
    nb.cells.append(nbformat.v4.new_code_cell(LAST_CELL))
    nb.cells.append(nbformat.v4.new_code_cell(probe_cell(path.stem)))
    client = nbclient.NotebookClient(
        nb,
        timeout=TIMEOUT_S,
        kernel_name=KERNEL,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    start = time.perf_counter()
    client.execute(env=env)  # raises CellExecutionError on the first failing cell
    seconds = time.perf_counter() - start
    record_property("seconds", round(seconds, 1))
    print(f"{path.name}: {seconds:.1f} s (small mode)")
    errors = [
        output
        for cell in nb.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "error"
    ]
    assert not errors, errors

    def printed(cell, marker):
        lines = [
            line
            for output in cell.outputs
            if output.output_type == "stream"
            for line in output.text.splitlines()
            if line.startswith(marker)
        ]
        assert len(lines) == 1, cell.outputs
        return json.loads(lines[0][len(marker) :])

    check = printed(nb.cells[-2], MARKER)
    assert check["axes"] > 0, f"{path.name}: no figure was checked"
    assert not check["problems"], f"{path.name}:\n" + "\n".join(check["problems"])
    check_numbers(path.stem, printed(nb.cells[-1], PROBE), Path(env["SDLCS_PROBE_DIR"]))


# The check itself, on figures built to pass and to fail it (in this process, no kernel).


def test_figure_check_passes_labelled_figures():
    fig = Figure()
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot([0, 1], [0, 1], label="a")
    ax1.plot([0, 1], [1, 0], label="b")
    ax1.plot([0, 1], [1, 1], label="_hidden")  # not a labelled artist
    ax1.set(xlabel="time t [s]", ylabel="position [m]")
    ax1.legend()
    im = ax2.imshow(np.ones((2, 2)))
    ax2.set(xlabel="column", ylabel="row")
    fig.colorbar(im, ax=ax2)  # a colorbar axes: exempt
    twin = ax1.twinx()  # x label from ax1; the legend on ax1 may list the twin's artists
    twin.plot([0, 1], [2, 3], label="c")
    twin.plot([0, 1], [3, 2], label="d")
    twin.set_ylabel("force [N]")
    ax1.legend(handles=ax1.lines[:2] + twin.lines)
    fig.add_subplot(3, 3, 9).set_title("no data: not checked")
    assert figure_problems([fig]) == (3, [])


def test_figure_check_finds_each_problem():
    fig = Figure()
    fig.suptitle("bad")
    axes = fig.subplots(1, 4)
    for ax in axes:
        ax.set_title(f"panel {id(ax)}")
    axes[0].bar(["a", "b"], [1, 2])
    axes[0].set_ylabel("count")
    axes[1].plot([0, 1], [0, 1])
    axes[1].set_xlabel("t [s]")
    for ax in axes[2:]:
        ax.plot([0, 1], [0, 1], label="one")
        ax.plot([0, 1], [1, 0], label="two")
        ax.set(xlabel="t [s]", ylabel="x [m]")
    axes[3].legend(handles=axes[3].lines[:1])  # a legend that leaves "two" out
    twin = axes[1].twinx()  # a twin adds no y label to its host
    twin.set_ylabel("other [N]")
    twin.plot([0, 1], [1, 1])
    checked, problems = figure_problems([fig])
    assert checked == 5
    assert len(problems) == 4, problems
    expected = [
        (0, "no x label"),
        (1, "no y label"),
        (2, "2 labelled artists, not in a legend: one, two"),
        (3, "not in a legend: two"),
    ]
    for problem, (k, text) in zip(problems, expected, strict=True):
        assert problem.startswith(f"figure ? ('bad'), axes {k} ('panel {id(axes[k])}')")
        assert text in problem
