"""This terminal as a writer of the store: its lease, its plan-item lease, its journal.

* **One writer per store / per station.** :class:`Station` claims the store's writer lease
  (SQLite: the whole store; PostgreSQL: the station's name) when it starts; a live lease
  of another terminal refuses the start with who holds it since when, unless ``take_over``.
  Every label, undo and plan-state write checks the lease in its own transaction, so a
  terminal that was taken over records nothing more and says so (:attr:`lost`).
* **Heartbeat.** :meth:`tick` (called every second or so by the UI) renews the lease every
  ``beat`` seconds; a killed terminal's lease lapses after ``ttl`` and the next start
  needs no ``--take-over``.
* **Plan items** (shared stores): :meth:`take_item` leases the first ``ahead`` free items of
  the session's preference list (:data:`~graspaff.store.leases.AHEAD` = 3: the item on
  screen and two ahead), so no item is offered to two stations at once — offline neither.
* **Outages** (shared stores with a journal): a label the database cannot take goes into
  the local journal (:class:`graspaff.store.journal.Journal`) under its uid and counts as
  recorded. Offline, the station offers only the items it holds; once they are labelled it
  says so and waits (:attr:`waiting`), rather than label an item another station holds.
  :meth:`tick` uploads the journal exactly once when the database is back; a journaled
  label whose item somebody else labelled meanwhile (its lease had lapsed) is kept as an
  extra trial, unlinked, and :attr:`unlinked` / the tick's line say which.

Plain Python, no Textual; the session and the tests drive it.
"""

from __future__ import annotations

import time
import uuid
from typing import Callable, Sequence

from graspaff.errors import LeaseLost, StoreError, StoreUnavailable
from graspaff.store import StationInfo, TrialStore, utc_now
from graspaff.store.journal import Journal
from graspaff.store.leases import AHEAD, DEFAULT_TTL

__all__ = ["Station", "Unlinked"]


class Unlinked:
    """A journaled label kept as an extra trial on upload: its plan item was labelled by
    another station meanwhile (or is held by one)."""

    __slots__ = ("trial_id", "item", "object")

    def __init__(self, trial_id: int, item: int, object: str):
        self.trial_id, self.item, self.object = trial_id, item, object

    def __repr__(self) -> str:
        return f"#{self.trial_id} ({self.object}, plan item {self.item})"


class Station:
    """The lease, heartbeat and journal of one terminal (see the module)."""

    def __init__(self, store: TrialStore, *, name: str = "", holder: str = "",
                 take_over: bool = False, journal: str | None = None,
                 ttl: float = DEFAULT_TTL, beat: float | None = None,
                 clock: Callable[[], float] = time.monotonic, host: str = "", pid: int = 0,
                 ahead: int = AHEAD):
        self.store, self.name, self.ttl = store, name.strip(), float(ttl)
        self.beat = float(beat if beat is not None else ttl / 5)
        self.clock = clock
        self.lease = store.claim(self.name, holder, take_over=take_over, ttl=self.ttl,
                                 host=host, pid=pid)
        self.journal = Journal(journal) if journal else None
        self.offline: str | None = None   # why the database is unreachable now
        self.lost: str | None = None      # why this terminal no longer holds its lease
        self.recorded = 0                 # labels acknowledged here (store or journal)
        self.uploaded = 0                 # journaled labels uploaded so far
        self.item: int | None = None      # plan item leased now (shared stores)
        self.ahead = max(1, int(ahead))
        self.held: list[int] = []         # items this station holds, best first (shared)
        self.unlinked: list[Unlinked] = []  # journaled labels kept unlinked on upload
        self.reconnects = 0               # outages ended (the session re-reads the store)
        self.beats = 0                    # heartbeats that reached the database
        self.next_uid = uuid.uuid4().hex  # the id the next label will carry
        self.resolved: dict[int, int] = {}  # journal id (negative) → trial id once uploaded
        self._next_beat = clock() + self.beat
        if self.journal is not None and len(self.journal):
            self._upload()  # labels journaled before a crash of this station

    @property
    def shared(self) -> bool:
        """Several stations on one store (PostgreSQL): plan items are leased."""
        return self.store.multi_station

    @property
    def state_key(self) -> str:
        """Whose resume point the session reads and writes ('' on a single-station store)."""
        return self.name if self.shared else ""

    # --- writing -------------------------------------------------------------------------
    def record(self, codes: Sequence[int], *, object: str, operator: str, note: str,
               plan_item: int | None, warning: str | None,
               plan_state: tuple[int, dict] | None) -> tuple[int, int | None]:
        """Record a label under this terminal's lease; (trial id, linked plan item).

        While the database is unreachable (and a journal is set) the label is journaled
        and its id is negative (``-seq``) until it is uploaded."""
        if self.lost:
            raise LeaseLost(self.lost)
        uid, self.next_uid = self.next_uid, uuid.uuid4().hex
        if self.offline is None:
            try:
                tid, item = self.store.record_label(
                    codes, object=object, operator=operator, note=note, plan_item=plan_item,
                    warning=warning, plan_state=plan_state, uid=uid, lease=self.lease)
            except LeaseLost as exc:
                self.lost = str(exc)
                raise
            except StoreUnavailable as exc:
                if self.journal is None:
                    raise
                self.offline = str(exc)
            else:
                self.recorded += 1
                if item is not None and item == self.item:
                    self.item = None
                self._drop_held(plan_item)
                return tid, item
        seq = self.journal.add(uid, {"codes": [int(c) for c in codes], "object": object,
                                     "operator": operator, "note": note, "plan_item": plan_item,
                                     "warning": warning, "station": self.name,
                                     "recorded_at": utc_now()})
        self.recorded += 1
        self._drop_held(plan_item)
        return -seq, plan_item

    def _drop_held(self, item: int | None) -> None:
        if item is not None and item in self.held:
            self.held.remove(item)
        if item is not None and item == self.item:
            self.item = None

    def writable(self, what: str) -> None:
        """Raise :class:`StoreError` if ``what`` (undo, a note, …) cannot be written now."""
        if self.lost:
            raise LeaseLost(self.lost)
        if self.offline:
            raise StoreUnavailable(f"the database is unreachable: {what} waits until it is back "
                                   f"(labels are journaled meanwhile)")

    def resolve(self, tid: int) -> int:
        """The store's id of a label (a journaled label's once it was uploaded)."""
        return self.resolved.get(tid, tid)

    # --- plan items ----------------------------------------------------------------------
    def take_item(self, plan: int, preferred: Sequence[int]) -> int | None:
        """The first of ``preferred`` this station may offer. On a shared store: leased,
        with ``ahead - 1`` more held behind it; while the database is away, only an item
        it holds (``None`` once they are all labelled: :attr:`waiting`)."""
        if not self.shared or self.lost:
            return preferred[0] if preferred else None
        if not self.offline:
            try:
                self.held = self.store.lease_items(plan, self.lease, preferred, self.ahead,
                                                   self.ttl)
                self.item = self.held[0] if self.held else None
                return self.item
            except LeaseLost as exc:
                self.lost = str(exc)
                return None
            except StoreUnavailable as exc:
                self.offline = str(exc)
        pending = set(preferred)
        self.held = [i for i in self.held if i in pending]
        order = {i: k for k, i in enumerate(preferred)}
        self.item = min(self.held, key=order.__getitem__) if self.held else None
        return self.item

    @property
    def waiting(self) -> bool:
        """Offline on a shared store with every item it held labelled: it waits for the
        database rather than label what other stations hold."""
        return bool(self.shared and self.offline and not self.held)

    # --- heartbeat -------------------------------------------------------------------------
    def tick(self, force: bool = False) -> str | None:
        """Renew the lease when due, notice an outage or its end, upload the journal.
        Returns a line for the operator when something changed, else ``None``."""
        now = self.clock()
        if self.lost or (now < self._next_beat and not force):
            return None
        self._next_beat = now + self.beat
        try:
            self.store.heartbeat(self.lease, self.ttl)
            self.beats += 1
        except LeaseLost as exc:
            self.lost = str(exc)
            return self.lost
        except StoreUnavailable as exc:
            was, self.offline = self.offline, str(exc)
            return None if was else self.status()
        said = []
        if self.offline:
            self.offline = None
            self.reconnects += 1
            said.append("the database is back")
        if self.journal is not None and len(self.journal):
            before = len(self.unlinked)
            n = self._upload()
            if n:
                said.append(f"uploaded {n} journaled label{'s' * (n != 1)}")
            kept = self.unlinked[before:]
            if kept:
                said.append(f"{len(kept)} kept as extra trial{'s' * (len(kept) != 1)}, not "
                            f"linked (another station labelled the item first): "
                            + ", ".join(map(repr, kept)))
        return "; ".join(said) or None

    def _upload(self) -> int:
        def done(seq: int, tid: int, item: int | None, lab: dict) -> None:
            self.resolved[-seq] = tid
            meant = lab.get("plan_item")
            if meant is not None and item is None:
                self.unlinked.append(Unlinked(tid, int(meant), lab.get("object", "")))
        try:
            n = self.journal.upload(self.store, done, holder_token=self.lease.token)
        except StoreUnavailable as exc:
            self.offline = str(exc)
            return 0
        self.uploaded += n
        return n

    def status(self) -> str:
        """One line for the screen: whose lease, journal, outage, take-over."""
        if self.lost:
            return f"NOT RECORDING: {self.lost}"
        if self.offline:
            n = len(self.journal) if self.journal is not None else 0
            text = (f"DATABASE UNREACHABLE: labels go to the local journal ({n} waiting), "
                    f"uploaded once it is back")
            if self.shared and self.held:
                text += (f"; offering only the {len(self.held)} item"
                         f"{'s' * (len(self.held) != 1)} this station holds")
            elif self.shared:
                text += ("; the items this station held are labelled: waiting for the "
                         "database (the others hold the rest)")
            return text
        if not self.shared:
            return "this terminal holds the store's writer lease"
        return f"station {self.name} holds its lease" + (
            f" · plan item {self.item} leased" if self.shared and self.item is not None else "") + (
            f" (+{len(self.held) - 1} ahead)" if self.shared and len(self.held) > 1 else "")

    def overview(self, plan: int) -> list[StationInfo]:
        """Every station of the store (empty while the database is away)."""
        if self.offline:
            return []
        try:
            return self.store.stations_overview(plan)
        except StoreUnavailable as exc:
            self.offline = str(exc)
            return []

    def close(self) -> None:
        """Give the lease back (a clean exit); the journal keeps what is not uploaded."""
        if not self.lost and not self.offline:
            try:
                self.store.release(self.lease)
            except StoreError:
                pass  # unreachable now: the lease lapses by itself
        if self.journal is not None:
            self.journal.close()
