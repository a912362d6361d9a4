"""The trial store's core: open or create, versions and migrations, transactions.

A store is a SQLite file (WAL, synchronous FULL) or a PostgreSQL database named by a
``postgresql://`` URL; both hold the same tables (:mod:`graspaff.store.migrations`) and
answer the same API. A label is never edited or deleted: undo writes a retraction, a
correction writes a retraction and a new trial that ``supersedes`` the old one, both in one
transaction. The compiler reads :meth:`TrialStore.effective_trials`. Every write is its own
committed transaction, so once a call returns the label is on disk.

Importing is idempotent by trial id (:meth:`TrialStore.import_trials`): a file imported
twice is added once. Several processes may create one store at the same moment: the first
writes its meta table, the others find and check it.

:class:`TrialStore` is assembled from one mixin per seam: :mod:`~graspaff.store.writes`
(trials in), :mod:`~graspaff.store.reads` (trials out, CSV export),
:mod:`~graspaff.store.labels`, :mod:`~graspaff.store.plans` and :mod:`~graspaff.store.leases`;
this module holds what they share: the connection, the schema and :meth:`TrialStore._tx`.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from graspaff.errors import StoreError, StoreUnavailable
from graspaff.schema import Schema, parse_schema
from graspaff.store.backends import PostgresDB, SqliteDB
from graspaff.store.labels import LabelsMixin
from graspaff.store.leases import LeasesMixin
from graspaff.store.migrations import STORE_VERSION, statements
from graspaff.store.plans import PlansMixin
from graspaff.store.reads import TrialReadsMixin
from graspaff.store.records import utc_now
from graspaff.store.url import check_location, is_url, shown
from graspaff.store.writes import TrialWritesMixin

__all__ = ["TrialStore"]


class TrialStore(TrialWritesMixin, TrialReadsMixin, LabelsMixin, PlansMixin, LeasesMixin):
    """An open trial store bound to one schema.

    ``TrialStore(where, schema)`` creates the store if needed (``where`` is a SQLite path or
    a ``postgresql://`` URL); opening an existing store with a different schema raises
    :class:`StoreError`. ``TrialStore.open(where)`` uses the schema recorded in the store.
    Use as a context manager or call :meth:`close`.
    """

    read_only_version: int | None = None  # an older store opened read-only (not migrated)

    def __init__(self, path: str | Path, schema: Schema | None = None, *, create: bool = True,
                 check_same_thread: bool = True, read_only: bool = False):
        check_location(path)
        if is_url(path):
            self.url = str(path)
            self.path = shown(path)   # what messages name: never the password
            self._db = PostgresDB(self.url)
        else:
            self.url = None
            self.path = Path(path)
            if not create and not self.path.exists():
                raise StoreError(f"{self.path}: no trial store here (create one with "
                                 f"'graspaff store import' or 'graspaff simulate --store')")
            try:
                self._db = SqliteDB(self.path, check_same_thread=check_same_thread,
                                    read_only=read_only and not create)
            except sqlite3.DatabaseError as exc:
                raise StoreError(f"{self.path}: {_why_unusable(self.path, exc)}") from None
        try:
            self.schema = self._init(schema, create)
        except BaseException:
            self._db.close()
            raise

    @property
    def kind(self) -> str:
        """``"sqlite"`` or ``"postgresql"``."""
        return self._db.kind

    @property
    def multi_station(self) -> bool:
        """Whether several stations may write at once (PostgreSQL), each under its lease."""
        return self._db.multi_station

    @staticmethod
    def recorded_schema(path: str | Path) -> Schema | None:
        """The schema a store at ``path`` records; ``None`` when there is no store yet (no
        file or database tables, or a file another process is creating right now)."""
        check_location(path)
        if is_url(path):
            store = TrialStore.__new__(TrialStore)
            store.url, store.path, store._db = str(path), shown(path), PostgresDB(str(path))
            try:
                if "meta" not in store._db.tables():
                    return None
                return store._init(None, False)
            finally:
                store._db.close()
        p = Path(path)
        if not p.is_file():
            return None
        # Another process may be creating the file right now: an open that found no meta
        # table can see it committed by the time we look again. So an error is "no store
        # yet" while there is no meta, the store's own answer once there is one (read
        # again), and an error only when a store with meta still does not open.
        looks = 0
        while True:
            try:
                with TrialStore.open(p, read_only=True) as store:
                    return store.schema
            except StoreError:
                try:  # an empty file or one without meta yet is "no store yet"; a bad one is not
                    db = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True, timeout=30.0)
                    try:
                        has_meta = db.execute(
                            "SELECT 1 FROM sqlite_master WHERE name='meta'").fetchone()
                    finally:
                        db.close()
                except sqlite3.Error:
                    has_meta = True
                looks += 1
                if not has_meta:
                    return None
                if looks == 3:
                    raise

    @classmethod
    def open(cls, path: str | Path, *, read_only: bool = False, **kw) -> "TrialStore":
        """Open an existing store with the schema it records; ``read_only=True`` (the
        reading commands: export, info, learn, build, report) opens a SQLite file without
        writing to it or its folder, so a store on a read-only path still reads."""
        return cls(path, None, create=False, read_only=read_only, **kw)

    # --- lifecycle -----------------------------------------------------------------------
    def _errors(self) -> tuple:
        return (self._db.Error, StoreError) if self.url else (sqlite3.Error,)

    def _init(self, schema: Schema | None, create: bool = True) -> Schema:
        try:
            tables = self._db.tables()
        except StoreUnavailable:   # the server went away mid-open: a reason to retry, not a bad store
            raise
        except self._errors() as exc:
            raise StoreError(f"{self.path}: not a usable trial store ({exc})") from None
        if "meta" not in tables:
            if schema is None:
                raise StoreError(f"{self.path}: empty store and no schema given")
            # Several processes may create one store at once: only the first (under the
            # write lock) runs the migrations and fills meta; the others then read and
            # check what it recorded, as for any store.
            try:
                with self._tx():
                    self._db.create_lock()
                    if "meta" not in self._db.tables():
                        for version in range(1, STORE_VERSION + 1):
                            for stmt in statements(version, self._db.types):
                                self._db.execute(stmt)
                        meta = {"store_version": str(STORE_VERSION), "schema_name": schema.name,
                                "schema_sha256": schema.sha256(),
                                "schema_json": json.dumps(schema.to_dict(), sort_keys=True),
                                "schema_toml": schema.source, "created_at": utc_now()}
                        self._db.executemany("INSERT INTO meta VALUES (?, ?)", list(meta.items()))
            except StoreUnavailable:
                raise
            except self._errors() as exc:
                raise StoreError(f"{self.path}: cannot create the trial store ({exc})") from None
        try:
            meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        except StoreUnavailable:
            raise
        except self._errors() as exc:
            raise StoreError(f"{self.path}: not a usable trial store ({exc})") from None
        if "schema_json" not in meta:
            raise StoreError(f"{self.path}: not a graspaff trial store (its meta table has no schema)")
        version = meta.get("store_version")
        if version in {str(v) for v in range(1, STORE_VERSION)}:
            version = self._migrate(int(version))
        if version != str(STORE_VERSION) and self.read_only_version is None:
            raise StoreError(f"{self.path}: store version {version}, this graspaff reads "
                             f"version {STORE_VERSION} (and upgrades versions 1 to "
                             f"{STORE_VERSION - 1})")
        recorded = Schema.from_dict(json.loads(meta["schema_json"]))
        if meta.get("schema_toml"):
            recorded = parse_schema(meta["schema_toml"], source=f"{self.path} (recorded schema)")
        if schema is not None and schema.sha256() != meta["schema_sha256"]:
            raise StoreError(f"{self.path}: the store was made with schema "
                             f"{meta['schema_name']!r} ({meta['schema_sha256'][:12]}), not with "
                             f"{schema.name!r} ({schema.sha256()[:12]}); use a new store file")
        return schema or recorded

    def _migrate(self, version: int) -> str:
        """Run the migration steps after ``version`` (new tables and columns only; no
        existing row changes). An older store that cannot be written (a read-only file, a
        database role without DDL rights) still opens for reading: the compiler and export
        work; label methods then raise :class:`StoreError`."""
        try:
            with self._tx():
                for step in range(version + 1, STORE_VERSION + 1):
                    for stmt in statements(step, self._db.types):
                        self._db.execute(stmt)
                self._db.execute("UPDATE meta SET value = ? WHERE key = 'store_version'",
                                 (str(STORE_VERSION),))
        except self._errors():
            self.read_only_version = version
            return str(version)
        return str(STORE_VERSION)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> "TrialStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    class _Tx:
        def __init__(self, db):
            self.db = db

        def __enter__(self):
            self.db.begin()

        def __exit__(self, et, ev, tb):
            if et is None:
                self.db.end(True)
                return
            try:
                self.db.end(False)
            except Exception:  # noqa: BLE001 — the connection is gone: the server rolls back
                pass

    def _tx(self) -> "_Tx":
        """One write transaction (committed on success, rolled back on error)."""
        return self._Tx(self._db)

    @property
    def connection(self):
        """The underlying DB-API connection (tests and SQLite maintenance such as a WAL
        checkpoint; the store's own SQL goes through its methods)."""
        return self._db.conn


def _why_unusable(path: Path, exc: Exception) -> str:
    """What is wrong with a store path SQLite could not open, and what to do about it."""
    import os
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.exists():
        return (f"its folder {folder} does not exist: create it (mkdir -p {folder}) or give "
                f"the store a path in an existing folder")
    if not folder.is_dir():
        return f"{folder} is a file, not a folder: give the store a path in a folder"
    if not path.exists() and not os.access(folder, os.W_OK | os.X_OK):
        return (f"its folder {folder} is not writable, so the store cannot be created there: "
                f"give a path in a folder you can write (or make {folder} writable)")
    if path.exists() and not os.access(path, os.R_OK):
        return "no permission to read it: make it readable, or give another store"
    if path.exists() and not os.access(folder, os.W_OK | os.X_OK):
        return (f"its folder {folder} is not writable (SQLite writes its journal beside the "
                f"store): make it writable, or copy the store into a folder you can write")
    return (f"not a usable SQLite trial store ({exc}): give the path of a store "
            f"'graspaff store import' made, or a new file name to create one")
