"""The report of a checks file (`sdlcs check --report DIR`): what its table says against the
JSON results of the same run, that its links and figure resolve (parser and browser), and
that a missing figure is found by both."""

import json
import shutil
from pathlib import Path

import pytest
from report_reader import broken_references, browser_harness, drawn_fraction, parse_page, screenshot

import sdlcs_jax as sj
from sdlcs_jax._cli import main
from sdlcs_jax._report._html import fmt_ci

PLANS = Path(__file__).resolve().parents[1] / "verify" / "plans"
BOX = "sliding_box_miqpcc_lcp_d0.1.json"  # P = 0: PASS at the first look
CHECKS = f"""\
[[check]]
plan = "plans/{BOX}"
expect = "PASS"
max_samples = 4000

[[check]]
plan = "plans/{BOX}"
expect = "FAIL"
max_samples = 4000
note = "a wrong expectation"

[[check]]
plan = "plans/{BOX}"
delta = 1e-5
max_samples = 2000
expect = "PASS"
note = "no violation in 2000 samples cannot show P <= 1e-5: the budget runs out"
"""
# the rows, MISMATCH first, then UNDECIDED, then as expected; (entry, verdict, status)
EXPECTED = [
    ("1", "PASS", "MISMATCH"),
    ("2", "INCONCLUSIVE", "UNDECIDED"),
    ("0", "PASS", "as expected"),
]


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    root = tmp_path_factory.mktemp("checks")
    (root / "plans").mkdir()
    for name in (BOX,):
        shutil.copy(PLANS / name, root / "plans" / name)
    (root / "checks.toml").write_text(CHECKS)
    argv = ["check", str(root / "checks.toml"), "--quiet", "--json", str(root / "r.json")]
    assert main([*argv, "--report", str(root / "report")]) == 1  # a contradiction
    return root


def test_rows_say_what_the_json_results_say(checked):
    """Catches: rows in the file's order (a MISMATCH hidden below), an interval, sample count
    or look count that is not the test's own at its stopping time, a status mislabelled."""
    results = json.loads((checked / "r.json").read_text())["results"]
    rows = parse_page(checked / "report" / "index.html").rows
    assert [(r[0][0], r[9][0], r[11][0]) for r in rows] == EXPECTED
    for row in rows:
        res = results[int(row[0][0])]
        assert row[6][0] == f"{res['samples']:,}" and row[7][0] == str(res["looks"])
        assert row[8][0] == fmt_ci(res["ci"]) and row[10][0] == res["expect"]
        assert row[1][0].endswith(Path(res["plan"]).name)
    assert results[2]["verdict"] == "INCONCLUSIVE" and results[2]["samples"] == 2000


def test_links_and_the_figure_resolve_and_a_missing_one_is_found(checked, tmp_path):
    report = checked / "report"
    assert broken_references(report) == []
    assert parse_page(report / "index.html").srcs == ["intervals.png"]
    broken = tmp_path / "broken"
    shutil.copytree(report, broken)
    (broken / "intervals.png").unlink()
    assert broken_references(broken) == [
        f"{broken / 'index.html'}: intervals.png: no such file in the report"
    ]


def test_library_function_refuses_no_outcomes(tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        sj.write_check_report(tmp_path / "r", [])
    assert not (tmp_path / "r").exists()


def test_browser_renders_the_check_report_and_misses_a_figure(checked, tmp_path):
    """Catches: a page the browser shows blank, a figure it cannot decode (or that is absent:
    the same harness on a copy without the figure reports it)."""
    report = checked / "report"
    shot = screenshot(report / "index.html", tmp_path / "shot.png", "1280,1000")
    assert drawn_fraction(shot) > 0.05

    def images(root: Path) -> list:
        found = browser_harness(root / "index.html", tmp_path / f"harness-{root.name}.html")
        assert found["errors"] == [] and len(found["pages"]) == 1
        return [width for _, width in found["images"]]

    widths = images(report)  # one browser run (it was run twice for the two asserts)
    assert len(widths) == 1 and widths[0] > 600
    broken = tmp_path / "broken"
    shutil.copytree(report, broken)
    (broken / "intervals.png").unlink()
    assert images(broken) == [0]
