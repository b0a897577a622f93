"""What every `sdlcs` command shares: exit statuses, usage errors, argument types, plan
loading, writing and the table printer."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from .._limits import MAX_SAMPLES, MAX_SEED  # one definition for CLI and files

#: Exit statuses (see DESCRIPTION).
EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_UNDECIDED = 0, 1, 2, 3


#: An unexpected exception (a bug or an environment failure): never a verdict's status.
EXIT_CRASH = 4
#: stdout closed before the command wrote all of it (`sdlcs systems | head -1`): the status of
#: a process killed by SIGPIPE, 128 + 13, as a shell reports it; no message
EXIT_PIPE = 141
#: Stopped by Ctrl-C (SIGINT): 128 + 2, as a shell reports a process killed by SIGINT; never 0
#: nor a verdict's status. `sdlcs plan` writes the interrupted plan where the solver had one
#: (its status says "interrupted"); every other command says "interrupted" on stderr.
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad input: reported on stderr, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, like every other error of `sdlcs`."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


# --- option types: a bad value is a one-line usage error naming the option, exit status 2 ---


def number_arg(what: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if math.isnan(value) or not ok(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    return parse


def integer_arg(what: str, lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"expected {what} at most {hi}, got {text}")
        return value

    return parse


positive_arg = number_arg("a positive number", lambda v: 0 < v < math.inf)
seconds_arg = number_arg("a positive number of seconds", lambda v: 0 < v < math.inf)
nonneg_arg = number_arg("a non-negative number", lambda v: 0 <= v < math.inf)


def time_limit_arg(text: str) -> float | None:
    """Seconds, or "none" for no limit (sdlcs plan)."""
    if text.strip().lower() == "none":
        return None
    return number_arg("a positive number of seconds or 'none'", lambda v: 0 < v < math.inf)(text)


delta_arg = number_arg("a probability in (0, 0.5]", lambda v: 0 < v <= 0.5)
unit_arg = number_arg("a number in (0, 1)", lambda v: 0 < v < 1)
gap_arg = number_arg("a relative gap in [0, 1)", lambda v: 0 <= v < 1)
# CCC's bounds -sigma Phi^-1(Dz) <= y <= sigma Phi^-1(Dz) are empty below Dz = 0.5
delta_z_arg = number_arg("a number in [0.5, 1)", lambda v: 0.5 <= v < 1)
samples_arg = integer_arg("a positive integer", 1, MAX_SAMPLES)
seed_arg = integer_arg("a non-negative integer", 0, MAX_SEED)


def contact_model_arg(text: str):
    from ..contact import parse

    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("contact_model: ")) from None


CONTACT_MODEL_HELP = (
    "how the simulated system resolves contact: exact (default: the exact LCP, the paper's "
    "model and the verdict CI checks), margin:M (contact acts within M of the surface; "
    "margin:M1,M2,... one per channel) or regularised:CFM (constraint-force mixing, F + CFM "
    "I), as physics engines do; a sensitivity study, not the planner's --contact form"
)


def horizon_arg(text: str) -> int:
    from .._task import MAX_HORIZON

    return integer_arg("a positive integer", 1, MAX_HORIZON)(text)


def progress_arg(args) -> bool | None:
    return False if getattr(args, "quiet", False) else None


def collect_plans(paths: list[str]) -> list[Path]:
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.rglob("*.json"))
            if not found:
                raise UsageError(f"{p}: no *.json plan files in this directory")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise UsageError(f"{p}: no such file or directory")
    return files


def load_all(files: list[Path]):
    from .._errors import PlanFileError
    from .._plan_io import load_plan

    plans = []
    for f in files:
        try:
            plans.append(load_plan(f))
        except PlanFileError as exc:
            raise UsageError(str(exc)) from None
    return plans


def write_or_fail(write, *args) -> None:
    try:
        write(*args)
    except OSError as exc:
        # name the file asked for, not the atomic writer's temporary one
        target = next((a for a in args if isinstance(a, (str, os.PathLike))), None)
        what = exc.strerror or str(exc)
        raise UsageError(
            f"cannot write: {what}" if target is None else f"{target}: cannot write: {what}"
        ) from None


def output_ready(path: str | os.PathLike | None, option: str) -> None:
    """Refuse, before any work, an output file that cannot be written: a directory, or a path
    under a file (the late write would fail after the whole run)."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {p}: expected a file to write, got a directory")
    above = next((a for a in p.parents if a.exists()), Path("."))
    if not above.is_dir():
        raise UsageError(f"{option} {p}: cannot write under {above}: not a directory")


def fmt_p(p: float) -> str:
    return f"{p:.4f}" if p >= 1e-3 or p == 0 else f"{p:.2e}"


def table(rows: list[list[str]], header: list[str]) -> str:
    """The rows under their header, in aligned columns (rich), plain text at any width."""
    import io

    from rich.box import Box
    from rich.console import Console
    from rich.table import Table

    rule = Box("    \n    \n -- \n    \n    \n    \n    \n    \n", ascii=True)
    table = Table(box=rule, show_edge=False, pad_edge=False, padding=(0, 1, 0, 0), header_style="")
    for name in header:
        table.add_column(name, no_wrap=True)
    for row in rows:
        table.add_row(*(str(c) for c in row))
    out = io.StringIO()  # no terminal: no colour, no wrapping, the same text in a pipe
    Console(file=out, width=10_000, color_system=None, emoji=False, markup=False).print(table)
    return "\n".join(line.rstrip() for line in out.getvalue().splitlines())


# --- commands ------------------------------------------------------------------------------
