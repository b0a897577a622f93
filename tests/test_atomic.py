"""The atomic writers (`sdlcs_jax._atomic`): whole files or none, with the mode open() gives."""

import json
import os

import pytest

from sdlcs_jax._atomic import write_json_atomic


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(ValueError):
        write_json_atomic(target, {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []


def _mode(path) -> int:
    return path.stat().st_mode & 0o7777


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_write_mode_follows_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        write_json_atomic(tmp_path / "atomic.json", {"a": 1})
        with open(tmp_path / "plain.json", "w") as f:  # the reference: what open() does
            f.write("{}")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "atomic.json") == _mode(tmp_path / "plain.json") == 0o666 & ~umask
    assert json.loads((tmp_path / "atomic.json").read_text()) == {"a": 1}


def test_atomic_write_keeps_mode_of_replaced_file(tmp_path):
    target = tmp_path / "p.json"
    target.write_text("{}")
    target.chmod(0o640)
    write_json_atomic(target, {"b": 2})
    assert _mode(target) == 0o640 and json.loads(target.read_text()) == {"b": 2}
