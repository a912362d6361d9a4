"""The labelling screen: turns keys into session calls and shows the results.

Every key that changes the store — a label key, ``x``, ``z``, ``Z``, ``m`` — goes through
:meth:`LabelScreen._may_act`: nothing acts while the terminal is too small or something covers
the panel, and the session's :class:`~graspaff.tui.guard.KeyGuard` must agree (the trial has
been *drawn* for the window; a held key counts once). The window opens when the frame
showing the trial has been painted: after each change the screen asks Textual to call
:meth:`_painted` after the next refresh (``call_after_refresh`` runs once the compositor has
written the frame, and the panel's new content was rendered), and only then tells the guard
the trial is visible. A dialog, the palette or the too-small screen hides it again
(``ScreenSuspend``, resize). After a label, ``recorded #id`` is drawn a frame before the rest.
"""

from __future__ import annotations

import sqlite3

from textual.app import ComposeResult
from textual.binding import Binding, BindingsMap
from textual.screen import Screen
from textual.widgets import Footer, Header, Static

from graspaff.errors import GraspaffError
from graspaff.tui.view.station_view import StationLine
from graspaff.tui.view.corrections import Corrections
from graspaff.tui.view.dialogs import ErrorDialog
from graspaff.tui.view.screens import MIN_SIZE, CountsScreen, state_keys
from graspaff.tui.view.widgets import (InfoLine, LatestLabels, ProgressLine, StatusLine,
                                       TrialPanel)
from graspaff.tui.view.screens import keys_text

__all__ = ["LabelScreen"]


class LabelScreen(Corrections, Screen):
    """Label the current trial with one key; undo, redo, skip, note, mode, counts.

    A key's action reads the key event's own timestamp (the app keeps the event being
    dispatched): the guard compares that time, so a key pressed before the trial was drawn
    is refused instead of labelling a trial nobody saw. All keys go through the bindings, so
    they act in the order they were pressed."""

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
        self.store_writer = ""  # hook: who writes to the store (a lease), shown on the info line
        self.too_small = False
        self._asking = False  # an undo confirmation is open
        self._gen = 0         # bumps with every change: a stale paint callback is ignored
        self._seen: set = set()  # trial keys that have been on screen for the window
        self._last_shown: object = ()  # the key of the trial last put on the panel (): none yet
        # The outcome keys come from the schema; they go first so the footer shows them first.
        labels = BindingsMap()
        self.label_keys: dict[str, int] = {}
        for k, (state, keys) in enumerate(zip(session.goal.states, state_keys(session.goal.states))):
            if keys:
                # the footer shows the number (80 columns); the letters are on the status
                # line, in ? and in every refusal of a key that is no label
                labels.bind(",".join(keys), f"label({k})", state.name, key_display=keys[0])
                self.label_keys.update({key: k for key in keys})
        self._bindings = BindingsMap.merge([labels, self._bindings])

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield TrialPanel(id="trial")
        yield StatusLine(self.notice or f"ready: run the trial, then press its outcome key "
                                        f"({keys_text(self.session.goal.states)})", id="status")
        yield StationLine(self.session, id="station")  # lease, outages, other stations
        yield ProgressLine(id="progress")
        yield InfoLine(id="info")
        yield LatestLabels(id="latest")
        # No palette hint: the footer needs the room at 80 columns (ctrl+p still works).
        yield Footer(compact=True, show_command_palette=False)
        yield Static(id="too-small")

    def on_mount(self) -> None:
        self._check_size()
        if self.session.resumed:
            self.status.also(f"resumed: {self.session.trial_text(self.session.current)} — the "
                             f"trial on screen when the TUI stopped", "bold yellow")
        self.trial_changed(resumed=self.session.resumed)

    # --- what is visible ---------------------------------------------------------------------
    def on_screen_suspend(self) -> None:
        self.session.guard.hidden(getattr(self.app.screen, "COVER", "a dialog is open"))

    def on_screen_resume(self) -> None:
        self._arm()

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
        was = self.too_small
        self.too_small = w < MIN_SIZE[0] or h < MIN_SIZE[1]
        self.set_class(self.too_small, "-too-small")
        if self.too_small:
            self.session.guard.hidden("the terminal is too small")
            self.query_one("#too-small", Static).update(
                f"terminal too small (need {MIN_SIZE[0]}×{MIN_SIZE[1]})\n"
                f"it is {w}×{h}: no label is taken")
        elif was:
            self._arm()

    def _arm(self) -> None:
        """The panel may show something new: the window opens once the frame is drawn."""
        self._gen += 1
        self.call_after_refresh(self._painted, self._gen)

    def _painted(self, gen: int, tries: int = 0) -> None:
        # Runs after the compositor wrote the frame (or at once when this screen is not the
        # one drawn: then nothing is visible and the next resume arms again).
        if gen != self._gen or self.app.screen is not self or self.too_small:
            return  # (Screen.is_current is also true under a modal dialog: not visible)
        panel = self.query_one(TrialPanel)
        if panel.unrendered and tries < 100:
            # Called before any frame rendered the panel's new content: look again after
            # the next frame (via a timer, so the panel's task runs meanwhile).
            panel.refresh()
            self.set_timer(0.005, lambda: self.call_after_refresh(self._painted, gen, tries + 1))
            return
        guard = self.session.guard
        guard.shown()
        if panel.fresh:
            self.set_timer(guard.debounce + 1.0, lambda: self._unfresh(gen))

    def _unfresh(self, gen: int) -> None:
        """The NEW TRIAL mark goes once the trial has been on screen for the window."""
        panel = self.query_one(TrialPanel)
        guard = self.session.guard
        if gen != self._gen or not panel.fresh:
            return
        if guard.seen_for() < guard.debounce:  # covered meanwhile: keep it a while longer
            self.set_timer(guard.debounce + 0.5, lambda: self._unfresh(gen))
            return
        if self.session.current is not None:
            self._seen.add(self.session.current.key)
        panel.fresh = False
        panel.remove_class("-changed")
        self.refresh_view()

    def refresh_view(self) -> None:
        """Redraw everything from the session (after every call that changes it)."""
        s = self.session
        self.query_one(TrialPanel).show(s, s.current, s.prediction())
        self.query_one(ProgressLine).show(s, self.rebuild_text)
        self.query_one(InfoLine).show(s, self.operator_note, self.store_writer)
        self.query_one(LatestLabels).show(s)

    def show_store_writer(self, text: str) -> None:
        """Hook for the store's writer lease: who holds it (shown on the info line)."""
        self.store_writer = text
        self.query_one(InfoLine).show(self.session, self.operator_note, self.store_writer)

    @property
    def status(self) -> StatusLine:
        return self.query_one(StatusLine)

    def _failed(self, what: str, exc: Exception) -> None:
        self.status.say(f"NOT recorded — {what} failed: {exc}", "error")
        self.app.push_screen(ErrorDialog(f"{what} failed", str(exc)))

    def trial_changed(self, resumed: bool = False) -> None:
        """After any call that may change the trial or the store: redraw; the window starts
        again once drawn; ``◀ NEW TRIAL`` marks a trial the operator has not seen; a dropped
        note is reported."""
        s = self.session
        panel = self.query_one(TrialPanel)
        key = s.current.key if s.current else None
        if key != self._last_shown:
            first = self._last_shown == ()
            panel.fresh = key is not None and (resumed or (not first and key not in self._seen))
            panel.set_class(panel.fresh, "-changed")
            self._last_shown = key
        self.refresh_view()
        self._arm()
        if s.dropped_note:
            self.status.also(f"note \"{s.dropped_note}\" dropped: it was for the trial before "
                             f"(n to type it again)", "bold yellow")
            s.dropped_note = ""

    # --- the guard ---------------------------------------------------------------------------
    def _may_act(self, key: str, word: str = "recorded") -> bool:
        """Whether store key ``key`` (just pressed) may act; if not, say why, with a bell."""
        if self.too_small:
            self.app.bell()
            self.query_one("#too-small", Static).update(
                f"terminal too small (need {MIN_SIZE[0]}×{MIN_SIZE[1]})\n"
                f"it is {self.app.size.width}×{self.app.size.height}: key {key} NOT {word}")
            return False
        event = getattr(self.app, "key_pressed", None)
        s = self.session
        at = s.guard.event_time(event.time if event is not None else None)
        why = s.refuse_key(at, key) if key in self.label_keys else s.guard.check(key, at)
        if why:
            self.app.bell()
            self.status.also(f"key {key} NOT {word}: {why}", "bold red")
            return False
        if s.current is not None:
            self._seen.add(s.current.key)  # acted on: seen (an undo may bring it back)
        return True

    def _key_name(self, default: str) -> str:
        event = getattr(self.app, "key_pressed", None)
        return event.key if event is not None else default

    # --- label keys ------------------------------------------------------------------------
    def action_label(self, state: int) -> None:
        """A label key (or a click on the footer: then the time is now)."""
        self.label_key(state, self._key_name(str(state + 1)))

    def label_key(self, state: int, key: str) -> None:
        if not self._may_act(key):
            return
        try:
            rec = self.session.label(state)  # returns only after the commit
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("label", exc)
            return
        self.status.recorded(self.session, rec)
        if rec.warning:
            self.app.bell()  # the operator is watching the robot, not the screen
        self._recorded_first()

    def _recorded_first(self) -> None:
        """After a commit: ``recorded #id`` goes out in a frame of its own (the status line:
        a small frame), the next trial in the frame after it — the whole screen was most of
        key→recorded. The guard's window is already closed and opens only once that later
        frame is drawn; the redraw runs in the app's task, as a key's action does (inside the
        screen's own callbacks, its paint callback could precede the panel's frame)."""
        self.call_after_refresh(self.app.call_later, self.trial_changed)

    def on_key(self, event) -> None:
        if event.key == "backspace":  # not an undo key: too easy to hit by accident
            self.status.also("backspace does nothing here: z undoes the last label", "bold")
            return
        # A letter or digit no binding takes (an own schema's states: 'u' where the goal is
        # stable/slips/drops) must not look as if it did something: say so, name the keys.
        key = event.key
        if len(key) == 1 and key.isalnum() and key not in self._bound_keys():
            self.app.bell()
            self.status.also(f"key {key} NOT recorded: not a label key; label keys: "
                             f"{keys_text(self.session.goal.states)} (? lists every key)",
                             "bold red")

    def _bound_keys(self) -> set[str]:
        keys = set(self.label_keys)
        for b in (*self.BINDINGS, *getattr(self.app, "BINDINGS", ())):
            keys.update(b.key.split(","))
        return keys

    # --- other actions -----------------------------------------------------------------------
    def action_not_executed(self) -> None:
        spec = self.session.current
        if spec is None or not self._may_act(self._key_name("x"), "taken"):
            return
        try:
            self.session.not_executed()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("not executed", exc)
            return
        self.status.say(f"not executed: {self.session.trial_text(spec)} stays planned (no "
                        f"label written) — NEW TRIAL: {self.session.trial_text(self.session.current)}")
        self.trial_changed()

    def action_toggle_mode(self) -> None:
        if not self._may_act(self._key_name("m"), "taken"):
            return
        try:
            self.session.toggle_mode()
        except (GraspaffError, sqlite3.Error) as exc:
            self._failed("mode", exc)
            return
        self.status.say(f"mode: {self.session.mode}"
                        + (" — the trial expected to teach the model most"
                           if self.session.mode == "suggest" else " — the fixed plan")
                        + f" — NEW TRIAL: {self.session.trial_text(self.session.current)}")
        self.trial_changed()

    def action_counts(self) -> None:
        self.app.push_screen(CountsScreen(self.session))
