"""Progress bars (rich) on stderr only when it is a terminal, and the CLI's tables (rich).

The terminal is a real pseudo-terminal (pty), not a patched `isatty`: rich decides on the
file it writes to, and the test would not see a bar that rich drew elsewhere.
"""

import os
import re
import shutil
import sys
import threading
from pathlib import Path

import pytest

from sdlcs_jax import load_plan, verify
from sdlcs_jax._cli import _table, main

PLAN = Path(__file__).resolve().parents[1] / "verify" / "plans" / "sliding_box_miqpcc_lcp_d0.1.json"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def _on_a_pty(monkeypatch, run):
    """Run `run()` with sys.stderr on a pseudo-terminal; return what the terminal got."""
    master, slave = os.openpty()
    chunks: list[bytes] = []

    def drain():  # read as it is written: a full pty buffer would block the writer
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the slave side is closed
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    tty = os.fdopen(slave, "w", encoding="utf-8", closefd=True)
    assert tty.isatty()
    monkeypatch.setattr(sys, "stderr", tty)
    try:
        result = run()
    finally:
        tty.flush()
        monkeypatch.undo()
        tty.close()
        reader.join(timeout=10)
        os.close(master)
    return result, ANSI.sub("", b"".join(chunks).decode("utf-8", "replace"))


def test_progress_on_a_terminal_by_default(monkeypatch, capsys):
    """Catches: the default (progress=None) not drawing on a terminal, a bar on stdout, a bar
    that never reaches the sample count."""
    plan = load_plan(PLAN)
    report, seen = _on_a_pty(monkeypatch, lambda: verify(plan, 3000, 0, chunk_size=1024))
    assert "verify sliding_box" in seen and "3,000/3,000" in seen
    assert report.samples == 3000
    assert capsys.readouterr().out == ""


def test_no_progress_when_stderr_is_not_a_terminal(tmp_path, capsys):
    """Under pytest stderr is a pipe: the CLI without --quiet writes nothing to stderr.

    Catches: a bar drawn whatever the stream (control characters in logs and CI output)."""
    shutil.copy(PLAN, tmp_path / "p.json")
    assert main(["verify", str(tmp_path / "p.json"), "--samples", "2000"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "PASS" in out


@pytest.mark.parametrize("rows", [[["a", "0.5", "x"], ["bbbbbbbbbb", "0.02", "MISMATCH"]], []])
def test_table_aligns_columns_under_the_header(rows):
    """Catches: columns that drift (a cell wider than its header), wrapping at 80 columns,
    trailing spaces, colour codes in a pipe."""
    header = ["plan", "delta" * 20, "verdict"]
    lines = _table(rows, header).splitlines()
    assert len(lines) == 2 + len(rows)
    starts = [lines[0].index(h) for h in header]
    assert starts[0] == 0 and set(lines[1]) == {"-"} and len(lines[1]) >= len(lines[0])
    for row, line in zip(rows, lines[2:], strict=True):
        assert [line.index(c, s) for c, s in zip(row, starts, strict=True)] == starts
    for line in lines:
        assert line == line.rstrip() and "\x1b" not in line and "  " in lines[0]
