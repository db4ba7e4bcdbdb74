"""The atomic writer (gesture_prims._files): outputs get the permissions a plain ``open``
would give them, not the temporary file's owner-only 0o600, and a replaced file keeps
its own; nothing but the file is left in the folder."""

import os
import stat

import pytest

from gesture_prims._files import _umask, write_bytes_atomic, write_json_atomic


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield 0o027
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_a_new_file_gets_the_mode_open_gives(tmp_path, umask_027):
    assert _umask() == 0o027
    plain = tmp_path / "plain.txt"
    plain.write_text("x")  # what open() makes under this umask
    out = write_bytes_atomic(tmp_path / "sub" / "results.json", b"{}")
    assert _mode(out) == _mode(plain) == 0o640
    assert out.read_bytes() == b"{}"
    assert sorted(p.name for p in out.parent.iterdir()) == ["results.json"]


def test_a_replaced_file_keeps_its_mode(tmp_path, umask_027):
    path = tmp_path / "report.json"
    path.write_text("old")
    path.chmod(0o604)
    write_json_atomic(path, {"a": float("nan")})
    assert _mode(path) == 0o604
    assert path.read_text() == '{\n  "a": null\n}\n'
