"""Undo, redo and notes on labels already recorded: a retraction is written (never a
delete), redo records an undone label again as a new row, a note for a recorded label is a
correction (retraction + new row in one transaction)."""

from __future__ import annotations

from dataclasses import replace

from graspaff.errors import StoreError
from graspaff.store import LabelRecord
from graspaff.tui.session.records import Recorded, TrialSpec, UndoTarget

__all__ = ["History"]


class History:
    """Mixed into :class:`~graspaff.tui.session.Session`: ``z`` (undo), redo and ``N`` (a note
    for the newest label) over this operator's labels."""

    def undo_target(self) -> UndoTarget | None:
        """What ``z`` would retract: this session's newest label still in effect, else the
        newest effective label of an earlier session by the same operator."""
        if self.station is not None and self.station.offline:
            return None  # nothing can be retracted while the database is away
        while self._undo:
            tid = self.station.resolve(self._undo[-1]) if self.station else self._undo[-1]
            if tid < 0:
                return None  # still in the journal
            self._undo[-1] = tid
            rec = self.store.record(tid)
            if not rec.retracted:
                return UndoTarget(rec, False)
            self._undo.pop()  # retracted elsewhere (another tool): look at the one before
        tid = self.store.last_label_by(self.operator)
        return None if tid is None else UndoTarget(self.store.record(tid), True)

    def undo_needs_confirmation(self, at: float | None = None) -> bool:
        """A further undo within a few seconds of the previous one asks first."""
        return self.guard.undo_needs_confirmation(at)

    def _recorded(self, rec: LabelRecord, **kw) -> Recorded:
        t = rec.trial
        return Recorded(t.trial_id, t.object, self.action_of(t.codes),
                        t.codes[self.schema.goal_index], t.note, rec.plan_item, rec.warning, **kw)

    def undo(self, target: UndoTarget | None = None, *, at: float | None = None) -> Recorded | None:
        """Retract ``target`` (default :meth:`undo_target`); its trial becomes current again."""
        if self.station is not None:
            self.station.writable("undo")
        target = target or self.undo_target()
        if target is None:
            return None
        rec = target.record
        t = rec.trial
        action = self.action_of(t.codes)
        feats = tuple(t.codes[i] for i in self.schema.object_vars)
        item = rec.plan_item if self.plan.has_item(rec.plan_item) else None
        spec = TrialSpec(t.object, feats, action, item, "undo",
                         f"undone #{t.trial_id}: run it and label it again")
        self.store.retract_label(t.trial_id, reason="undo", operator=self.operator,
                                 plan_state=(self.plan.id, self.state(spec, use_current=False)),
                                 lease=self._lease)
        if self._undo and self._undo[-1] == t.trial_id:
            self._undo.pop()
        self.counts.add(t.object, t.codes, -1)
        if item is not None and self.done.get(item) == t.trial_id:
            del self.done[item]
        self._redo.append(rec)
        self.refresh_latest()
        self._set_current(spec, f"undo of #{t.trial_id}", at)
        self.tally.undone.append(t.trial_id)
        self.guard.changed(f"undo of #{t.trial_id}", at)
        self.guard.undone(at)
        return self._recorded(rec, earlier_session=target.earlier_session)

    @property
    def redo_target(self) -> LabelRecord | None:
        return self._redo[-1] if self._redo else None

    def redo(self, *, at: float | None = None) -> Recorded | None:
        """Record the most recently undone label again (a new row: same codes and note)."""
        if not self._redo:
            return None
        rec = self._redo[-1]
        t = rec.trial
        action = self.action_of(t.codes)
        feats = tuple(t.codes[i] for i in self.schema.object_vars)
        spec = TrialSpec(t.object, feats, action, rec.plan_item, "redo")
        tid, item = self._write_label(spec, tuple(t.codes), t.note, rec.warning)
        self._redo.pop()
        self._undo.append(tid)
        self.tally.recorded.append(tid)
        self.guard.changed(f"redo: recorded #{tid}", at)
        return Recorded(tid, t.object, action, t.codes[self.schema.goal_index], t.note, item,
                        rec.warning, redo_of=t.trial_id)

    @property
    def last_label(self) -> int | None:
        """Id of the label undo and N act on (see :meth:`undo_target`)."""
        target = self.undo_target()
        return None if target is None else target.record.trial.trial_id

    def set_note(self, text: str) -> None:
        """A note for the next label of the trial on screen now (empty text clears it)."""
        self.pending_note = text.strip()
        self._note_for = self.current.key if self.pending_note and self.current else None
        self.dropped_note = ""

    def annotate_last(self, text: str) -> Recorded:
        """Set the note of the newest label (a correction with the same codes and mark)."""
        if self.station is not None:
            self.station.writable("a note")
        target = self.undo_target()
        if target is None:
            raise StoreError("no label recorded by this operator to attach a note to")
        rec = target.record
        old = rec.trial.trial_id
        new = self.store.correct(old, rec.trial.codes, operator=self.operator,
                                 note=text.strip(), reason="note changed")
        if rec.warning:
            self.store.flag_label(new, rec.warning)
        if self._undo and self._undo[-1] == old:
            self._undo[-1] = new
        else:
            self._undo.append(new)
        if rec.plan_item is not None and self.done.get(rec.plan_item) == old:
            self.done[rec.plan_item] = new
        self.refresh_latest()
        return replace(self._recorded(self.store.record(new)), note=text.strip())
