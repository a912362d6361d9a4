"""Leases in the store itself: who may write, and which plan item each station holds.

One mechanism for both cases:

* **Writer lease** (table ``stations``): :meth:`LeasesMixin.claim` takes a row keyed ``*``
  on a SQLite store (one writer per store) or by the station's name on PostgreSQL. A live
  lease of another terminal refuses the claim with who holds it since when, unless
  ``take_over``; the taken-over terminal's next write or heartbeat raises
  :class:`LeaseLost`. A heartbeat moves ``expires`` on; a killed terminal's lease lapses
  after ``ttl`` seconds and the next claim succeeds without ``take_over``.
* **Item leases** (columns ``plan_items.lease_*``): :meth:`LeasesMixin.lease_items` takes the
  first ``n`` free items of a preference list under ``SELECT … FOR UPDATE SKIP LOCKED``, so
  two stations are never offered the same item; the station labels the first and holds the
  others *ahead* (:data:`AHEAD`): while the database is away it offers only what it holds,
  so offline stations never label each other's items. A label releases its item in the
  transaction that records it; the heartbeat extends every item the station holds; a dead
  station's items lapse with its lease; a station that starts again under its name
  inherits the items its dead predecessor held (its journal links to them).
* **After a server restart** the lease clock ran on while nobody could heartbeat: the item
  lease of a station that has not heartbeated since the restart does not lapse before
  :data:`RESTART_GRACE` seconds after the server started, so the stations reconnect and
  upload what they labelled offline before anyone else may take it.

Times are the database's clock (seconds since the epoch), so the stations' clocks do not
matter.
"""

from __future__ import annotations

import os
import uuid
from typing import Sequence

from graspaff.errors import LeaseLost, StoreError
from graspaff.store.records import EFFECTIVE, Lease, StationInfo, utc_now

__all__ = ["AHEAD", "DEFAULT_TTL", "LeasesMixin", "RESTART_GRACE"]

DEFAULT_TTL = 15.0  # seconds a lease outlives its last heartbeat
AHEAD = 3           # plan items a station holds: the one on screen and two ahead
RESTART_GRACE = 20.0  # seconds after a server (re)start before an unrenewed item lease lapses


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host. A killed process that its parent has not
    reaped yet (a zombie: a TUI SIGKILLed inside tmux, say) still answers ``kill(pid, 0)``
    but will never write again, so it counts as dead."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists (another user's process)
        pass
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):   # no /proc (not Linux): trust kill()
        return True


class LeasesMixin:
    """Writer and plan-item leases (see the module)."""

    def _lease_key(self, station: str) -> str:
        return station if self.multi_station else "*"

    def claim(self, station: str = "", holder: str = "", *, take_over: bool = False,
              ttl: float = DEFAULT_TTL, host: str = "", pid: int = 0) -> Lease:
        """Take the writer lease of this store (SQLite) or of ``station`` (PostgreSQL).

        Raises :class:`StoreError` naming the holder and since when if another terminal's
        lease is live, unless ``take_over``. A lease whose holder ran on this ``host`` in a
        process that no longer exists is dead at once (a SIGKILLed TUI restarted at once
        resumes without waiting for the ttl)."""
        self._need_current()
        if self.multi_station and not station.strip():
            raise StoreError(f"{self.path}: a shared store needs a station name (--station NAME)")
        key = self._lease_key(station)
        with self._tx():
            self._db.execute("INSERT INTO stations (name, token, holder, since, heartbeat, "
                             "expires) VALUES (?, '', '', '', 0, 0) ON CONFLICT DO NOTHING", (key,))
            row = self._db.execute(
                f"SELECT token, holder, since, expires > {self._db.now}, {self._db.now} - heartbeat, "
                f"host, pid FROM stations WHERE name = ?{self._db.lock}", (key,)).fetchone()
            dead = bool(host) and row[5] == host and int(row[6]) != pid and not _alive(int(row[6]))
            if row[0] and row[3] and not take_over and not dead:
                what = "this store" if key == "*" else f"station {key!r}"
                raise StoreError(f"{self.path}: {what} is in use by {row[1]} since {row[2][:19]} "
                                 f"UTC (heartbeat {max(0.0, float(row[4])):.0f} s ago); start "
                                 f"with --take-over to take it over (the other terminal then "
                                 f"stops taking labels)")
            token, since = uuid.uuid4().hex, utc_now()
            self._db.execute(
                f"UPDATE stations SET token = ?, holder = ?, since = ?, heartbeat = {self._db.now}, "
                f"expires = {self._db.now} + ?, host = ?, pid = ? WHERE name = ?",
                (token, holder, since, float(ttl), host, int(pid), key))
            if row[0] and self.multi_station:
                # the station's items pass to its new lease (a restarted station labels
                # what it held, and its journal of them links); a SQLite store has one
                # writer and no item leases to pass on
                self._db.execute(f"UPDATE plan_items SET lease_token = ?, lease_expires = "
                                 f"{self._db.now} + ? WHERE lease_token = ?",
                                 (token, float(ttl), row[0]))
        return Lease(key, station, token, holder, since)

    def _lost(self, lease: Lease) -> LeaseLost:
        row = self._db.execute("SELECT token, holder, since FROM stations WHERE name = ?",
                               (lease.key,)).fetchone()
        if row is None or not row[0]:
            return LeaseLost("this terminal's lease was released elsewhere: labels are not "
                             "recorded here any more (restart to claim it again)")
        return LeaseLost(f"taken over by {row[1]} at {row[2][:19]} UTC: this terminal no longer "
                         f"records labels")

    def _check_lease(self, lease: Lease) -> None:
        """Inside a write transaction: raise :class:`LeaseLost` unless ``lease`` is still
        ours (locks the row against a concurrent take-over until the write commits)."""
        lock = " FOR SHARE" if self.multi_station else ""
        row = self._db.execute(f"SELECT token FROM stations WHERE name = ?{lock}",
                               (lease.key,)).fetchone()
        if row is None or row[0] != lease.token:
            raise self._lost(lease)

    def heartbeat(self, lease: Lease, ttl: float = DEFAULT_TTL) -> None:
        """Extend ``lease`` and the plan item it holds; :class:`LeaseLost` if taken over."""
        with self._tx():
            n = self._db.execute(
                f"UPDATE stations SET heartbeat = {self._db.now}, expires = {self._db.now} + ? "
                "WHERE name = ? AND token = ?", (float(ttl), lease.key, lease.token)).rowcount
            if n != 1:
                raise self._lost(lease)
            self._db.execute(f"UPDATE plan_items SET lease_expires = {self._db.now} + ? "
                             "WHERE lease_token = ?", (float(ttl), lease.token))

    def release(self, lease: Lease) -> None:
        """Give ``lease`` and its plan item back (at a clean exit)."""
        with self._tx():
            self._db.execute("UPDATE stations SET token = '', expires = 0 WHERE name = ? AND "
                             "token = ?", (lease.key, lease.token))
            self._db.execute("UPDATE plan_items SET lease_token = NULL, lease_station = NULL, "
                             "lease_expires = NULL WHERE lease_token = ?", (lease.token,))

    def holder(self, station: str = "") -> tuple[str, str, bool] | None:
        """(holder, since, alive) of the writer lease, or ``None`` when nobody ever held it."""
        row = self._db.execute(f"SELECT holder, since, token <> '' AND expires > {self._db.now} "
                               "FROM stations WHERE name = ?", (self._lease_key(station),)).fetchone()
        return None if row is None or not row[0] else (row[0], row[1], bool(row[2]))

    def _lapsed(self) -> str:
        """SQL on a ``plan_items`` row: its item lease has lapsed — the expiry passed, and
        either the server has been up :data:`RESTART_GRACE` seconds or the holder renewed
        a lease since the server started (one that did not get the grace to reconnect)."""
        now, up = self._db.now, self._db.up_since
        return (f"(lease_expires < {now} AND ({up} < {now} - {RESTART_GRACE!r} OR EXISTS ("
                f"SELECT 1 FROM stations s WHERE s.token = lease_token AND s.heartbeat > {up})))")

    def lease_item(self, plan: int, lease: Lease, preferred: Sequence[int],
                   ttl: float = DEFAULT_TTL) -> int | None:
        """Lease the first of ``preferred`` (item ids, best first) that is pending and not
        held by another live station; this station's other item leases are released.
        Returns the item, or ``None`` when none of them is free."""
        got = self.lease_items(plan, lease, preferred, 1, ttl)
        return got[0] if got else None

    def lease_items(self, plan: int, lease: Lease, preferred: Sequence[int], n: int = AHEAD,
                    ttl: float = DEFAULT_TTL) -> list[int]:
        """Hold the first ``n`` of ``preferred`` (item ids, best first) that are pending and
        not held by another live station (those this station holds already count as free);
        the station's other item leases are released. Returns the items held, best first
        (the first is the one to label now; the others are what it may label offline)."""
        ids = [int(i) for i in preferred][:64]
        now = self._db.now
        with self._tx():
            self._check_lease(lease)
            held = {int(r[0]) for r in self._db.execute(
                "SELECT id FROM plan_items WHERE lease_token = ?", (lease.token,))}
            if not ids:
                self._release_items(lease, held)
                return []
            marks = ", ".join("?" * len(ids))
            order = "CASE id " + " ".join(f"WHEN ? THEN {k}" for k in range(len(ids))) + " END"
            free = (f"(lease_token IS NULL OR lease_token = ? OR {self._lapsed()}) AND NOT "
                    f"EXISTS (SELECT 1 FROM trials t WHERE t.plan_item = p.id AND {EFFECTIVE})")
            picks: list[int] = []
            passed: set[int] = set()
            while len(picks) < n and len(passed) < len(ids):
                # The queue pattern: the best free row, skipping rows another station is
                # locking right now (never waiting for them), and only that row locked.
                skip = "".join(f" AND id <> {int(i)}" for i in passed)
                row = self._db.execute(
                    f"SELECT id FROM plan_items p WHERE plan = ? AND id IN ({marks}) AND {free}"
                    f"{skip} ORDER BY {order} LIMIT 1{self._db.skip_locked}",
                    (plan, *ids, lease.token, *ids)).fetchone()
                if row is None:
                    break
                # A fresh read after the lock: a lease or label committed meanwhile is seen.
                if self._db.execute(f"SELECT 1 FROM plan_items p WHERE id = ? AND {free}",
                                    (int(row[0]), lease.token)).fetchone():
                    picks.append(int(row[0]))
                passed.add(int(row[0]))
            self._release_items(lease, held - set(picks))
            for pick in picks:
                self._db.execute(f"UPDATE plan_items SET lease_token = ?, lease_station = ?, "
                                 f"lease_expires = {now} + ? WHERE id = ?",
                                 (lease.token, lease.station, float(ttl), pick))
        return picks

    def _release_items(self, lease: Lease, items) -> None:
        for item in sorted(items):
            self._db.execute("UPDATE plan_items SET lease_token = NULL, lease_station = NULL, "
                             "lease_expires = NULL WHERE id = ? AND lease_token = ?",
                             (int(item), lease.token))

    def release_item(self, lease: Lease) -> None:
        """Give back the plan item ``lease`` holds (the station moved off the plan)."""
        with self._tx():
            self._db.execute("UPDATE plan_items SET lease_token = NULL, lease_station = NULL, "
                             "lease_expires = NULL WHERE lease_token = ?", (lease.token,))

    def leased_items(self, plan: int) -> dict[int, str]:
        """Items of ``plan`` held by a live lease now: item id → station (the first, best
        item of a station that holds several)."""
        out: dict[int, str] = {}
        for i, s in self._db.execute(
                f"SELECT id, lease_station FROM plan_items WHERE plan = ? AND lease_token IS NOT "
                f"NULL AND NOT {self._lapsed()} ORDER BY position DESC", (plan,)):
            out[int(i)] = str(s)
        return out

    def stations_overview(self, plan: int) -> list[StationInfo]:
        """Every station that ever held a lease: holder, since, alive, held item, and its
        effective labels of ``plan`` (cost in proportion to the plan, not the store)."""
        counts = {str(s): int(n) for s, n in self._db.execute(
            "SELECT t.station, COUNT(*) FROM trials t JOIN plan_items p ON t.plan_item = p.id "
            f"WHERE p.plan = ? AND {EFFECTIVE} GROUP BY t.station", (plan,))}
        held = {s: i for i, s in self.leased_items(plan).items()}
        out = []
        for name, holder, since, alive in self._db.execute(
                f"SELECT name, holder, since, token <> '' AND expires > {self._db.now} FROM stations "
                "WHERE holder <> '' ORDER BY name"):
            station = "" if name == "*" else name
            out.append(StationInfo(station, holder, since, bool(alive), held.get(station),
                                   counts.get(station, 0)))
        return out
