"""Screens: labelling (the main one), the count matrix, help.

The labelling screen turns keys into session calls and shows the results. The keys for the
goal's states are made from the schema: ``1``..``r`` in state order, plus each state's first
letter when it is unique and free (stable/unstable/lost → ``s``/``u``/``l``).
"""

from __future__ import annotations

import sqlite3

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingsMap
from textual.containers import VerticalScroll
from textual.screen import ModalScreen, Screen
from textual.widgets import Footer, Header, Static

from graspaff.errors import GraspaffError
from graspaff.tui.view.dialogs import ConfirmDialog, ErrorDialog, NoteDialog, RefusesLabelKeys
from graspaff.tui.view.widgets import (CountMatrix, InfoLine, LatestLabels, ProgressLine,
                                  StatusLine, TrialPanel)

__all__ = ["CountsScreen", "HelpScreen", "LabelScreen", "MIN_SIZE", "state_keys"]

# Keys that other bindings use; a state's letter may not take them ('y' confirms an undo).
_TAKEN = set("xzncmrq?hoy")

#: Below this terminal size the screen says so and takes no label (the layout needs it).
MIN_SIZE = (80, 24)


def state_keys(states) -> list[list[str]]:
    """Keys per goal state: its number, and its first letter when unique and free."""
    firsts = [s.name[:1].lower() for s in states]
    out = []
    for k, f in enumerate(firsts):
        keys = [str(k + 1)] if k < 9 else []
        if f.isalpha() and firsts.count(f) == 1 and f not in _TAKEN:
            keys.append(f)
        out.append(keys)
    return out


class LabelScreen(Screen):
    """Label the current trial with one key; undo, redo, skip, note, mode, counts.

    A label key's action reads the key event's own timestamp (the app keeps the event being
    dispatched): the debounce compares that time, so a key pressed before an announcement
    moved the trial is refused instead of labelling the new trial. All keys go through the
    bindings, so they act in the order they were pressed."""

    DEFAULT_CSS = """
    LabelScreen #too-small { display: none; width: 100%; height: 100%; content-align: center middle;
                             background: $error 40%; text-style: bold; }
    LabelScreen.-too-small > * { display: none; }
    LabelScreen.-too-small > #too-small { display: block; }
    """

    BINDINGS = [
        Binding("x", "not_executed", "fault"),  # not executed: robot fault
        Binding("z", "undo", "undo"),
        Binding("Z", "redo", "redo", show=False),
        Binding("n", "note", "note"),
        Binding("N", "note_last", "note last", show=False),
        Binding("m", "toggle_mode", "mode"),
        Binding("c", "counts", "counts", show=False),
    ]

    def __init__(self, session, notice: str = "", operator_note: str = ""):
        super().__init__()
        self.session = session
        self.notice = notice
        self.operator_note = operator_note
        self.rebuild_text = ""
        self.too_small = False
        self._asking = False  # an undo confirmation is open
        # The outcome keys come from the schema; they go first so the footer shows them first.
        labels = BindingsMap()
        self.label_keys: dict[str, int] = {}
        for k, (state, keys) in enumerate(zip(session.goal.states, state_keys(session.goal.states))):
            if keys:
                labels.bind(",".join(keys), f"label({k})", state.name, key_display=keys[0])
                self.label_keys.update({key: k for key in keys})
        self._bindings = BindingsMap.merge([labels, self._bindings])

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield TrialPanel(id="trial")
        yield StatusLine(self.notice or "ready: run the trial, then press its outcome key",
                         id="status")
        yield ProgressLine(id="progress")
        yield InfoLine(id="info")
        yield LatestLabels(id="latest")
        # No palette hint: the footer needs the room at 80 columns (ctrl+p still works).
        yield Footer(compact=True, show_command_palette=False)
        yield Static(id="too-small")

    def on_mount(self) -> None:
        self._check_size()
        self.refresh_view()
        if self.session.resumed:
            self.status.also(f"resumed: {self.session.trial_text(self.session.current)} — the "
                             f"trial on screen when the TUI stopped", "bold yellow")
        self.trial_changed(resumed=self.session.resumed)

    def on_resize(self, event) -> None:
        self._check_size()
        self.refresh_view()

    def size_changed(self, width: int, height: int) -> None:
        """The terminal is now ``width`` × ``height`` (from the app's resize event)."""
        self._check_size(width, height)
        self.refresh_view()

    def _check_size(self, w: int | None = None, h: int | None = None) -> None:
        if w is None or h is None:
            w, h = self.app.size
        self.too_small = w < MIN_SIZE[0] or h < MIN_SIZE[1]
        self.set_class(self.too_small, "-too-small")
        if self.too_small:
            self.query_one("#too-small", Static).update(
                f"terminal too small (need {MIN_SIZE[0]}×{MIN_SIZE[1]})\n"
                f"it is {w}×{h}: no label is taken")

    def refresh_view(self) -> None:
        """Redraw everything from the session (after every call that changes it)."""
        s = self.session
        self.query_one(TrialPanel).show(s, s.current, s.prediction())
        self.query_one(ProgressLine).show(s, self.rebuild_text)
        self.query_one(InfoLine).show(s, self.operator_note)
        self.query_one(LatestLabels).show(s)

    @property
    def status(self) -> StatusLine:
        return self.query_one(StatusLine)

    def _failed(self, what: str, exc: Exception) -> None:
        self.status.say(f"NOT recorded — {what} failed: {exc}", "error")
        self.app.push_screen(ErrorDialog(f"{what} failed", str(exc)))

    def trial_changed(self, resumed: bool = False) -> None:
        """After any call that may change the trial: highlight it while label keys wait,
        report a dropped note."""
        s = self.session
        panel = self.query_one(TrialPanel)
        held = s.guard.last_change + s.guard.debounce - s.guard.now()
        if held > 0 or resumed:
            panel.add_class("-changed")
            self.set_timer(max(held, 0.05) + 1.0, lambda: panel.remove_class("-changed"))
        if s.dropped_note:
            self.status.also(f"note \"{s.dropped_note}\" dropped: it was for the trial before "
                             f"(n to type it again)", "bold yellow")
            s.dropped_note = ""

    # --- label keys ------------------------------------------------------------------------
    def action_label(self, state: int) -> None:
        """A label key (or a click on the footer: then the time is now)."""
        key = getattr(self.app, "key_pressed", None)
        at = key.time if key is not None else None
        self.label_key(state, key.key if key is not None else str(state + 1), at)

    def label_key(self, state: int, key: str, at: float | None) -> None:
        if self.too_small:
            self.app.bell()
            self.query_one("#too-small", Static).update(
                f"terminal too small (need {MIN_SIZE[0]}×{MIN_SIZE[1]})\n"
                f"it is {self.app.size.width}×{self.app.size.height}: key {key} NOT recorded")
            return
        why = self.session.refuse_key(at)
        if why:
            self.app.bell()
            self.status.also(f"key {key} NOT recorded: {why}", "bold red")
            return
        try:
            rec = self.session.label(state, at=at)  # returns only after the commit
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("label", exc)
            return
        self.status.recorded(self.session, rec)
        if rec.warning:
            self.app.bell()  # the operator is watching the robot, not the screen
        self.refresh_view()
        self.trial_changed()

    # --- other actions -----------------------------------------------------------------------
    def action_not_executed(self) -> None:
        spec = self.session.current
        if spec is None:
            return
        key = getattr(self.app, "key_pressed", None)
        why = self.session.guard.refuse(key.time if key is not None else None)
        if why:  # a bounced x would skip a trial nobody looked at
            self.app.bell()
            self.status.also(f"x NOT taken: {why}", "bold red")
            return
        try:
            self.session.not_executed()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("not executed", exc)
            return
        self.status.say(f"not executed: {self.session.trial_text(spec)} stays planned (no "
                        f"label written) — NEW TRIAL: {self.session.trial_text(self.session.current)}")
        self.refresh_view()
        self.trial_changed()

    def action_undo(self) -> None:
        s = self.session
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

        def done(yes: bool | None) -> None:
            self._asking = False
            if yes:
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
        self.refresh_view()
        self.trial_changed()

    def action_redo(self) -> None:
        try:
            rec = self.session.redo()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("redo", exc)
            return
        if rec is None:
            self.status.say("nothing to redo", "warning")
            return
        self.status.recorded(self.session, rec)
        self.refresh_view()
        self.trial_changed()

    def action_note(self) -> None:
        spec = self.session.current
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

    def action_toggle_mode(self) -> None:
        try:
            self.session.toggle_mode()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("mode", exc)
            return
        self.status.say(f"mode: {self.session.mode}"
                        + (" — the trial expected to teach the model most"
                           if self.session.mode == "suggest" else " — the fixed plan")
                        + f" — NEW TRIAL: {self.session.trial_text(self.session.current)}")
        self.refresh_view()
        self.trial_changed()

    def action_counts(self) -> None:
        self.app.push_screen(CountsScreen(self.session))


class CountsScreen(RefusesLabelKeys, Screen):
    """The count matrix (object × action, split by outcome) with a legend of the actions."""

    # The matrix scrolls in what the legend leaves: the legend is always on screen.
    DEFAULT_CSS = """
    CountsScreen #counts { height: 1fr; }
    CountsScreen #legend { height: auto; padding: 0 1; }
    """
    BINDINGS = [Binding("escape,c,q", "app.pop_screen", "back")]

    def __init__(self, session):
        super().__init__()
        self.session = session

    def compose(self) -> ComposeResult:
        yield Header()
        yield CountMatrix(id="counts")
        names = [f"A{a + 1} {self.session.action_text(a)}"
                 for a in range(self.session.schema.n_actions())]
        width = max(map(len, names)) + 3
        per_line = max(1, 74 // width)
        legend = "\n".join("".join(n.ljust(width) for n in names[k:k + per_line])
                           for k in range(0, len(names), per_line))
        states = "/".join(st.name for st in self.session.goal.states)
        yield Static(f"cells: {states} labels (· none)\n" + legend, id="legend")
        yield Static(classes="-refused")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one(CountMatrix).show(self.session)


HELP = """\
Run the trial shown, then press the key of its outcome. The label is
committed to the trial store before the screen says "recorded #id".
A label key within {debounce} s of a label or of a change of trial is
not recorded (the screen says so): look at the new trial first.

{states}
  x          not executed (robot fault): no label, stays planned
  z          undo the last label (a retraction; the row is kept); it
             reaches your last label of an earlier session; a second
             undo within a few seconds asks first
  Z          redo: record the label just undone again
  n          note for the next label of the trial on screen
  N          show and edit the note of the last label (a correction)
  m          plan ⇄ suggestion (the trial that teaches the model most)
  r          rebuild the tables from the store (in the background)
  c          count matrix (object × action, by outcome)
  ctrl+p     command palette
  ?          this help (Esc closes)
  q          quit (every label shown as recorded is already on disk)
"""


class HelpScreen(RefusesLabelKeys, ModalScreen[None]):
    """The keys and what they do."""

    DEFAULT_CSS = """
    HelpScreen { align: center middle; }
    HelpScreen > VerticalScroll { width: 80; height: auto; max-height: 22;
                                  border: thick $accent; background: $surface; padding: 0 1; }
    """
    BINDINGS = [Binding("escape,q,question_mark", "app.pop_screen", "close")]

    def __init__(self, states):
        super().__init__()
        self.states = states

    def compose(self) -> ComposeResult:
        lines = [f"  {', '.join(keys):<10} label {s.name}"
                 for s, keys in zip(self.states, state_keys(self.states))]
        debounce = getattr(self.app.session.guard, "debounce", 0.4)
        with VerticalScroll():
            yield Static(classes="-refused")
            yield Static(Text(HELP.format(states="\n".join(lines), debounce=f"{debounce:g}")))
