"""`sdlcs`: plan, verify, check and compare from the command line (thin over the public API).

One module per command family; `_common` holds what they share, `_arguments` the parser.
"""

from __future__ import annotations

import os
import sys

from ._arguments import parser as _parser  # (also the tests' route to --help)
from ._check_cmd import cmd_check, cmd_compare
from ._common import (
    EXIT_CRASH,
    EXIT_FAIL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_PIPE,
    EXIT_UNDECIDED,
    EXIT_USAGE,
    UsageError,
)
from ._common import table as _table  # noqa: F401  (the tests import it from here)
from ._plan_cmd import cmd_paper_plans, cmd_plan, cmd_systems
from ._verify_cmd import cmd_report, cmd_verify

__all__ = [
    "EXIT_CRASH",
    "EXIT_FAIL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_PIPE",
    "EXIT_UNDECIDED",
    "EXIT_USAGE",
    "UsageError",
    "main",
]


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (141 where stdout closed early, see `EXIT_PIPE`)."""
    try:
        status = _main(argv)
        sys.stdout.flush()  # here, not in the interpreter's final flush, which cannot be caught
        return status
    except BrokenPipeError:  # stdout closed early (`sdlcs systems | head -1`): no message
        # (from _main only where stdout is the broken stream: another pipe's is a crash)
        # Python's recipe (library/signal, "Note on SIGPIPE"): what is left in the buffer goes
        # to devnull, so that the flush at exit does not raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_PIPE


def _main(argv: list[str] | None) -> int:
    parser = _parser()  # first: --help and usage errors import neither JAX nor cvxpy
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # reported by the command's own parser: its name and its --help
            commands = _subparsers(parser)
            (commands.get(getattr(args, "command", None)) or parser).error(
                f"unrecognized arguments: {' '.join(extra)}"
            )
    except SystemExit as exc:  # --help (0), or a usage error argparse has reported (2)
        return exc.code if isinstance(exc.code, int) else 2
    if args.version:
        from .. import __version__

        print(f"sdlcs {__version__}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    from .._devices import use_host_devices

    # one XLA device per core, verify shards its samples over them: before any command's work
    # imports JAX (the flag counts only before JAX's backend starts)
    use_host_devices()
    try:
        return {
            "plan": cmd_plan,
            "verify": cmd_verify,
            "report": cmd_report,
            "check": cmd_check,
            "compare": cmd_compare,
            "systems": cmd_systems,
            "paper-plans": cmd_paper_plans,
        }[args.command](args)
    except UsageError as exc:
        print(f"sdlcs {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # Ctrl-C in a command that does not handle it (compare, ...)
        print(f"sdlcs {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a crash: its own status, never a verdict's
        if isinstance(exc, BrokenPipeError) and stdout_broken():
            raise  # not a crash: main ends as a process killed by SIGPIPE would
        if getattr(args, "verbose", False):
            import traceback

            traceback.print_exc()
        line = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"sdlcs {args.command}: internal error: {type(exc).__name__}: {line}"
            + ("" if getattr(args, "verbose", False) else " (--verbose for the traceback)"),
            file=sys.stderr,
        )
        return EXIT_CRASH


# --- helpers -------------------------------------------------------------------------------


def stdout_broken() -> bool:
    """Whether stdout is the broken stream: its flush fails with EPIPE, or (nothing left to
    flush) its file is a pipe whose reader has gone (poll reports POLLERR). False where it
    cannot tell (no file descriptor, no poll): a BrokenPipeError is then a crash."""
    import errno

    try:
        sys.stdout.flush()
    except OSError as exc:
        return exc.errno == errno.EPIPE
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
        return False


def _subparsers(parser) -> dict:
    """The command name -> its parser."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}
