"""A station's local journal: labels taken while the shared database is unreachable.

One small SQLite file per station (WAL, synchronous FULL), so a label the operator
confirmed during an outage survives a crash of the station too. Each row is a label with its
client-generated uid; :meth:`Journal.upload` records the rows in the store in order with
:meth:`TrialStore.record_label` (which skips a uid it already has) and deletes each row only
after the store committed it: a crash between the two uploads the row again, and the uid
makes that a no-op. So every journaled label arrives exactly once.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Callable

from graspaff.errors import StoreError

__all__ = ["Journal"]


class Journal:
    """Pending labels of one station (see the module)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None,
                                       check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("CREATE TABLE IF NOT EXISTS pending (seq INTEGER PRIMARY KEY, "
                             "uid TEXT NOT NULL UNIQUE, label TEXT NOT NULL)")
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: the station's journal cannot be used ({exc})") from None

    def add(self, uid: str, label: dict) -> int:
        """Journal one label (JSON-able ``label``: codes, object, operator, note, plan_item,
        warning, station, recorded_at); committed on return. Returns its sequence number."""
        try:
            cur = self._db.execute("INSERT INTO pending (uid, label) VALUES (?, ?)",
                                   (uid, json.dumps(label, sort_keys=True)))
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: the label could not be journaled ({exc})") from None
        return int(cur.lastrowid)

    def pending(self) -> list[tuple[int, str, dict]]:
        """(seq, uid, label) of every label not yet uploaded, oldest first."""
        return [(int(s), u, json.loads(lab)) for s, u, lab in
                self._db.execute("SELECT seq, uid, label FROM pending ORDER BY seq")]

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM pending").fetchone()[0])

    def upload(self, store, on_row: Callable[[int, int, int | None, dict], None] | None = None,
               *, holder_token: str | None = None) -> int:
        """Record every pending label in ``store``, oldest first; returns how many went up.

        Stops at the first failure (the exception propagates: :class:`StoreUnavailable`
        when the database went away again); what was uploaded before stays uploaded.
        A label links its plan item only if nobody labelled it first and no other live
        station holds it (``holder_token``: the uploading station's own lease, under which
        it held the items it labelled offline); otherwise it is kept as an extra trial,
        unlinked — never linked twice. ``on_row(seq, trial id, linked plan item or None,
        label)`` is called after each row is committed."""
        n = 0
        for seq, uid, lab in self.pending():
            tid, item = store.record_label(
                lab["codes"], object=lab.get("object", ""), operator=lab.get("operator", ""),
                note=lab.get("note", ""), plan_item=lab.get("plan_item"),
                warning=lab.get("warning"), uid=uid, station=lab.get("station", ""),
                recorded_at=lab.get("recorded_at"), holder_token=holder_token)
            self._db.execute("DELETE FROM pending WHERE seq = ?", (seq,))
            n += 1
            if on_row is not None:
                on_row(seq, tid, item, lab)
        return n

    def close(self) -> None:
        self._db.close()
