"""The trial store's core: open or create, versions, trials, retractions, reads, CSV.

A store is a SQLite file (WAL, synchronous FULL) or a PostgreSQL database named by a
``postgresql://`` URL; both hold the same tables (:mod:`graspaff.store.migrations`) and
answer the same API. A label is never edited or deleted: undo writes a retraction, a
correction writes a retraction and a new trial that ``supersedes`` the old one, both in one
transaction. The compiler reads :meth:`TrialStore.effective_trials`. Every write is its own
committed transaction, so once a call returns the label is on disk.

Importing is idempotent by trial id (:meth:`TrialStore.import_trials`): a file imported
twice is added once. Several processes may create one store at the same moment: the first
writes its meta table, the others find and check it.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Iterable, Sequence

from graspaff.errors import StoreError
from graspaff.schema import Schema, parse_schema
from graspaff.store.backends import PostgresDB, SqliteDB
from graspaff.store.labels import LabelsMixin
from graspaff.store.leases import LeasesMixin
from graspaff.store.migrations import STORE_VERSION, statements
from graspaff.store.plans import PlansMixin
from graspaff.store.records import ImportResult, utc_now
from graspaff.store.url import is_url, shown
from graspaff.trials import Trial, read_trials_csv, write_trials_csv

__all__ = ["TrialStore"]


class TrialStore(LabelsMixin, PlansMixin, LeasesMixin):
    """An open trial store bound to one schema.

    ``TrialStore(where, schema)`` creates the store if needed (``where`` is a SQLite path or
    a ``postgresql://`` URL); opening an existing store with a different schema raises
    :class:`StoreError`. ``TrialStore.open(where)`` uses the schema recorded in the store.
    Use as a context manager or call :meth:`close`.
    """

    read_only_version: int | None = None  # an older store opened read-only (not migrated)

    def __init__(self, path: str | Path, schema: Schema | None = None, *, create: bool = True,
                 check_same_thread: bool = True, read_only: bool = False):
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
                raise StoreError(f"{self.path}: not a usable SQLite trial store ({exc})") from None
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
        try:
            with TrialStore.open(p, read_only=True) as store:
                return store.schema
        except StoreError:
            try:  # an empty file or one without meta yet is "no store yet"; a bad one is not
                db = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True, timeout=30.0)
                try:
                    has_meta = db.execute("SELECT 1 FROM sqlite_master WHERE name='meta'").fetchone()
                finally:
                    db.close()
            except sqlite3.Error:
                has_meta = True
            if has_meta:
                raise
            return None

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
            except self._errors() as exc:
                raise StoreError(f"{self.path}: cannot create the trial store ({exc})") from None
        try:
            meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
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

    # --- writing ---------------------------------------------------------------------------
    def _codes_json(self, codes: Sequence[int]) -> str:
        if len(codes) != self.schema.n:
            raise StoreError(f"a trial needs {self.schema.n} codes ({', '.join(self.schema.names)}), "
                             f"got {len(codes)}")
        for v, c in zip(self.schema.variables, codes):
            if not (0 <= int(c) < v.card):
                raise StoreError(f"code {c} out of range for {v.name}: 0..{v.card - 1} (0-based)")
        return json.dumps({v.name: int(c) + 1 for v, c in zip(self.schema.variables, codes)})

    def _ensure_object(self, name: str, codes: Sequence[int]) -> None:
        if not name:
            return
        feats = json.dumps([int(codes[i]) + 1 for i in self.schema.object_vars])
        self._db.execute("INSERT INTO objects VALUES (?, ?, ?) ON CONFLICT DO NOTHING",
                         (name, feats, utc_now()))

    def add_trial(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                  note: str = "", plan_item: int | None = None,
                  recorded_at: str | None = None) -> int:
        """Record one labelled trial (0-based codes in schema order); returns its id.

        When this returns, the row is committed: it survives a crash.
        """
        cj = self._codes_json(codes)
        with self._tx():  # trials before objects (see record_label)
            tid = self._db.insert(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, plan_item) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (object, cj, operator, recorded_at or utc_now(), note, plan_item))
            self._ensure_object(object, codes)
        return int(tid)

    def _bump_ids(self) -> None:
        """After rows with explicit ids: PostgreSQL's id sequence must pass them."""
        if self.url:
            self._db.execute(
                "SELECT setval(pg_get_serial_sequence('trials', 'id'), GREATEST(m, "
                "(SELECT last_value FROM trials_id_seq)), true) FROM "
                "(SELECT MAX(id) AS m FROM trials) x WHERE m IS NOT NULL")

    def _lock_ids(self) -> None:
        """Explicit ids and the id sequence must not interleave (PostgreSQL): stations'
        inserts wait for an import's commit, so their next ids come after its ids."""
        if self.url:
            self._db.execute("LOCK TABLE trials IN SHARE ROW EXCLUSIVE MODE")
            self._top = int(self._db.execute("SELECT COALESCE(MAX(id), 0) FROM trials").fetchone()[0])

    def _insert_trial(self, t: Trial, cj: str, trial_id: int | None) -> None:
        """One imported row; an id-less row gets the next id after the largest, as SQLite
        gives it (so both backends number an import alike)."""
        if trial_id is None and self.url:
            trial_id = self._top + 1
        if trial_id is None:
            self._db.insert("INSERT INTO trials (object, codes, operator, recorded_at, note) "
                            "VALUES (?, ?, ?, ?, ?)",
                            (t.object, cj, t.operator, t.recorded_at or utc_now(), t.note))
            return
        self._db.execute("INSERT INTO trials (id, object, codes, operator, recorded_at, note) "
                         "VALUES (?, ?, ?, ?, ?, ?)",
                         (trial_id, t.object, cj, t.operator, t.recorded_at or utc_now(), t.note))
        if self.url:
            self._top = max(self._top, int(trial_id))

    def add_trials(self, trials: Iterable[Trial], *, keep_ids: bool = False) -> int:
        """Insert many trials in one transaction; all or nothing. Returns how many."""
        rows = list(trials)
        with self._tx():
            self._lock_ids()
            for t in rows:
                cj = self._codes_json(t.codes)
                self._ensure_object(t.object, t.codes)
                if keep_ids and t.trial_id is not None:
                    if self._db.execute("SELECT 1 FROM trials WHERE id=?", (t.trial_id,)).fetchone():
                        raise StoreError(f"trial id {t.trial_id} is already in {self.path}")
                self._insert_trial(t, cj, t.trial_id if keep_ids else None)
            self._bump_ids()
        return len(rows)

    def import_trials(self, trials: Iterable[Trial], *, new_ids: bool = False) -> "ImportResult":
        """Add trials idempotently by trial id, in one transaction (all or nothing).

        A trial whose id is already in the store with the same object and codes is counted
        as already present and skipped, so importing one file twice adds it once. The same
        id with other values is a conflict (:class:`StoreError`, nothing written): the file
        is not the one imported before; ``new_ids=True`` adds every trial under a new id.
        A trial without an id is always new.
        """
        rows = list(trials)
        new = present = 0
        with self._tx():
            self._lock_ids()
            for t in rows:
                cj = self._codes_json(t.codes)
                if not new_ids and t.trial_id is not None:
                    old = self._db.execute("SELECT object, codes FROM trials WHERE id=?",
                                           (t.trial_id,)).fetchone()
                    if old is not None:
                        if old[0] == t.object and json.loads(old[1]) == json.loads(cj):
                            present += 1
                            continue
                        raise StoreError(
                            f"trial id {t.trial_id} is already in {self.path} with other values "
                            f"(object {old[0]!r}, {old[1]}); nothing was imported — import the "
                            f"file under new ids with --new-ids if it holds other trials")
                self._ensure_object(t.object, t.codes)
                self._insert_trial(t, cj, None if new_ids else t.trial_id)
                new += 1
            self._bump_ids()
        return ImportResult(new=new, present=present)

    def retract(self, trial_id: int, *, reason: str = "", operator: str = "") -> None:
        """Retract a trial's label (undo). The trial row stays; it is no longer effective."""
        with self._tx():
            self._retract(trial_id, reason, operator)

    def _retract(self, trial_id: int, reason: str, operator: str) -> None:
        if not self._db.execute("SELECT 1 FROM trials WHERE id=?", (trial_id,)).fetchone():
            raise StoreError(f"no trial with id {trial_id}")
        if self._db.execute("SELECT 1 FROM retractions WHERE trial=?", (trial_id,)).fetchone():
            raise StoreError(f"trial {trial_id} is already retracted")
        self._db.insert("INSERT INTO retractions (trial, reason, operator, retracted_at) "
                        "VALUES (?, ?, ?, ?)", (trial_id, reason, operator, utc_now()))

    def correct(self, trial_id: int, codes: Sequence[int], *, operator: str = "",
                note: str = "", reason: str = "corrected") -> int:
        """Supersede a trial by a corrected one (retraction + new row, one transaction)."""
        cj = self._codes_json(codes)
        with self._tx():
            old = self._db.execute("SELECT object, plan_item FROM trials WHERE id=?",
                                   (trial_id,)).fetchone()
            if old is None:
                raise StoreError(f"no trial with id {trial_id}")
            self._retract(trial_id, reason, operator)
            tid = self._db.insert(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, supersedes, "
                "plan_item) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (old[0], cj, operator, utc_now(), note, trial_id, old[1]))
        return int(tid)

    # --- reading -----------------------------------------------------------------------------
    def _decode(self, row) -> Trial:
        tid, obj, codes, operator, recorded_at, note = row
        d = json.loads(codes)
        return Trial(codes=tuple(int(d[n]) - 1 for n in self.schema.names), object=obj,
                     trial_id=int(tid), operator=operator, recorded_at=recorded_at, note=note)

    def effective_trials(self) -> list[Trial]:
        """Trials that count: every trial without a retraction, in id order."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note FROM trials "
            "WHERE id NOT IN (SELECT trial FROM retractions) ORDER BY id")
        return [self._decode(r) for r in rows]

    def all_trials(self) -> list[Trial]:
        """Every trial row, retracted ones included, in id order."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note FROM trials ORDER BY id")
        return [self._decode(r) for r in rows]

    def trials_after(self, trial_id: int) -> list[Trial]:
        """Every trial row with an id above ``trial_id`` (retracted ones included), in id
        order: what a follower reads per label instead of the whole store."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note FROM trials WHERE id > ? "
            "ORDER BY id", (int(trial_id),))
        return [self._decode(r) for r in rows]

    def data_version(self) -> int:
        """A number that changes whenever a label, retraction or correction is committed,
        so a follower can poll it cheaply instead of re-reading the trials: SQLite's
        ``PRAGMA data_version`` (other connections' commits); on PostgreSQL the newest
        trial id and the retraction count, folded into one int."""
        if self.url is None:
            return int(self._db.execute("PRAGMA data_version").fetchone()[0])
        top, gone = self._db.execute(
            "SELECT (SELECT COALESCE(MAX(id), 0) FROM trials), "
            "(SELECT COUNT(*) FROM retractions)").fetchone()
        return int(top) * 1_000_003 + int(gone)

    def retracted_ids(self) -> set[int]:
        return {int(r[0]) for r in self._db.execute("SELECT trial FROM retractions")}

    def count(self) -> dict[str, int]:
        """Counts: all trial rows, retracted, effective, objects."""
        total = int(self._db.execute("SELECT COUNT(*) FROM trials").fetchone()[0])
        retracted = int(self._db.execute("SELECT COUNT(*) FROM retractions").fetchone()[0])
        objects = int(self._db.execute("SELECT COUNT(*) FROM objects").fetchone()[0])
        return {"trials": total, "retracted": retracted, "effective": total - retracted,
                "objects": objects}

    def objects(self) -> dict[str, tuple[int, ...]]:
        """Objects seen in the store, name → 0-based feature codes (as first recorded)."""
        return {n: tuple(c - 1 for c in json.loads(f))
                for n, f in self._db.execute("SELECT name, features FROM objects ORDER BY name")}

    @property
    def connection(self):
        """The underlying DB-API connection (tests and SQLite maintenance such as a WAL
        checkpoint; the store's own SQL goes through its methods)."""
        return self._db.conn

    # --- CSV ---------------------------------------------------------------------------------
    def import_csv(self, path: str | Path, *, keep_ids: bool = False) -> int:
        """Validate a whole trial CSV, then insert it in one transaction."""
        return self.add_trials(read_trials_csv(path, self.schema), keep_ids=keep_ids)

    def export_csv(self, path: str | Path, *, include_retracted: bool = False,
                   names: bool = False) -> int:
        """Atomically write the (effective) trials as CSV; returns the row count."""
        trials = self.all_trials() if include_retracted else self.effective_trials()
        write_trials_csv(path, trials, self.schema, names=names,
                         extra=("trial", "object", "operator", "recorded_at", "note"))
        return len(trials)
