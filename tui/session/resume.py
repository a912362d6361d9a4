"""The session's resume point: mode, the trial on screen, skips and deferrals, written to
the store's plan state with every change so that a restart shows the trial that was shown."""

from __future__ import annotations

from graspaff.errors import LeaseLost, StoreUnavailable
from graspaff.tui.session.records import TrialSpec

__all__ = ["Resume"]


class Resume:
    """Mixed into :class:`~graspaff.tui.session.Session`: its plan state as JSON-able data,
    saved through the store (or the station's journal while the database is away)."""

    def state(self, current: TrialSpec | None = None, *, use_current: bool = True) -> dict:
        """What a restart needs to show the same trial: JSON-able."""
        spec = self.current if use_current else current
        return {"mode": self.mode,
                "current": None if spec is None else {
                    "object": spec.object, "action": spec.action, "plan_item": spec.plan_item,
                    "source": spec.source, "reason": spec.reason},
                "deferrals": {str(k): v for k, v in sorted(self._deferrals.items())},
                "skipped": sorted([o, a] for o, a in self._skipped)}

    def _save(self) -> None:
        if self.station is not None:
            if self.station.lost:
                raise LeaseLost(self.station.lost)
            if self.station.offline:
                return  # saved with the next label or state change once the database is back
        try:
            self.store.save_plan_state(self.plan.id, self.state(), lease=self._lease)
        except StoreUnavailable as exc:
            if self.station is None or self.station.journal is None:
                raise
            self.station.offline = str(exc)

    def _restore(self, saved: dict) -> bool:
        """Take the saved state if it still names a trial that can be labelled."""
        try:
            self._deferrals = {int(k): int(v) for k, v in saved.get("deferrals", {}).items()
                               if int(k) not in self.done}
            self._skipped = {(str(o), int(a)) for o, a in saved.get("skipped", [])}
            cur = saved.get("current")
            if cur is None:
                self.current = self._choose()
                return True
            obj, action, item = cur["object"], int(cur["action"]), cur.get("plan_item")
            if obj not in self._features or not 0 <= action < self.schema.n_actions():
                return False
            if item is not None and (int(item) in self.done or
                                     self.plan.item(int(item)).object != obj):
                return False  # labelled meanwhile (another tool): choose afresh
            self.current = TrialSpec(obj, tuple(self._features[obj]), action,
                                     None if item is None else int(item),
                                     str(cur.get("source", "plan")), str(cur.get("reason", "")))
            return True
        except (KeyError, TypeError, ValueError):
            return False
