"""The store's writes of trials: add, import (idempotent by trial id), retract, correct.

A label is never edited or deleted: undo writes a retraction, a correction writes a
retraction and a new trial that ``supersedes`` the old one, both in one transaction. Every
write is its own committed transaction, so once a call returns the label is on disk; a
batch (:meth:`~TrialWritesMixin.add_trials`, :meth:`~TrialWritesMixin.import_trials`, a
CSV) is all or nothing. Part of :class:`graspaff.store.TrialStore`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable, Sequence

from graspaff.errors import StoreError
from graspaff.store.records import ImportResult, utc_now
from graspaff.trials import Trial, read_trials_csv

__all__ = ["TrialWritesMixin"]


class TrialWritesMixin:
    """Trials in: codes checked against the schema, objects recorded on first sight."""

    def _codes_json(self, codes: Sequence[int]) -> str:
        if len(codes) != self.schema.n:
            raise StoreError(f"a trial needs {self.schema.n} codes ({', '.join(self.schema.names)}), "
                             f"got {len(codes)}")
        for v, c in zip(self.schema.variables, codes):
            if not (0 <= int(c) < v.card):
                raise StoreError(f"code {c} out of range for {v.name}: 0..{v.card - 1} (0-based)")
        return json.dumps({v.name: int(c) + 1 for v, c in zip(self.schema.variables, codes)})

    def _measured_json(self, values: Sequence, codes: Sequence[int]) -> str | None:
        """The raw values of the measured variables as stored (``None``: the trial has none).
        Each must bin to the code stored beside it (the schema's cut points): a value and a
        code that disagree would teach the learner one thing and the store another."""
        if not values:
            return None
        if len(values) != self.schema.n:
            raise StoreError(f"a trial's values need {self.schema.n} entries (None where not "
                             f"measured), got {len(values)}")
        out = {}
        for i, (v, x) in enumerate(zip(self.schema.variables, values)):
            if x is None:
                continue
            if v.measure is None:
                raise StoreError(f"{v.name} is not a measured variable; its value must be None")
            code = v.bin(float(x))
            if code is None or code != int(codes[i]):
                raise StoreError(f"{v.name} = {x!r} {v.measure.unit} bins to "
                                 f"{'unknown' if code is None else code + 1}, but the trial's "
                                 f"code is {int(codes[i]) + 1}")
            out[v.name] = float(x)
        return json.dumps(out) if out else None

    def _ensure_object(self, name: str, codes: Sequence[int]) -> None:
        if not name:
            return
        feats = json.dumps([int(codes[i]) + 1 for i in self.schema.object_vars])
        self._db.execute("INSERT INTO objects VALUES (?, ?, ?) ON CONFLICT DO NOTHING",
                         (name, feats, utc_now()))

    def add_trial(self, codes: Sequence[int], *, object: str = "", operator: str = "",
                  note: str = "", plan_item: int | None = None,
                  recorded_at: str | None = None, values: Sequence = ()) -> int:
        """Record one labelled trial (0-based codes in schema order); returns its id.
        ``values``: raw measurements per variable (``None`` where none), see :class:`Trial`.

        When this returns, the row is committed: it survives a crash.
        """
        cj = self._codes_json(codes)
        mj = self._measured_json(values, codes)
        with self._tx():  # trials before objects (see record_label)
            tid = self._db.insert(
                "INSERT INTO trials (object, codes, operator, recorded_at, note, plan_item, "
                "measured) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (object, cj, operator, recorded_at or utc_now(), note, plan_item, mj))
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
        mj = self._measured_json(t.values, t.codes)
        if trial_id is None and self.url:
            trial_id = self._top + 1
        if trial_id is None:
            self._db.insert("INSERT INTO trials (object, codes, operator, recorded_at, note, "
                            "measured) VALUES (?, ?, ?, ?, ?, ?)",
                            (t.object, cj, t.operator, t.recorded_at or utc_now(), t.note, mj))
            return
        self._db.execute("INSERT INTO trials (id, object, codes, operator, recorded_at, note, "
                         "measured) VALUES (?, ?, ?, ?, ?, ?, ?)",
                         (trial_id, t.object, cj, t.operator, t.recorded_at or utc_now(), t.note,
                          mj))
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
                    old = self._db.execute("SELECT object, codes, measured FROM trials WHERE id=?",
                                           (t.trial_id,)).fetchone()
                    if old is not None:
                        mj = self._measured_json(t.values, t.codes)
                        same_values = (json.loads(old[2]) if old[2] else None) == (
                            json.loads(mj) if mj else None)
                        if old[0] == t.object and json.loads(old[1]) == json.loads(cj) and same_values:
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

    def import_csv(self, path: str | Path, *, keep_ids: bool = False) -> int:
        """Validate a whole trial CSV, then insert it in one transaction."""
        return self.add_trials(read_trials_csv(path, self.schema), keep_ids=keep_ids)
