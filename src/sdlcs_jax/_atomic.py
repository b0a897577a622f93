"""Atomic file writers: a temporary file beside the target, then a rename.

Plan files, verification and check reports, and the comparison tables are written through
these, so that a reader never sees a half-written file and a failure leaves the old one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write `data` as JSON to `path` atomically (see `write_text_atomic`)."""
    write_text_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write `text` to `path` atomically (a temporary file, then a rename).

    The file gets the mode `open(path, "w")` would give it; nothing is left behind on failure.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, _open_mode(path))
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _open_mode(path: Path) -> int:
    """The mode `open(path, "w")` would leave: the old file's, or 0o666 less the umask.

    (mkstemp creates its file 0o600, which would make every plan private to its writer.)
    """
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        pass
    # reading the umask means setting it: restore it at once (a file another thread creates
    # in between gets the stricter 0o077)
    umask = os.umask(0o077)
    os.umask(umask)
    return 0o666 & ~umask
