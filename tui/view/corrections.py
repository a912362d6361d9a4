"""The labelling screen's corrections: undo (``z``), redo (``Z``) and notes (``n``, ``N``).

A mixin of :class:`~graspaff.tui.view.label.LabelScreen`, kept apart because these are the
actions that ask a question (a confirmation, a note dialog) and must re-check, when the answer
comes, that the trial on screen is still the one the question was about. They use the
screen's ``session``, ``status``, ``_may_act``, ``_key_name``, ``_failed``, ``_asking``,
``too_small``, ``trial_changed``, ``refresh_view`` and ``_recorded_first``.
"""

from __future__ import annotations

import sqlite3

from graspaff.errors import GraspaffError
from graspaff.tui.view.dialogs import ConfirmDialog, NoteDialog

__all__ = ["Corrections"]


class Corrections:
    """Undo, redo, a note for the next label and a correction of the last label's note."""

    def action_undo(self) -> None:
        s = self.session
        if not self._may_act(self._key_name("z"), "taken"):
            return
        try:
            target = s.undo_target()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("undo", exc)
            return
        if target is None:
            self.status.say(f"nothing to undo: no label by {s.operator or '(no operator)'} "
                            f"in effect in this store", "warning")
            return
        if not s.undo_needs_confirmation():
            self._undo(target)
            return
        if self._asking:
            return  # the question is already open (keys queued before it appeared)
        self._asking = True
        rec = target.record
        key = s.current.key if s.current else None

        def done(yes: bool | None) -> None:
            self._asking = False
            if yes and (s.current.key if s.current else None) != key:
                self.status.say(f"undo NOT taken: the trial changed while the question was "
                                f"open; #{rec.trial.trial_id} stays recorded", "warning")
            elif yes:
                self._undo(target)
            else:
                self.status.say(f"undo cancelled: #{rec.trial.trial_id} stays recorded")
        self.app.push_screen(ConfirmDialog(
            "Undo another label?",
            f"You just undid a label. Undo #{rec.trial.trial_id} too? "
            f"({self._describe(rec)})\ny / Enter: undo it · n / Esc: keep it"), done)

    def _describe(self, rec) -> str:
        s, t = self.session, rec.trial
        return (f"{s.goal.states[t.codes[s.schema.goal_index]].name} — {t.object} · "
                f"{s.action_text(s.action_of(t.codes))}, recorded {t.recorded_at[:19]}")

    def _undo(self, target) -> None:
        try:
            rec = self.session.undo(target)
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("undo", exc)
            return
        where = " from an earlier session" if rec.earlier_session else ""
        self.status.say(f"undone #{rec.trial_id}{where} ({self.session.goal.states[rec.state].name}"
                        f" — {rec.object} · {self.session.action_text(rec.action)}): "
                        f"retracted, label it again (Z: redo)")
        self.trial_changed()

    def action_redo(self) -> None:
        if not self._may_act(self._key_name("Z"), "taken"):
            return
        try:
            rec = self.session.redo()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("redo", exc)
            return
        if rec is None:
            self.status.say("nothing to redo", "warning")
            return
        self.status.recorded(self.session, rec)
        self._recorded_first()

    def _small_refuses(self, key: str) -> bool:
        if self.too_small:
            self._may_act(key, "taken")
        return self.too_small

    def action_note(self) -> None:
        spec = self.session.current
        if self._small_refuses("n"):
            return
        if spec is None:
            self.status.say("no trial on screen to attach a note to", "warning")
            return

        def done(text: str | None) -> None:
            if text is not None:
                if self.session.current is None or self.session.current.key != spec.key:
                    self.status.say(f"note \"{text.strip()}\" dropped: the trial changed "
                                    f"while it was typed", "warning")
                else:
                    self.session.set_note(text)
                    self.status.say(f"note for {self.session.trial_text(spec)}: {text.strip()}"
                                    if text.strip() else "note cleared")
            self.refresh_view()
        self.app.push_screen(NoteDialog(f"Note for the next label of "
                                        f"{self.session.trial_text(spec)}:",
                                        self.session.pending_note), done)

    def action_note_last(self) -> None:
        if self._small_refuses("N"):
            return
        target = self.session.undo_target()
        if target is None:
            self.status.say("no label recorded by this operator to attach a note to", "warning")
            return
        rec = target.record

        def done(text: str | None) -> None:
            if text is None or text.strip() == rec.trial.note:
                self.status.say(f"note of #{rec.trial.trial_id} unchanged")
                return
            try:
                new = self.session.annotate_last(text)
            except (GraspaffError, sqlite3.Error) as exc:
                self._failed("note", exc)
                return
            self.status.recorded(self.session, new)
            self.refresh_view()
        self.app.push_screen(NoteDialog(
            f"Note of #{rec.trial.trial_id}, the last label ({self._describe(rec)}) — "
            f"edit and Enter (recorded as a correction):", rec.trial.note), done)
