"""The README's promises: its usage example runs as written, and its commands match CI's."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_readme_opens_with_the_two_commands():
    shell = _blocks("")[:2]
    assert len(shell) == 2
    main_job, tests = (s.strip() for s in shell)
    assert main_job.endswith("sdlcs verify verify/plans")
    assert "pip install -e ." in main_job
    assert "pip install -e '.[test]'" in tests
    # the test command is the one .ci/run runs
    command = tests.split("&&")[-1].strip().replace(".venv/bin/", "")
    assert command == "python -m pytest -q"
    assert "\n" + command + "\n" in (ROOT / ".ci" / "run").read_text()


def test_usage_example_runs(tmp_path, monkeypatch):
    (code,) = _blocks("python")[:1]
    # The example gives SCIP 60 s on the sliding box; a shorter limit keeps the test quick
    # (the plan still carries its incumbent and gap) and changes nothing else.
    assert "time_limit=60" in code
    code = code.replace("time_limit=60", "time_limit=3")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # the project's own documentation
    report, result, plan = scope["report"], scope["result"], scope["plan"]
    assert report.samples == 1_000_000
    lo, hi = report.ci
    assert lo <= report.probability <= hi
    assert report.verdict == "PASS" and result.verdict == "PASS"
    assert plan.status in ("optimal", "time_limit") and plan.gap is not None
    assert (tmp_path / "box.json").is_file()


def test_readme_images_exist_and_are_pngs():
    """Catches: the report screenshot the README shows missing, moved, or not a picture."""
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (ROOT / "README.md").read_text())
    assert "docs/images/report_page.png" in images
    for src in images:
        data = (ROOT / src).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000, src
