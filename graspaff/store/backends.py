"""The two databases behind :class:`graspaff.store.TrialStore`: SQLite and PostgreSQL.

The store's SQL is written once, in the subset both engines share (``?`` parameters,
``INSERT … ON CONFLICT``, ``RETURNING``-free inserts). A backend translates what differs:
parameter style, the id column, the clock of leases, row locks, and its errors, which come
out as :class:`StoreError` (or :class:`StoreUnavailable` when the server cannot be reached)
so nothing above this module sees ``sqlite3`` or ``psycopg`` exceptions.

psycopg (the ``[postgres]`` extra) is imported only when a ``postgresql://`` URL is opened.
"""

from __future__ import annotations

import os
import sqlite3
import time
from pathlib import Path

from graspaff.errors import StoreError, StoreUnavailable
from graspaff.store.url import scrub, shown

__all__ = ["PostgresDB", "SqliteDB"]

#: seconds a SQLite connection waits for another's lock (connect, busy_timeout, WAL switch)
_SQLITE_WAIT = 30.0


def _switch_to_wal(conn: sqlite3.Connection) -> None:
    """``PRAGMA journal_mode=WAL``, retried while another connection holds the lock it needs.
    On a store several processes are creating at once, the switch must upgrade a shared
    lock that another process also holds; SQLite then refuses at once rather than wait in
    the busy handler (that wait could deadlock), so the timeout does not cover it (8
    processes opening one new file: 6 of 1 200 opens failed "database is locked")."""
    deadline = time.monotonic() + _SQLITE_WAIT
    pause = 0.005
    while True:
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() >= deadline:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 0.2)


class SqliteDB:
    """One SQLite connection (WAL, synchronous FULL, autocommit; transactions explicit)."""

    kind = "sqlite"
    multi_station = False          # one writer per store (issue: one TUI at a time)
    now = "((julianday('now') - 2440587.5) * 86400.0)"   # the lease clock, seconds
    up_since = "0"                 # when the server started (one process: never restarts)
    lock = ""                      # BEGIN IMMEDIATE already serialises every writer
    skip_locked = ""
    types = {"id": "INTEGER PRIMARY KEY", "int": "INTEGER", "real": "REAL"}
    Error = sqlite3.Error

    def __init__(self, path: Path, *, check_same_thread: bool = True, read_only: bool = False):
        self.where = str(path)
        # A reading command on a store it may not write (a read-only file or folder) opens
        # it read-only (``mode=ro``; never a journal-mode switch, a write). Where it may write,
        # it opens as usual: a read-only WAL connection could not tidy its -wal/-shm away.
        if read_only and all(os.access(p, os.W_OK) for p in (path, Path(path).resolve().parent)):
            read_only = False
        target = Path(path).resolve().as_uri() + "?mode=ro" if read_only else str(path)
        self.conn = sqlite3.connect(target, timeout=_SQLITE_WAIT, isolation_level=None, uri=read_only,
                                    check_same_thread=check_same_thread)
        if read_only:
            try:
                self.conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
            except sqlite3.OperationalError:
                # A WAL store whose folder we cannot write (no -shm can be made): nobody can
                # write it there either, so read it as an immutable file.
                self.conn.close()
                self.conn = sqlite3.connect(Path(path).resolve().as_uri() + "?immutable=1",
                                            timeout=_SQLITE_WAIT, isolation_level=None, uri=True,
                                            check_same_thread=check_same_thread)
        else:
            _switch_to_wal(self.conn)
        self.conn.execute("PRAGMA synchronous=FULL")
        self.conn.execute("PRAGMA foreign_keys=ON")
        self.conn.execute(f"PRAGMA busy_timeout={int(_SQLITE_WAIT * 1000)}")

    def execute(self, sql: str, params=()):
        return self.conn.execute(sql, params)

    def executemany(self, sql: str, rows) -> None:
        self.conn.executemany(sql, rows)

    def insert(self, sql: str, params=()) -> int | None:
        """Run an INSERT; the new row's id, or ``None`` when ON CONFLICT skipped it."""
        cur = self.conn.execute(sql, params)
        return int(cur.lastrowid) if cur.rowcount else None

    def begin(self) -> None:
        self.conn.execute("BEGIN IMMEDIATE")

    def end(self, ok: bool) -> None:
        self.conn.execute("COMMIT" if ok else "ROLLBACK")

    def tables(self) -> set[str]:
        return {r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}

    def create_lock(self) -> None:
        """Serialise concurrent creators (BEGIN IMMEDIATE does it for SQLite)."""

    def close(self) -> None:
        self.conn.close()


class PostgresDB:
    """One psycopg 3 connection to a PostgreSQL store (autocommit; transactions explicit).

    A dropped connection is reopened by the next statement outside a transaction; a
    statement that fails for the network raises :class:`StoreUnavailable`."""

    kind = "postgresql"
    multi_station = True
    now = "extract(epoch from clock_timestamp())::double precision"
    # A restarted server's clock ran on while nobody could heartbeat: item leases get a
    # grace after it (graspaff.store.leases), so stations reconnect before they lapse.
    up_since = "extract(epoch from pg_postmaster_start_time())::double precision"
    lock = " FOR UPDATE"
    skip_locked = " FOR UPDATE SKIP LOCKED"
    types = {"id": "BIGSERIAL PRIMARY KEY", "int": "BIGINT", "real": "DOUBLE PRECISION"}

    def __init__(self, url: str, *, connect_timeout: float = 5.0):
        try:
            import psycopg
        except ImportError:
            raise StoreError(f"{shown(url)}: a PostgreSQL store needs the [postgres] extra "
                             f"(psycopg is not installed); install it with: "
                             f"pip install 'graspaff[postgres]'") from None
        self._pg = psycopg
        self.Error = psycopg.Error
        self.url, self.where = url, shown(url)
        self.connect_timeout = connect_timeout
        self.conn = None
        self._in_tx = False
        self._closed = False
        self._connect()

    def _say(self, exc: Exception) -> str:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return scrub(first, self.url)

    def _connect(self) -> None:
        try:
            # the URL's own application_name (a station's name, for pg_stat_activity) wins
            named = "application_name=" in self.url
            self.conn = self._pg.connect(self.url, autocommit=True,
                                         connect_timeout=max(1, int(self.connect_timeout)),
                                         **({} if named else {"application_name": "graspaff"}))
        except self._pg.OperationalError as exc:
            self.conn = None
            raise StoreUnavailable(f"{self.where}: the database cannot be reached "
                                   f"({self._say(exc)})") from None
        except self._pg.Error as exc:
            self.conn = None
            raise StoreError(f"{self.where}: cannot open the store ({self._say(exc)})") from None
        except Exception as exc:  # noqa: BLE001 — a malformed URL (libpq's own message)
            self.conn = None
            raise StoreError(f"{self.where}: not a usable PostgreSQL URL ({self._say(exc)})") from None

    def _drop(self) -> None:
        try:
            if self.conn is not None:
                self.conn.close()
        except Exception:  # noqa: BLE001 — closing a dead connection
            pass
        self.conn, self._in_tx = None, False

    def execute(self, sql: str, params=()):
        if self._closed:
            raise StoreError(f"{self.where}: the store was closed")
        if self.conn is None or self.conn.closed:
            if self._in_tx:
                raise StoreUnavailable(f"{self.where}: the connection was lost in a transaction")
            self._connect()
        try:
            return self.conn.execute(sql.replace("?", "%s"), tuple(params))
        except (self._pg.OperationalError, self._pg.InterfaceError) as exc:
            lost = (self.conn is None or self.conn.closed or self.conn.broken
                    or (getattr(exc, "sqlstate", None) or "").startswith(("08", "57P")))
            if not lost:
                raise StoreError(f"{self.where}: {self._say(exc)}") from None
            self._drop()
            raise StoreUnavailable(f"{self.where}: the database cannot be reached "
                                   f"({self._say(exc)})") from None
        except self._pg.Error as exc:
            raise StoreError(f"{self.where}: {self._say(exc)}") from None

    def executemany(self, sql: str, rows) -> None:
        for r in rows:
            self.execute(sql, r)

    def insert(self, sql: str, params=()) -> int | None:
        row = self.execute(sql + " RETURNING id", params).fetchone()
        return None if row is None else int(row[0])

    def begin(self) -> None:
        self.execute("BEGIN")
        self._in_tx = True

    def end(self, ok: bool) -> None:
        try:
            if self.conn is None or self.conn.closed:
                raise StoreUnavailable(f"{self.where}: the connection was lost in a transaction")
            self.execute("COMMIT" if ok else "ROLLBACK")
        finally:
            self._in_tx = False

    def tables(self) -> set[str]:
        return {r[0] for r in self.execute(
            "SELECT tablename FROM pg_tables WHERE schemaname = current_schema()")}

    def create_lock(self) -> None:
        """Serialise concurrent creators: CREATE TABLE IF NOT EXISTS races in PostgreSQL."""
        self.execute("SELECT pg_advisory_xact_lock(736251)")

    def close(self) -> None:
        self._drop()
        self._closed = True
