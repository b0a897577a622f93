"""Progress bars of the verifier on stderr, drawn by rich; off unless stderr is a terminal."""

from __future__ import annotations

import sys
import time
from typing import Any


class Progress:
    """A progress bar of `total` samples, labelled `label`.

    `enabled`: True draws it, False never, None (the default of `verify` and `check`) only
    when stderr is a terminal, so that logs, pipes and notebooks get no control characters.
    Nothing is written to stdout.
    """

    def __init__(self, total: int, label: str, enabled: bool | None):
        self.enabled = sys.stderr.isatty() if enabled is None else bool(enabled)
        self.total, self.start = total, time.perf_counter()
        self._bar: Any = None
        if not self.enabled:
            return
        from rich.console import Console
        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as Bar

        # redirect_*: False, the bar leaves sys.stdout and sys.stderr alone (callers print)
        self._bar = Bar(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[count]}"),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            console=Console(file=sys.stderr, force_terminal=True),
            redirect_stdout=False,
            redirect_stderr=False,
        )
        self._task = self._bar.add_task(label, total=max(total, 1), count=f"0/{total:,}", rate="")
        self._bar.start()

    def update(self, done: int) -> None:
        """`done` samples of `total` are counted."""
        if self._bar is None:
            return
        rate = done / max(time.perf_counter() - self.start, 1e-9)
        self._bar.update(
            self._task,
            completed=min(done, self.total),
            count=f"{done:,}/{self.total:,}",
            rate=f"{rate / 1e3:,.0f} k/s",
        )

    def close(self) -> None:
        """Draw the bar a last time and leave it on its line."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
