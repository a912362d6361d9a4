"""The session's side of a station (:mod:`graspaff.tui.station`): the lease, the shared
plan, outages. After every reconnect and journal upload the progress, counts and latest
labels are the store's again; offline, the screen says when this station's held items are
labelled and it waits. Part of :class:`graspaff.tui.session.Session`."""

from __future__ import annotations

from graspaff.errors import StoreError

__all__ = ["SharedStore"]


class SharedStore:
    """Station, heartbeat and shared-plan methods of :class:`~graspaff.tui.session.Session`."""

    @property
    def _state_key(self) -> str:
        return self.station.state_key if self.station is not None else ""

    @property
    def _shared(self) -> bool:
        return self.station is not None and self.station.shared

    @property
    def _lease(self):
        return None if self.station is None else self.station.lease

    def tick(self) -> str | None:
        """Heartbeat of the station (call about once a second): renews the lease, uploads
        the journal when the database is back, and on a shared store re-reads which items
        the other stations have done. Returns a line for the operator, or ``None``."""
        if self.station is None:
            return None
        st = self.station
        seen = (st.reconnects, st.uploaded)
        said = st.tick()
        if st.offline or st.lost:
            return said
        if seen != (st.reconnects, st.uploaded) or self._synced is None:
            # an outage ended or journaled labels went up: progress and counts are the
            # store's again (a journaled label kept unlinked no longer counts as done)
            try:
                self._resync()
            except StoreError:
                return said
        if self._shared and st.beats != self._beats:
            self._beats = st.beats
            try:
                self._refresh_done()
                self.stations = self.store.stations_overview(self.plan.id)
            except StoreError:
                return said
            cur = self.current
            if cur is None or (cur.plan_item is not None and cur.plan_item in self.done
                               and self.done[cur.plan_item] >= 0 and self.mode == "plan"):
                # waiting for items the others held, or ours was labelled elsewhere
                self._set_current(self._choose(), "an item became free")
        return said

    def _journaled(self) -> list[dict]:
        """Labels of this station still in its journal (not in the store yet)."""
        j = None if self.station is None else self.station.journal
        return [] if j is None else [lab for _, _, lab in j.pending()]

    def _refresh_done(self) -> None:
        """Done items as the store has them (other stations' labels), plus ours that are
        still in the journal (an uploaded one counts only as the store linked it)."""
        fresh = self.store.done_items(self.plan.id)
        waiting = {int(lab["plan_item"]) for lab in self._journaled()
                   if lab.get("plan_item") is not None}
        mine = {i: t for i, t in self.done.items() if t < 0 and i in waiting}
        self.done = {**fresh, **mine}

    def _resync(self) -> None:
        """Re-read plan progress, counts and the latest labels from the store (after a
        reconnect or an upload), plus what is still journaled here."""
        self._refresh_done()
        self.counts.load(self.store)
        for lab in self._journaled():
            self.counts.add(lab.get("object", ""), tuple(lab["codes"]), +1)
        self.refresh_latest()
        self._synced = self.station.reconnects, self.station.uploaded

    def idle_text(self) -> str:
        """What the screen says when there is nothing to label: the plan is complete, or
        (offline, shared store) the items this station held are labelled and it waits."""
        st = self.station
        if st is not None and st.waiting:
            return ("Waiting for the database: the items this station held are labelled "
                    "(the other stations hold the rest; labelling goes on when it is back).")
        if self._shared and not self.progress.complete:
            return "Waiting: the other stations hold every pending item of the plan."
        return "The plan is complete. Press m for suggestions or q to quit."

    def station_status(self) -> str:
        """The station's line for the screen ('' without a station)."""
        return "" if self.station is None else self.station.status()
