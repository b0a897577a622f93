"""The HTML report: what the index and the pages say, that every link and image resolves (by
a parser and in a real browser), and that bad input writes nothing.

The browser test needs Chromium (`.ci/run` installs the Debian package). Without it the test
fails when CI=true and is skipped otherwise.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from report_reader import (
    Page,
    broken_references,
    browser_harness,
    drawn_fraction,
    is_picture,
    parse_page,
    run_chromium,
    screenshot,
)

import sdlcs_jax as sj
from sdlcs_jax._cli import main
from sdlcs_jax._report._figures import PAGE_FIGURES
from sdlcs_jax._report._html import fmt_ci, fmt_p
from sdlcs_jax._report._write import MARKER, page_names

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"
# given PASS first: the index must still list the FAIL first
PASSING = PLANS / "cartpole_softwalls_miqpcc_lcp_d0.1.json"
FAILING = PLANS / "cartpole_softwalls_miqpcc_d0.1.json"
UNPROMISED = PLANS / "cartpole_softwalls_nominal.json"
SAMPLES, SEED = 2000, 3


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report"
    args = [str(PASSING), str(FAILING), "-o", str(out), "--samples", str(SAMPLES)]
    assert main(["report", *args, "--seed", str(SEED), "--quiet"]) == 0
    return out


# --- reading the report back: an HTML parser, no regular expressions --------------------------


# --- what the report says -------------------------------------------------------------------


def _index_rows(report_dir: Path) -> list[list[tuple[str, str | None]]]:
    return parse_page(report_dir / "index.html").rows


def test_index_lists_exactly_the_plans_fails_first(report_dir):
    rows = _index_rows(report_dir)
    names = [r[0][0] for r in rows]
    verdicts = [r[7][0] for r in rows]
    assert names == [FAILING.stem, PASSING.stem]  # given PASS first
    assert verdicts == ["FAIL", "PASS"]
    forms = {FAILING.stem: "paper", PASSING.stem: "lcp"}
    for row in rows:
        assert [c[0] for c in row[1:4]] == ["cartpole_softwalls", "miqpcc", forms[row[0][0]]]


def test_index_numbers_equal_verify_for_the_same_seed(report_dir):
    by_name = {r[0][0]: r for r in _index_rows(report_dir)}
    for path in (PASSING, FAILING):
        expected = sj.verify(sj.load_plan(path), SAMPLES, SEED)  # no trajectories kept
        row = by_name[path.stem]
        p_text, p_sort = row[5]
        assert float(p_sort) == expected.probability and p_text == fmt_p(expected.probability)
        assert row[6][0] == fmt_ci(expected.ci)
        assert row[7][0] == expected.verdict
        assert float(row[4][1]) == expected.planned_delta
        assert row[8][0] == f"{expected.lcp_failures:,}"


def test_each_plan_page_and_its_figures_exist(report_dir):
    index = parse_page(report_dir / "index.html")
    pages = [h for h in index.hrefs if h.startswith("plans/")]
    assert sorted(pages) == sorted(f"plans/{p.stem}.html" for p in (PASSING, FAILING))
    assert index.srcs == ["obtained_vs_planned.png"]
    for href in pages:
        page = parse_page(report_dir / href)
        assert page.hrefs == ["../index.html"]
        expected = [f"{Path(href).stem}/{f.name}.png" for f in PAGE_FIGURES]
        assert page.srcs == expected
        for src in page.srcs:
            assert is_picture(report_dir / "plans" / src), src
    assert (report_dir / MARKER).is_file()


def test_plan_page_shows_the_provenance(report_dir):
    plan = sj.load_plan(FAILING)
    text = (report_dir / "plans" / f"{FAILING.stem}.html").read_text()
    for fact in (plan.solver, plan.status, f"{plan.gap:.3g}", f"{plan.solve_time:.2f} s"):
        assert fact in text
    assert str(FAILING) in text and f"{SAMPLES:,}" in text
    assert "unit not stated" in text  # the systems define no units, and the page says so
    # the terminal-set count of the same pass, in its own row (test_records tells it apart
    # from `violations` on a plan where the two differ; the cartpole's never do)
    rep = sj.verify(plan, SAMPLES, SEED, progress=False)
    row = (
        f"terminal set violated or an LCP failed</th><td>{fmt_p(rep.terminal_violations / SAMPLES)}"
    )
    assert f"{row} ({rep.terminal_violations:,} of {SAMPLES:,})" in text


def test_every_link_and_image_resolves(report_dir):
    assert broken_references(report_dir) == []


def test_a_missing_figure_is_found(report_dir, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(report_dir, broken)
    gone = broken / "plans" / FAILING.stem / "fans.png"
    gone.unlink()
    (broken / "plans" / PASSING.stem / "modes.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    problems = broken_references(broken)
    assert len(problems) == 2, problems
    assert "fans.png: no such file" in problems[0] + problems[1]


def test_no_delta_plans_are_listed_and_left_out_of_the_plot(tmp_path):
    out = tmp_path / "r"
    args = ["report", str(UNPROMISED), str(PASSING), "-o", str(out), "--samples", str(SAMPLES)]
    assert main([*args, "--quiet"]) == 0
    rows = _index_rows(out)
    assert [r[7][0] for r in rows] == ["PASS", "NO_DELTA"]
    assert rows[1][4][0] == "-"
    text = (out / "index.html").read_text()
    assert "Not in the plot: the 1 plan(s) whose method promises no Delta" in text
    assert UNPROMISED.stem in text.split("Not in the plot")[1]


# --- the browser ------------------------------------------------------------------------------


def test_browser_renders_the_report(report_dir, tmp_path):
    # not blank: text, the table and the plot cover more than a few percent of the window
    index = screenshot(report_dir / "index.html", tmp_path / "index.png", "1280,1200")
    assert index.shape[:2] == (1200, 1280) and drawn_fraction(index) > 0.05
    page = report_dir / "plans" / f"{FAILING.stem}.html"
    assert drawn_fraction(screenshot(page, tmp_path / "page.png", "1280,2400")) > 0.05

    found = browser_harness(report_dir / "index.html", tmp_path / "harness.html")
    assert found["errors"] == []
    assert len(found["pages"]) == 3  # the index and the two plans it links to
    assert len(found["images"]) == 1 + 2 * len(PAGE_FIGURES)
    assert all(width > 0 for _, width in found["images"]), found["images"]


def test_browser_sorts_the_index_by_a_clicked_column(report_dir, tmp_path):
    # a copy of the index that clicks the P(violation) header once it has loaded
    clicked = tmp_path / "clicked.html"
    text = (report_dir / "index.html").read_text()
    click = '<script>document.querySelectorAll("#plans th")[5].click();</script>'
    clicked.write_text(text.replace("</body>", click + "</body>"))
    dom = run_chromium("--dump-dom", clicked.as_uri())
    page = Page()
    page.feed(dom)
    assert [r[0][0] for r in page.rows] == [PASSING.stem, FAILING.stem]  # P ascending


# --- the command line and bad input -----------------------------------------------------------


def test_report_prints_one_line_unless_quiet(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["report", str(PASSING), "-o", str(out), "--samples", str(SAMPLES)]) == 0
    assert capsys.readouterr().out == f"{out / 'index.html'}: 1 plan(s): 1 PASS\n"


def test_verify_writes_the_report_too(tmp_path, capsys):
    out = tmp_path / "r"
    status = main(["verify", str(FAILING), "--samples", "500", "--quiet", "--report", str(out)])
    assert status == 1  # the plan FAILs: verify's exit status is unchanged
    assert f"HTML report: {out / 'index.html'}" in capsys.readouterr().out
    assert [r[0][0] for r in _index_rows(out)] == [FAILING.stem]
    assert broken_references(out) == []


def test_malformed_plan_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    data = json.loads(PASSING.read_text())
    data["task"]["horizon"] = -3
    bad.write_text(json.dumps(data))
    out = tmp_path / "r"
    assert main(["report", str(PASSING), str(bad), "-o", str(out), "--samples", "100"]) == 2
    out_text, err = capsys.readouterr()
    assert "bad.json: task.horizon: expected a positive integer, got -3" in err
    assert out_text == "" and sorted(tmp_path.iterdir()) == [bad]


def test_a_report_under_a_file_is_refused_before_any_work(tmp_path, capsys):
    """Catches: `--report FILE/sub` found only when the report is written, after every plan
    was verified (what there was: "cannot write the report: File exists")."""
    (tmp_path / "a_file").write_text("")
    target = tmp_path / "a_file" / "sub"
    assert main(["verify", str(PASSING), "--samples", "100", "--report", str(target)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"{target}: cannot be made under {tmp_path / 'a_file'}" in err


def test_other_content_is_never_replaced_an_earlier_report_is(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["report", str(PASSING), "-o", str(out), "--samples", "100"]) == 2
    assert "is not an sdlcs report" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]

    (out / "notes.txt").unlink()
    assert main(["report", str(FAILING), "-o", str(out), "--samples", "100", "--quiet"]) == 0
    (out / "plans" / "stale.html").write_text("from an earlier report")
    assert main(["report", str(PASSING), "-o", str(out), "--samples", "100", "--quiet"]) == 0
    assert not (out / "plans" / "stale.html").exists()  # replaced whole
    assert [r[0][0] for r in _index_rows(out)] == [PASSING.stem]
    assert [p.name for p in tmp_path.iterdir()] == ["r"]  # no temporary folder left


def test_missing_matplotlib_is_a_usage_error_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import fails
    out = tmp_path / "r"
    assert main(["report", str(PASSING), "-o", str(out), "--samples", "100"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'sdlcs_jax[report]'" in err
    assert err.startswith("sdlcs report: error: ") and err.count("\n") == 1
    assert not out.exists()


def test_a_bad_entry_midway_writes_nothing(tmp_path):
    plan = sj.load_plan(PASSING)
    good = sj.ReportEntry("good", plan, sj.verify(plan, 100, 0, **sj.report_sampling(100)))
    bare = sj.ReportEntry("bare", plan, sj.verify(plan, 100, 0))  # no trajectories kept

    def entries():  # a generator, as `sdlcs report` passes: the good page is drawn first
        yield good
        yield bare

    with pytest.raises(ValueError, match=r"bare: .*report_sampling\(samples\)"):
        sj.write_report(tmp_path / "r", entries())
    assert list(tmp_path.iterdir()) == []  # no report, no temporary folder
    with pytest.raises(ValueError, match="at least one entry"):
        sj.write_report(tmp_path / "r", [])
    assert list(tmp_path.iterdir()) == []


def test_page_names_are_file_safe_and_distinct():
    assert page_names(["a b", "a_b", "A_B", "../x", ""]) == ["a_b", "a_b-2", "A_B-3", "x", "plan"]


def test_importing_the_library_does_not_import_matplotlib():
    code = "import sys, sdlcs_jax; print('matplotlib' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_a_reused_figure_draws_exactly_what_a_fresh_one_does():
    """The report draws a page's figures on the previous page's figures of the same kind and
    layout (`Canvases`): the pixels must equal a fresh figure's, so nothing of the earlier plan
    (an artist, a legend, its axis limits) may survive. The two plans share every layout and
    differ in their data, bounds and limits; the first plan's inputs are zero, so its input
    axes are given limits (`_min_span`), which must not stay for the second plan."""
    import io

    from sdlcs_jax._plan import plan_from_inputs
    from sdlcs_jax._report import _data, _figures

    views = []
    for path in (FAILING, PASSING):
        plan = sj.load_plan(path)
        report = sj.verify(plan, 1024, SEED, progress=False, **sj.report_sampling(1024))
        views.append(_data.plan_view(path.stem, plan, report, str(path)))
    failing = views[0]
    still = plan_from_inputs(failing.plan.system, failing.plan.task, np.zeros_like(failing.plan.u))
    views[0] = _data.plan_view("still", still, failing.report)

    def pixels(fig):
        buf = io.BytesIO()
        _figures.save(fig, buf)
        buf.seek(0)
        return matplotlib.image.imread(buf, format="png")

    canvases = _figures.Canvases()
    for spec in PAGE_FIGURES:
        first = pixels(spec.draw(views[0], canvases))
        reused = spec.draw(views[1], canvases)
        assert reused is spec.draw(views[1], canvases), spec.name  # the same figure again
        again, fresh = pixels(reused), pixels(spec.draw(views[1]))
        assert again.shape == fresh.shape, spec.name
        assert np.array_equal(again, fresh), spec.name
        assert not np.array_equal(first, fresh), spec.name  # the plans differ on every figure
