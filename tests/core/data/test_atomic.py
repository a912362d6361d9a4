"""Atomic writes: old file or new file, never a torn one; sensible permissions."""

from __future__ import annotations

import os
import stat

import pytest

from graspaff.atomic import atomic_write_bytes, atomic_write_text


def test_new_file_gets_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "hello")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert (tmp_path / "a.txt").read_text() == "hello"


def test_replacement_keeps_mode_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "t.bin"
    p.write_bytes(b"old")
    p.chmod(0o640)
    atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"new"
    assert stat.S_IMODE(p.stat().st_mode) == 0o640
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.bin"]


def test_failed_write_keeps_old_file(tmp_path, monkeypatch):
    p = tmp_path / "t.bin"
    p.write_bytes(b"old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.bin"]


def test_a_killed_writes_temporary_is_removed_by_the_next_write(tmp_path):
    """A writer killed between mkstemp and rename leaves ``.name.PID.xxx.tmp``; the next
    write to that file removes it (its pid is gone), not the temporaries of live writers."""
    import os
    import subprocess
    import sys
    target = tmp_path / "t.msgpack"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = tmp_path / f".t.msgpack.{dead}.abcd1234.tmp"
    live = tmp_path / f".t.msgpack.{os.getppid()}.efgh5678.tmp"  # a running process
    old = tmp_path / ".t.msgpack.oldname.tmp"  # old naming, no pid: stale after an hour
    young = tmp_path / ".t.msgpack.young.tmp"
    for p in (stale, live, old, young):
        p.write_bytes(b"partial")
    os.utime(old, (0, 0))
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    assert not stale.exists() and not old.exists()
    assert live.exists() and young.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [target.name, live.name, young.name])


def test_no_folder_is_created_without_parents(tmp_path):
    import pytest
    with pytest.raises(FileNotFoundError) as e:
        atomic_write_text(tmp_path / "no" / "x.csv", "x", parents=False)
    assert e.value.filename == str(tmp_path / "no")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(IsADirectoryError):
        atomic_write_text(tmp_path, "x")
