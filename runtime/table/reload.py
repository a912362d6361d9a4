"""Hot reload: serve one table, pick up a new file atomically, refuse a bad one.

The compiler replaces a table by renaming a complete, verified file over the old one, so a
new file shows up as a new inode (or at least a new size or mtime). :class:`TableHolder`
compares that signature on each :meth:`~TableHolder.maybe_reload` — one ``stat`` call,
cheap enough to run before every request or from a timer. A changed file is loaded and
validated completely *before* it replaces the current table; readers take
``holder.table`` once per request and keep a consistent table for that request, because the
swap is a single attribute assignment. A file that fails to load is refused with a logged
reason, the old table keeps serving, and the same bad file is not retried until it changes.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Callable

from graspaff.runtime.errors import TableError
from graspaff.runtime.table.lookup import Table, load_table

__all__ = ["TableHolder"]

_LOG = logging.getLogger("graspaff.runtime.table.reload")


def _signature(path: str) -> tuple[int, int, int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


class TableHolder:
    """Holds the current :class:`Table` of ``path`` and swaps in new versions of the file.

    Args:
        path: the table file to serve and watch.
        logger: where refusals and swaps are logged (default ``graspaff.runtime.table.reload``).
        on_swap: called with the new table after every successful swap.
        accept: called with ``(current, new)`` before a swap; a string it returns refuses the
            new table with that reason, like a bad file (``graspaff serve`` refuses a table
            of another schema this way unless ``--allow-schema-change``).
        min_interval: seconds between two looks at the file; :meth:`maybe_reload` calls in
            between return False without a ``stat`` (so it can run before every request).

    The first load must succeed (there is nothing to serve otherwise): a bad file raises
    its :class:`~graspaff.runtime.errors.TableError` from the constructor.

    Attributes:
        table: the table being served.
        last_error: the error that refused the most recent bad file, ``None`` after a swap.
        generation: number of tables loaded so far (1 after construction).
        loaded_at: ``time.time()`` of the last successful load.
    """

    def __init__(self, path: str | os.PathLike, *, logger: logging.Logger | None = None,
                 on_swap: Callable[[Table], None] | None = None, min_interval: float = 0.0,
                 accept: Callable[[Table, Table], str | None] | None = None):
        self.path = os.fspath(path)
        self.min_interval = float(min_interval)
        self._next_look = 0.0
        self.log = logger or _LOG
        self.on_swap = on_swap
        self.accept = accept
        self._lock = threading.Lock()
        self.last_error: TableError | None = None
        self._seen = _signature(self.path)
        self.table: Table = load_table(self.path)
        self.generation = 1
        self.loaded_at = time.time()

    def maybe_reload(self) -> bool:
        """Load the file again if it changed since the last look; True if a new table was
        swapped in. Never raises for a bad file: it is logged and ``last_error`` set."""
        if self.min_interval > 0:
            now = time.monotonic()
            if now < self._next_look:
                return False
            self._next_look = now + self.min_interval
        sig = _signature(self.path)
        if sig == self._seen:
            return False
        return self._reload(sig)

    def reload(self) -> bool:
        """Load the file now, changed or not (same refusal rules as :meth:`maybe_reload`)."""
        return self._reload(_signature(self.path))

    def _reload(self, sig) -> bool:
        with self._lock:  # one loader at a time; readers never wait
            if sig is None:
                if self._seen is not None:
                    self.log.warning("table %s disappeared; still serving sha256 %s",
                                     self.path, self.table.checksum.hex()[:12])
                self._seen = None
                return False
            try:
                new = load_table(self.path)
            except TableError as exc:
                self.last_error = exc
                # Remember the signature the file had before reading, so the same bad file
                # is refused once, and a file still being written is retried once it changes.
                self._seen = sig
                self.log.warning("refused new table %s: %s; still serving sha256 %s",
                                 self.path, exc.reason, self.table.checksum.hex()[:12])
                return False
            after = _signature(self.path)
            # If the file changed while it was read, this may not be its final content:
            # look again next time.
            self._seen = sig if after == sig else None
            if new.checksum == self.table.checksum:
                return False
            refusal = self.accept(self.table, new) if self.accept is not None else None
            if refusal:
                self.last_error = TableError(refusal, source=self.path)  # until the file changes
                self.log.warning("refused new table %s: %s; still serving sha256 %s",
                                 self.path, refusal, self.table.checksum.hex()[:12])
                return False
            old, self.table = self.table, new
            self.generation += 1
            self.loaded_at = time.time()
            self.last_error = None
            self.log.info("swapped table %s: sha256 %s -> %s", self.path,
                          old.checksum.hex()[:12], new.checksum.hex()[:12])
        if self.on_swap is not None:
            self.on_swap(new)
        return True
