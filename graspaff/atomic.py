"""Atomic file writes: a reader sees the old file or the new one, never a torn one.

The new content goes to a temporary file ``.<name>.<pid>.<random>.tmp`` in the target's
folder, is fsynced and renamed over the target. A failed write removes its temporary; a
process killed mid-write cannot, so every later write to the same target first removes the
temporaries left by processes that no longer run (or, for names without a pid, that are
older than an hour).
"""

from __future__ import annotations

import errno
import os
import tempfile
import time
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "check_writable_file",
           "remove_stale_temporaries"]


def _umask() -> int:
    """The process umask, read without changing it where the OS allows."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not atomic across threads)
    os.umask(mask)
    return mask


STALE_AFTER = 3600.0  # seconds: a temporary without a readable pid is stale after this


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists, but not ours
    return True


def remove_stale_temporaries(target: str | os.PathLike) -> list[Path]:
    """Remove the temporaries of killed writes to ``target``; returns what was removed."""
    target = Path(target)
    removed = []
    try:
        candidates = list(target.parent.glob(f".{target.name}.*.tmp"))
    except OSError:
        return removed
    now = time.time()
    for tmp in candidates:
        middle = tmp.name[len(target.name) + 2:-len(".tmp")]
        pid_text = middle.split(".", 1)[0]
        try:
            stale = (not _alive(int(pid_text))) if pid_text.isdigit() and "." in middle \
                else now - tmp.stat().st_mtime > STALE_AFTER
            if stale:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            continue  # gone already, or not ours to remove
    return removed


def check_writable_file(path: str | os.PathLike) -> Path:
    """Refuse, before any long work, an output file whose folder does not exist or is not
    writable, or that is a folder: the same :class:`OSError` the write would raise."""
    target = Path(path)
    if target.is_dir():
        raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target))
    if not target.parent.is_dir():
        raise FileNotFoundError(errno.ENOENT, "the folder does not exist (create it first, or "
                                "write into an existing folder)", str(target.parent))
    if not os.access(target.parent, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(target.parent))
    return target


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, parents: bool = True) -> None:
    """Write ``data`` to ``path`` via a fsynced temporary file in the same folder + rename.

    The new file keeps the mode of the file it replaces; a new file gets the usual
    ``0o666 & ~umask`` (mkstemp alone would make it 0600, unreadable to a controller
    process running as another user). ``parents=False``: the folder must exist already
    (:class:`FileNotFoundError` naming it), nothing is created.
    An :class:`OSError` names ``path`` (not the temporary).
    """
    target = Path(path)
    try:
        if parents:
            target.parent.mkdir(parents=True, exist_ok=True)
        elif not target.parent.is_dir():
            raise FileNotFoundError(errno.ENOENT, "the folder does not exist (create it first, or "
                                "write into an existing folder)", str(target.parent))
        if target.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target))
        try:
            mode = target.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = 0o666 & ~_umask()
        remove_stale_temporaries(target)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp",
                                   dir=target.parent)
    except OSError as exc:
        if exc.filename in (str(target), str(target.parent)):
            raise
        raise type(exc)(exc.errno, exc.strerror, str(target)) from None
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        # Never leave the temporary behind: the contract is "old file or new file".
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8", *,
                      parents: bool = True) -> None:
    """Text flavour of :func:`atomic_write_bytes` (``\\n`` newlines, UTF-8 by default)."""
    atomic_write_bytes(path, text.encode(encoding), parents=parents)
