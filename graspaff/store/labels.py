"""What the TUI needs of the store per label: the resume point, warnings, labels with
client-generated ids, and reads whose cost does not grow with the store.

Kept apart from the core API of :class:`graspaff.store.TrialStore`: only the TUI and the
stations use these. A label and the plan state it leads to are committed in one
transaction, so the resume point can never disagree with the labels after a crash.
"""

from __future__ import annotations

import json
import uuid
from collections import Counter
from typing import Sequence

from graspaff.errors import StoreError
from graspaff.store.migrations import STORE_VERSION
from graspaff.store.records import EFFECTIVE, RECORD_SQL, LabelRecord, Lease, utc_now

__all__ = ["LabelsMixin"]


class LabelsMixin:
    """Store versions 2 and 3: plan state, label flags, labels with uids (see the module)."""

    @property
    def read_only_v1(self) -> bool:
        """A version-1 file opened read-only (no migration possible)."""
        return self.read_only_version == 1

    def _need_current(self) -> None:
        if self.read_only_version is not None:
            raise StoreError(f"{self.path}: store version {self.read_only_version} opened "
                             f"read-only; open it writable once to upgrade it to version "
                             f"{STORE_VERSION}")

    _need_v2 = _need_current

    def check_usable(self) -> None:
        """Raise :class:`StoreError` unless the store is sound and takes a write (probed
        inside a transaction that is rolled back, so nothing changes)."""
        if self.kind == "sqlite":
            self._check_sqlite()
            return
        try:
            self._db.begin()
            try:
                self._db.execute("INSERT INTO stations (name, token, holder, since, heartbeat, "
                                 "expires) VALUES ('probe', '', '', '', 0, 0) ON CONFLICT DO NOTHING")
            finally:
                self._db.end(False)
        except StoreError as exc:
            raise StoreError(f"the store cannot be written ({exc}); labels could not be "
                             f"recorded — check the role's privileges (docs/stations.md)") from None

    def _check_sqlite(self) -> None:
        import sqlite3
        db = self._db.conn
        try:
            rows = [r[0] for r in db.execute("PRAGMA quick_check(5)")]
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
            db.execute("BEGIN IMMEDIATE")
            try:
                db.execute("INSERT OR REPLACE INTO meta VALUES ('write_probe', ?)", (utc_now(),))
            finally:
                db.execute("ROLLBACK")
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: the store cannot be written ({exc}); labels could "
                             f"not be recorded — check the file's and folder's permissions") from None

    # --- plan state ------------------------------------------------------------------------
    def _state_row(self, plan_state: tuple[int, dict] | None, station: str = "") -> None:
        if plan_state is None:
            return
        plan, state = plan_state
        text = json.dumps(state, sort_keys=True)
        if station:   # a named station of a shared store: its own resume point
            self._db.execute(
                "INSERT INTO station_state (plan, station, state, updated_at) VALUES (?, ?, ?, ?) "
                "ON CONFLICT (plan, station) DO UPDATE SET state = excluded.state, "
                "updated_at = excluded.updated_at", (int(plan), station, text, utc_now()))
        else:
            self._db.execute(
                "INSERT INTO plan_state (plan, state, updated_at) VALUES (?, ?, ?) "
                "ON CONFLICT (plan) DO UPDATE SET state = excluded.state, "
                "updated_at = excluded.updated_at", (int(plan), text, utc_now()))

    @staticmethod
    def _state_key(lease: Lease | None) -> str:
        return "" if lease is None or lease.key == "*" else lease.key

    def save_plan_state(self, plan: int, state: dict, *, lease: Lease | None = None) -> None:
        """Store the TUI's resume point for ``plan`` (JSON-able ``state``); committed on return."""
        self._need_current()
        with self._tx():
            if lease is not None:
                self._check_lease(lease)
            self._state_row((plan, state), self._state_key(lease))

    def load_plan_state(self, plan: int, *, station: str = "") -> dict | None:
        """The resume point saved for ``plan`` (of ``station`` on a shared store), or ``None``."""
        if self.read_only_version == 1:
            return None
        if station and self.read_only_version is None:
            row = self._db.execute("SELECT state FROM station_state WHERE plan = ? AND station = ?",
                                   (plan, station)).fetchone()
        else:
            row = self._db.execute("SELECT state FROM plan_state WHERE plan = ?", (plan,)).fetchone()
        return None if row is None else json.loads(row[0])

    # --- labels ------------------------------------------------------------------------------
    def add_label(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                  note: str = "", plan_item: int | None = None, warning: str | None = None,
                  plan_state: tuple[int, dict] | None = None, uid: str | None = None,
                  lease: Lease | None = None) -> int:
        """:meth:`add_trial` plus its contradiction ``warning`` and the plan state it leads to,
        in one transaction; returns the trial id once committed (see :meth:`record_label`)."""
        return self.record_label(codes, object=object, operator=operator, note=note,
                                 plan_item=plan_item, warning=warning, plan_state=plan_state,
                                 uid=uid, lease=lease)[0]

    def record_label(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                     note: str = "", plan_item: int | None = None, warning: str | None = None,
                     plan_state: tuple[int, dict] | None = None, uid: str | None = None,
                     lease: Lease | None = None, station: str | None = None,
                     recorded_at: str | None = None,
                     holder_token: str | None = None) -> tuple[int, int | None]:
        """Record a label once; returns (trial id, plan item it labels or ``None``).

        ``uid`` is the label's client-generated id: recording the same uid again (a commit
        retried after a dropped connection) returns the first row and writes nothing. With
        a ``lease`` the write is refused (:class:`LeaseLost`) unless this terminal still
        holds it. The plan item is linked only if no effective label has it and no other
        live station holds it, checked under the item's row lock: no item is labelled
        twice, and a label that lost its item is still recorded, unlinked.
        ``holder_token`` (a station's journal upload, which is not a lease check) is the
        lease token the item may be held under by the uploading station itself.
        """
        self._need_current()
        cj = self._codes_json(codes)
        uid = uid or uuid.uuid4().hex
        station = station if station is not None else ("" if lease is None else lease.station)
        with self._tx():
            if lease is not None:
                self._check_lease(lease)
            old = self._db.execute("SELECT id, plan_item FROM trials WHERE uid = ?",
                                   (uid,)).fetchone()
            if old is not None:
                return int(old[0]), None if old[1] is None else int(old[1])
            mine = holder_token or (None if lease is None else lease.token)
            item = None if plan_item is None else self._linkable(int(plan_item), mine)
            # trials before objects, as an import locks them: two writers never wait on
            # each other in opposite orders (PostgreSQL would abort one: a deadlock)
            tid = self._db.insert(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, plan_item, uid, "
                "station) VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (uid) DO NOTHING",
                (object, cj, operator, recorded_at or utc_now(), note, item, uid, station))
            if tid is None:  # the same uid committed by a concurrent retry
                row = self._db.execute("SELECT id, plan_item FROM trials WHERE uid = ?",
                                       (uid,)).fetchone()
                return int(row[0]), None if row[1] is None else int(row[1])
            self._ensure_object(object, codes)
            if warning:
                self._db.execute("INSERT INTO label_flags VALUES (?, ?)", (tid, warning))
            if item is not None:
                self._db.execute("UPDATE plan_items SET lease_token = NULL, lease_station = NULL, "
                                 "lease_expires = NULL WHERE id = ?", (item,))
            self._state_row(plan_state, self._state_key(lease))
        return int(tid), item

    def _linkable(self, item: int, token: str | None) -> int | None:
        """``item`` if a label may link it now (inside the write transaction, row locked):
        not done, and free or held under ``token`` or lapsed (see the leases' grace)."""
        row = self._db.execute(
            f"SELECT lease_token, {self._lapsed()} FROM plan_items WHERE id = ?"
            f"{self._db.lock}", (item,)).fetchone()
        if row is None:
            return None
        mine = token is not None and row[0] == token
        if row[0] is not None and not mine and not row[1]:
            return None  # another station holds it and is alive
        done = self._db.execute(f"SELECT 1 FROM trials t WHERE t.plan_item = ? AND {EFFECTIVE} "
                                "LIMIT 1", (item,)).fetchone()
        return None if done else item

    def retract_label(self, trial_id: int, *, reason: str = "", operator: str = "",
                      plan_state: tuple[int, dict] | None = None,
                      lease: Lease | None = None) -> None:
        """:meth:`retract` plus the plan state it leads to, in one transaction."""
        self._need_current()
        with self._tx():
            if lease is not None:
                self._check_lease(lease)
            self._retract(trial_id, reason, operator)
            self._state_row(plan_state, self._state_key(lease))

    def flag_label(self, trial_id: int, warning: str) -> None:
        """Attach (or replace) the warning mark of a trial (a correction keeps its mark)."""
        self._need_current()
        with self._tx():
            self._db.execute("INSERT INTO label_flags VALUES (?, ?) ON CONFLICT (trial) DO "
                             "UPDATE SET warning = excluded.warning", (trial_id, warning))

    # --- reads per label ---------------------------------------------------------------------
    def _flag_col(self) -> str:
        return ("NULL" if self.read_only_version == 1 else
                "(SELECT warning FROM label_flags f WHERE f.trial = t.id)")

    def _record(self, row) -> LabelRecord:
        return LabelRecord(self._decode(row[:6]), None if row[6] is None else int(row[6]),
                           None if row[7] is None else int(row[7]), bool(row[8]), row[9])

    def record(self, trial_id: int) -> LabelRecord:
        """Trial ``trial_id`` with its plan item, what it supersedes, retraction and warning."""
        row = self._db.execute(RECORD_SQL.format(flag=self._flag_col()) + "WHERE t.id = ?",
                               (trial_id,)).fetchone()
        if row is None:
            raise StoreError(f"no trial with id {trial_id}")
        return self._record(row)

    def latest_labels(self, n: int) -> list[LabelRecord]:
        """The ``n`` newest effective trials, newest first (cost independent of the store size:
        the primary key is walked backwards)."""
        rows = self._db.execute(RECORD_SQL.format(flag=self._flag_col()) + f"WHERE {EFFECTIVE} "
                                "ORDER BY t.id DESC LIMIT ?", (int(n),))
        return [self._record(r) for r in rows]

    def effective_counts(self) -> dict[tuple[str, tuple[int, ...]], int]:
        """(object, 0-based codes) → number of effective trials with them, grouped by the
        database (the TUI's start-up: a few distinct rows come back rather than every trial)."""
        names = self.schema.names
        out: Counter = Counter()
        for obj, codes, n in self._db.execute(
                f"SELECT t.object, t.codes, COUNT(*) FROM trials t WHERE {EFFECTIVE} "
                "GROUP BY t.object, t.codes"):
            d = json.loads(codes)
            out[(obj, tuple(int(d[v]) - 1 for v in names))] += int(n)
        return dict(out)

    def last_label_by(self, operator: str, *, below: int | None = None) -> int | None:
        """Id of the newest effective trial recorded by ``operator`` (below id ``below``)."""
        row = self._db.execute(
            f"SELECT t.id FROM trials t WHERE t.operator = ? AND t.id < ? AND {EFFECTIVE} "
            "ORDER BY t.id DESC LIMIT 1",
            (operator, (1 << 62) if below is None else int(below))).fetchone()
        return None if row is None else int(row[0])

    def station_counts(self) -> dict[str, int]:
        """Effective labels per station (``''``: imports and single-station labels)."""
        return {str(s): int(n) for s, n in self._db.execute(
            f"SELECT t.station, COUNT(*) FROM trials t WHERE {EFFECTIVE} GROUP BY t.station")}

