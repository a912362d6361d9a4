"""The store's reads of trials: the effective ones (what the compiler learns from), every
row, the rows after an id (what a follower reads per label), counts, objects, a change
number to poll, and the CSV export. Part of :class:`graspaff.store.TrialStore`.
"""

from __future__ import annotations

import json
from pathlib import Path

from graspaff.trials import Trial, write_trials_csv

__all__ = ["TrialReadsMixin"]


class TrialReadsMixin:
    """Trials out, decoded to 0-based codes in schema order."""

    def _decode(self, row) -> Trial:
        tid, obj, codes, operator, recorded_at, note = row[:6]
        measured = row[6] if len(row) > 6 else None
        d = json.loads(codes)
        values: tuple = ()
        if measured:  # the raw values of measured variables (store version 4)
            m = json.loads(measured)
            values = tuple(None if m.get(n) is None else float(m[n]) for n in self.schema.names)
        return Trial(codes=tuple(int(d[n]) - 1 for n in self.schema.names), object=obj,
                     trial_id=int(tid), operator=operator, recorded_at=recorded_at, note=note,
                     values=values)

    def _measured_col(self) -> str:
        """The raw values' column; NULL for an older store read without migrating it."""
        ro = self.read_only_version
        return "measured" if ro is None or ro >= 4 else "NULL"

    def effective_trials(self) -> list[Trial]:
        """Trials that count: every trial without a retraction, in id order."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note, " + self._measured_col() + " FROM trials "
            "WHERE id NOT IN (SELECT trial FROM retractions) ORDER BY id")
        return [self._decode(r) for r in rows]

    def all_trials(self) -> list[Trial]:
        """Every trial row, retracted ones included, in id order."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note, " + self._measured_col() + " FROM trials ORDER BY id")
        return [self._decode(r) for r in rows]

    def trials_after(self, trial_id: int) -> list[Trial]:
        """Every trial row with an id above ``trial_id`` (retracted ones included), in id
        order: what a follower reads per label instead of the whole store."""
        rows = self._db.execute(
            "SELECT id, object, codes, operator, recorded_at, note, " + self._measured_col() + " FROM trials WHERE id > ? "
            "ORDER BY id", (int(trial_id),))
        return [self._decode(r) for r in rows]

    def data_version(self) -> int:
        """A number that changes whenever a label, retraction or correction is committed,
        so a follower can poll it cheaply instead of re-reading the trials: SQLite's
        ``PRAGMA data_version`` (other connections' commits); on PostgreSQL the newest
        trial id, the trial count and the retraction count, folded into one int (the count:
        a lower id committed after a higher one leaves the newest id as it was)."""
        if self.url is None:
            return int(self._db.execute("PRAGMA data_version").fetchone()[0])
        top, n, gone = self._db.execute(
            "SELECT (SELECT COALESCE(MAX(id), 0) FROM trials), (SELECT COUNT(*) FROM trials), "
            "(SELECT COUNT(*) FROM retractions)").fetchone()
        return hash((int(top), int(n), int(gone)))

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

    def export_csv(self, path: str | Path, *, include_retracted: bool = False,
                   names: bool = False) -> int:
        """Atomically write the (effective) trials as CSV; returns the row count. A measured
        variable's column holds the raw value (or the state where the trial had none) and
        ``<name>_code`` beside it the code stored with it."""
        trials = self.all_trials() if include_retracted else self.effective_trials()
        write_trials_csv(path, trials, self.schema, names=names,
                         extra=("trial", "object", "operator", "recorded_at", "note"))
        return len(trials)
