"""The trial store: one SQLite file (WAL, synchronous FULL) holding every trial ever labelled.

Tables (store version 1)::

    meta         key/value: store_version, schema_name, schema_sha256, schema_toml, created_at
    objects      name, features (JSON list of 1-based codes, as first recorded)
    trials       id, object, codes (JSON {variable: 1-based code}), operator, recorded_at,
                 note, supersedes (trial id this one corrects), plan_item
    retractions  trial id, reason, operator, retracted_at; a retracted trial is not effective
    plans        id, created_at, seed, settings (JSON), active
    plan_items   plan, position, object, action (JSON {variable: 1-based code})

Added in store version 2 (a version-1 store is migrated when opened writable)::

    plan_state   plan, state (JSON: mode, trial on screen, skips), updated_at — the TUI's
                 resume point, written in the same transaction as the label that moved it
    label_flags  trial, warning — a label that contradicted the table when it was recorded

A label is never edited or deleted: undo writes a retraction, a correction writes a
retraction and a new trial that ``supersedes`` the old one, both in one transaction. The
compiler reads :meth:`TrialStore.effective_trials`. Every write is its own committed
transaction, so once a call returns the label is on disk (synchronous FULL).

Importing is idempotent by trial id (:meth:`TrialStore.import_trials`): a file imported
twice is added once. Several processes may create one store at the same moment: the first
writes its meta table, the others find and check it.

Standard library only: the TUI's data layer and the compiler both use it.
"""

from __future__ import annotations

import datetime as _dt
import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from graspaff.errors import StoreError
from graspaff.schema import Schema, parse_schema
from graspaff.trials import Trial, read_trials_csv, write_trials_csv

__all__ = ["ImportResult", "LabelRecord", "STORE_VERSION", "TrialStore", "utc_now"]

STORE_VERSION = 2

_DDL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS objects (
    name TEXT PRIMARY KEY,
    features TEXT NOT NULL,
    created_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY,
    object TEXT NOT NULL DEFAULT '',
    codes TEXT NOT NULL,
    operator TEXT NOT NULL DEFAULT '',
    recorded_at TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT '',
    supersedes INTEGER REFERENCES trials(id),
    plan_item INTEGER REFERENCES plan_items(id));
CREATE TABLE IF NOT EXISTS retractions (
    id INTEGER PRIMARY KEY,
    trial INTEGER NOT NULL UNIQUE REFERENCES trials(id),
    reason TEXT NOT NULL DEFAULT '',
    operator TEXT NOT NULL DEFAULT '',
    retracted_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plans (
    id INTEGER PRIMARY KEY,
    created_at TEXT NOT NULL,
    seed INTEGER NOT NULL,
    settings TEXT NOT NULL,
    active INTEGER NOT NULL DEFAULT 1);
CREATE TABLE IF NOT EXISTS plan_items (
    id INTEGER PRIMARY KEY,
    plan INTEGER NOT NULL REFERENCES plans(id),
    position INTEGER NOT NULL,
    object TEXT NOT NULL,
    action TEXT NOT NULL,
    UNIQUE (plan, position));
CREATE INDEX IF NOT EXISTS trials_plan_item ON trials(plan_item);
"""

# Version 2: what the TUI needs to resume exactly and to keep its warnings (see the
# "plan state and label flags" section). Run on creation and by the 1 -> 2 migration.
_DDL_V2 = """
CREATE TABLE IF NOT EXISTS plan_state (
    plan INTEGER PRIMARY KEY REFERENCES plans(id),
    state TEXT NOT NULL,
    updated_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS label_flags (
    trial INTEGER PRIMARY KEY REFERENCES trials(id),
    warning TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS trials_operator ON trials(operator, id);
"""


@dataclass(frozen=True)
class LabelRecord:
    """One trial row with what the TUI needs around it (see :meth:`TrialStore.record`)."""

    trial: Trial
    plan_item: int | None
    supersedes: int | None
    retracted: bool
    warning: str | None


@dataclass(frozen=True)
class ImportResult:
    """What :meth:`TrialStore.import_trials` did: trials added, trials already present."""

    new: int
    present: int

    def __str__(self) -> str:
        return f"{self.present} already present, {self.new} new"


def utc_now() -> str:
    """ISO-8601 UTC timestamp with microseconds (sorts as text)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")


# Store version 2 reads: "effective" as a correlated NOT EXISTS (walks the id index backwards).
_EFFECTIVE = "NOT EXISTS (SELECT 1 FROM retractions r WHERE r.trial = t.id)"
_RECORD_SQL = ("SELECT t.id, t.object, t.codes, t.operator, t.recorded_at, t.note, t.plan_item, "
               "t.supersedes, EXISTS (SELECT 1 FROM retractions r WHERE r.trial = t.id), {flag} "
               "FROM trials t ")


class _LabelStateMixin:
    """Store version 2: the TUI's resume point and lasting warning marks, plus the reads the
    TUI needs per label at a cost independent of the store size (``ORDER BY id DESC LIMIT``).

    Kept apart from the core API of :class:`TrialStore`: only the TUI uses these. A label
    and the plan state it leads to are committed in one transaction, so the resume point
    can never disagree with the labels after a crash.
    """

    read_only_v1 = False  # a version-1 file opened read-only (no migration possible)

    def _migrate_from_1(self) -> str:
        """Bring a version-1 store to version 2 (new tables only; no existing row changes).

        A read-only version-1 file still opens for reading (the compiler, export); its plan
        state methods then raise :class:`StoreError`."""
        try:
            with self._tx():
                for stmt in _DDL_V2.split(";"):
                    if stmt.strip():
                        self._db.execute(stmt)
                self._db.execute("UPDATE meta SET value = ? WHERE key = 'store_version'",
                                 (str(STORE_VERSION),))
        except sqlite3.OperationalError:
            self.read_only_v1 = True
            return "1"
        return str(STORE_VERSION)

    def _need_v2(self) -> None:
        if self.read_only_v1:
            raise StoreError(f"{self.path}: store version 1 opened read-only; open it writable "
                             f"once to upgrade it to version {STORE_VERSION}")

    def check_usable(self) -> None:
        """Raise :class:`StoreError` unless the store passes SQLite's quick check and takes a
        write (probed inside a transaction that is rolled back, so nothing changes)."""
        try:
            rows = [r[0] for r in self._db.execute("PRAGMA quick_check(5)")]
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: the store is damaged ({exc}); restore a backup "
                             f"or export what is readable") from None
        if rows != ["ok"]:
            problems = [ln.strip() for r in rows for ln in str(r).splitlines()
                        if ln.strip() and not ln.startswith("***")]
            more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
            raise StoreError(f"{self.path}: the store is damaged (quick check: "
                             f"{(problems or ['?'])[0]}{more}); restore a backup or export "
                             f"what is readable")
        try:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                self._db.execute("INSERT OR REPLACE INTO meta VALUES ('write_probe', ?)", (utc_now(),))
            finally:
                self._db.execute("ROLLBACK")
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: the store cannot be written ({exc}); labels could "
                             f"not be recorded — check the file's and folder's permissions") from None

    def _state_row(self, plan_state: tuple[int, dict] | None) -> None:
        if plan_state is not None:
            plan, state = plan_state
            self._db.execute("INSERT OR REPLACE INTO plan_state (plan, state, updated_at) "
                             "VALUES (?, ?, ?)", (int(plan), json.dumps(state, sort_keys=True),
                                                  utc_now()))

    def save_plan_state(self, plan: int, state: dict) -> None:
        """Store the TUI's resume point for ``plan`` (JSON-able ``state``); committed on return."""
        self._need_v2()
        with self._tx():
            self._state_row((plan, state))

    def load_plan_state(self, plan: int) -> dict | None:
        """The resume point saved for ``plan``, or ``None``."""
        if self.read_only_v1:
            return None
        row = self._db.execute("SELECT state FROM plan_state WHERE plan = ?", (plan,)).fetchone()
        return None if row is None else json.loads(row[0])

    def add_label(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                  note: str = "", plan_item: int | None = None, warning: str | None = None,
                  plan_state: tuple[int, dict] | None = None) -> int:
        """:meth:`add_trial` plus its contradiction ``warning`` and the plan state it leads to,
        in one transaction; returns the trial id once committed."""
        self._need_v2()
        cj = self._codes_json(codes)
        with self._tx():
            self._ensure_object(object, codes)
            cur = self._db.execute(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, plan_item) "
                "VALUES (?, ?, ?, ?, ?, ?)", (object, cj, operator, utc_now(), note, plan_item))
            tid = int(cur.lastrowid)
            if warning:
                self._db.execute("INSERT INTO label_flags VALUES (?, ?)", (tid, warning))
            self._state_row(plan_state)
        return tid

    def retract_label(self, trial_id: int, *, reason: str = "", operator: str = "",
                      plan_state: tuple[int, dict] | None = None) -> None:
        """:meth:`retract` plus the plan state it leads to, in one transaction."""
        self._need_v2()
        with self._tx():
            self._retract(trial_id, reason, operator)
            self._state_row(plan_state)

    def flag_label(self, trial_id: int, warning: str) -> None:
        """Attach (or replace) the warning mark of a trial (a correction keeps its mark)."""
        self._need_v2()
        with self._tx():
            self._db.execute("INSERT OR REPLACE INTO label_flags VALUES (?, ?)", (trial_id, warning))

    def _flag_col(self) -> str:
        return ("NULL" if self.read_only_v1 else
                "(SELECT warning FROM label_flags f WHERE f.trial = t.id)")

    def _record(self, row) -> LabelRecord:
        return LabelRecord(self._decode(row[:6]), None if row[6] is None else int(row[6]),
                           None if row[7] is None else int(row[7]), bool(row[8]), row[9])

    def record(self, trial_id: int) -> LabelRecord:
        """Trial ``trial_id`` with its plan item, what it supersedes, retraction and warning."""
        row = self._db.execute(_RECORD_SQL.format(flag=self._flag_col()) + "WHERE t.id = ?",
                               (trial_id,)).fetchone()
        if row is None:
            raise StoreError(f"no trial with id {trial_id}")
        return self._record(row)

    def latest_labels(self, n: int) -> list[LabelRecord]:
        """The ``n`` newest effective trials, newest first (cost independent of the store size:
        the primary key is walked backwards)."""
        rows = self._db.execute(_RECORD_SQL.format(flag=self._flag_col()) + f"WHERE {_EFFECTIVE} "
                                "ORDER BY t.id DESC LIMIT ?", (int(n),))
        return [self._record(r) for r in rows]

    def effective_counts(self) -> dict[tuple[str, tuple[int, ...]], int]:
        """(object, 0-based codes) → number of effective trials with them, grouped by SQLite
        (the TUI's start-up: a few distinct rows come back rather than every trial)."""
        names = self.schema.names
        cols = ", ".join("json_extract(t.codes, ?)" for _ in names)
        groups = ", ".join(str(k + 1) for k in range(len(names) + 1))
        rows = self._db.execute(
            f"SELECT t.object, {cols}, COUNT(*) FROM trials t WHERE {_EFFECTIVE} "
            f"GROUP BY {groups}", ['$."' + n.replace('"', '""') + '"' for n in names])
        return {(r[0], tuple(int(c) - 1 for c in r[1:-1])): int(r[-1]) for r in rows}

    def last_label_by(self, operator: str, *, below: int | None = None) -> int | None:
        """Id of the newest effective trial recorded by ``operator`` (below id ``below``)."""
        row = self._db.execute(
            f"SELECT t.id FROM trials t WHERE t.operator = ? AND t.id < ? AND {_EFFECTIVE} "
            "ORDER BY t.id DESC LIMIT 1",
            (operator, (1 << 62) if below is None else int(below))).fetchone()
        return None if row is None else int(row[0])


class TrialStore(_LabelStateMixin):
    """An open trial store bound to one schema.

    ``TrialStore(path, schema)`` creates the file if needed; opening an existing store with a
    different schema raises :class:`StoreError`. ``TrialStore.open(path)`` uses the schema
    recorded in the store. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path, schema: Schema | None = None, *, create: bool = True,
                 check_same_thread: bool = True):
        self.path = Path(path)
        if not create and not self.path.exists():
            raise StoreError(f"{self.path}: no trial store here (create one with "
                             f"'graspaff store import' or 'graspaff simulate --store')")
        try:
            self._db = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None,
                                       check_same_thread=check_same_thread)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.execute("PRAGMA busy_timeout=30000")
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: not a usable SQLite trial store ({exc})") from None
        try:
            self.schema = self._init(schema)
        except BaseException:
            self._db.close()
            raise

    @staticmethod
    def recorded_schema(path: str | Path) -> Schema | None:
        """The schema a store at ``path`` records; ``None`` when there is no store yet (no
        file, or a file another process is creating right now)."""
        p = Path(path)
        if not p.is_file():
            return None
        try:
            with TrialStore.open(p) as store:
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
    def open(cls, path: str | Path, **kw) -> "TrialStore":
        """Open an existing store with the schema it records."""
        return cls(path, None, create=False, **kw)

    # --- lifecycle -----------------------------------------------------------------------
    def _init(self, schema: Schema | None) -> Schema:
        try:
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: not a usable SQLite trial store ({exc})") from None
        if "meta" not in tables:
            if schema is None:
                raise StoreError(f"{self.path}: empty store and no schema given")
            # Several processes may create one store at once: the check above can race, so
            # the DDL is idempotent and only the first writer (under BEGIN IMMEDIATE) fills
            # meta; the others then read and check what it recorded, as for any store.
            try:
                with self._tx():
                    for stmt in (_DDL + _DDL_V2).split(";"):
                        if stmt.strip():
                            self._db.execute(stmt)
                    if not self._db.execute("SELECT 1 FROM meta LIMIT 1").fetchone():
                        meta = {"store_version": str(STORE_VERSION), "schema_name": schema.name,
                                "schema_sha256": schema.sha256(),
                                "schema_json": json.dumps(schema.to_dict(), sort_keys=True),
                                "schema_toml": schema.source, "created_at": utc_now()}
                        self._db.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
            except sqlite3.Error as exc:
                raise StoreError(f"{self.path}: cannot create the trial store ({exc})") from None
        try:
            meta = dict(self._db.execute("SELECT key, value FROM meta"))
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: not a usable trial store ({exc})") from None
        if "schema_json" not in meta:
            raise StoreError(f"{self.path}: not a graspaff trial store (its meta table has no schema)")
        version = meta.get("store_version")
        if version == "1":
            version = self._migrate_from_1()
        if version != str(STORE_VERSION) and not (version == "1" and self.read_only_v1):
            raise StoreError(f"{self.path}: store version {version}, this graspaff reads "
                             f"version {STORE_VERSION} (and upgrades version 1)")
        recorded = Schema.from_dict(json.loads(meta["schema_json"]))
        if meta.get("schema_toml"):
            recorded = parse_schema(meta["schema_toml"], source=f"{self.path} (recorded schema)")
        if schema is not None and schema.sha256() != meta["schema_sha256"]:
            raise StoreError(f"{self.path}: the store was made with schema "
                             f"{meta['schema_name']!r} ({meta['schema_sha256'][:12]}), not with "
                             f"{schema.name!r} ({schema.sha256()[:12]}); use a new store file")
        return schema or recorded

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
            self.db.execute("BEGIN IMMEDIATE")

        def __exit__(self, et, ev, tb):
            self.db.execute("COMMIT" if et is None else "ROLLBACK")

    def _tx(self) -> "_Tx":
        """One write transaction (BEGIN IMMEDIATE ... COMMIT, ROLLBACK on error)."""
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
        self._db.execute("INSERT OR IGNORE INTO objects VALUES (?, ?, ?)", (name, feats, utc_now()))

    def add_trial(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                  note: str = "", plan_item: int | None = None,
                  recorded_at: str | None = None) -> int:
        """Record one labelled trial (0-based codes in schema order); returns its id.

        When this returns, the row is committed with synchronous FULL: it survives a crash.
        """
        cj = self._codes_json(codes)
        with self._tx():
            self._ensure_object(object, codes)
            cur = self._db.execute(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, plan_item) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (object, cj, operator, recorded_at or utc_now(), note, plan_item))
        return int(cur.lastrowid)

    def add_trials(self, trials: Iterable[Trial], *, keep_ids: bool = False) -> int:
        """Insert many trials in one transaction; all or nothing. Returns how many."""
        rows = list(trials)
        with self._tx():
            for t in rows:
                cj = self._codes_json(t.codes)
                self._ensure_object(t.object, t.codes)
                if keep_ids and t.trial_id is not None:
                    if self._db.execute("SELECT 1 FROM trials WHERE id=?", (t.trial_id,)).fetchone():
                        raise StoreError(f"trial id {t.trial_id} is already in {self.path}")
                self._db.execute(
                    "INSERT INTO trials (id, object, codes, operator, recorded_at, note) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (t.trial_id if keep_ids else None, t.object, cj, t.operator,
                     t.recorded_at or utc_now(), t.note))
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
                self._db.execute(
                    "INSERT INTO trials (id, object, codes, operator, recorded_at, note) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (None if new_ids else t.trial_id, t.object, cj, t.operator,
                     t.recorded_at or utc_now(), t.note))
                new += 1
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
        self._db.execute("INSERT INTO retractions (trial, reason, operator, retracted_at) "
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
            cur = self._db.execute(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, supersedes, "
                "plan_item) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (old[0], cj, operator, utc_now(), note, trial_id, old[1]))
        return int(cur.lastrowid)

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

    def trials_after(self, trial_id: int) -> list[Trial]:
        """Every trial row with an id above ``trial_id`` (retracted ones included), in id
        order: what a follower reads per label instead of the whole store."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note FROM trials WHERE id > ? "
            "ORDER BY id", (int(trial_id),))
        return [self._decode(r) for r in rows]

    def all_trials(self) -> list[Trial]:
        """Every trial row, retracted ones included, in id order."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note FROM trials ORDER BY id")
        return [self._decode(r) for r in rows]

    def data_version(self) -> int:
        """SQLite's ``PRAGMA data_version``: changes whenever another connection commits to
        the store (a label, a retraction, a correction), so a follower can poll it for the
        cost of one pragma instead of re-reading the trials."""
        return int(self._db.execute("PRAGMA data_version").fetchone()[0])

    def retracted_ids(self) -> set[int]:
        return {int(r[0]) for r in self._db.execute("SELECT trial FROM retractions")}

    def count(self) -> dict[str, int]:
        """Counts: all trial rows, retracted, effective, objects."""
        total = self._db.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        retracted = self._db.execute("SELECT COUNT(*) FROM retractions").fetchone()[0]
        objects = self._db.execute("SELECT COUNT(*) FROM objects").fetchone()[0]
        return {"trials": total, "retracted": retracted, "effective": total - retracted,
                "objects": objects}

    def objects(self) -> dict[str, tuple[int, ...]]:
        """Objects seen in the store, name → 0-based feature codes (as first recorded)."""
        return {n: tuple(c - 1 for c in json.loads(f))
                for n, f in self._db.execute("SELECT name, features FROM objects ORDER BY name")}

    @property
    def connection(self) -> sqlite3.Connection:
        """The underlying connection (for the plan and other data-layer modules)."""
        return self._db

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

