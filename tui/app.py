"""The Textual application: composes the labelling screen, runs rebuilds and the robot link.

Slow or blocking work never runs on the event loop: rebuilding the tables (numpy, pgmpy)
and listening for the robot's announcements are thread workers that hand their results
back with ``call_from_thread``. Both are injected as plain callables, so the pilot tests
can replace them with fakes and the real ones live outside the UI code (``cmd_tui``).

``rebuild(progress) -> (table, pool)`` runs in a thread; ``progress(text)`` may be called
from it; it returns the new table and the suggestion's pooling (or raises, in which case
the old table stays and a dialog says why). ``follow(deliver, stopped)`` runs in a thread
until ``stopped()`` is true, calling ``deliver(object, features, action, text)`` for each
announcement; a third argument ``rejected(text)``, when the follower takes it, reports
what arrived and could not be decoded.

Announcements reach the session through :meth:`GraspaffApp._announced` on the event loop;
a label key already pressed keeps its own timestamp, and the key guard refuses it if it was
pressed before the announced trial was drawn, or too soon after. An announced trial that the
next announcement replaces before a label is kept and shown as "left unlabelled".

The command palette offers no command that changes the store (label, not executed, undo,
redo, mode): those are keys only, so they all pass the guard; a label key typed into the
palette or a note is text, and the screen says it was NOT recorded. Quitting with a typed
note that no label took asks first; the session summary is printed when the TUI ends.
"""

from __future__ import annotations

import inspect
import threading
from typing import Any, Callable, Iterable

from textual import events
from textual.app import App, SystemCommand
from textual.binding import Binding
from textual.command import CommandPalette
from textual.screen import Screen

from graspaff.errors import GraspaffError
from graspaff.tui.session import Session
from graspaff.tui.view.dialogs import ConfirmDialog, ErrorDialog, NoteDialog
from graspaff.tui.view.label import LabelScreen
from graspaff.tui.view.screens import STORE_KEYS, CountsScreen, HelpScreen

__all__ = ["GraspaffApp"]

Rebuild = Callable[[Callable[[str], None]], tuple[Any, Any]]
Follow = Callable[[Callable[..., None], Callable[[], bool]], None]


class GraspaffApp(App):
    """The operator's labelling UI on one :class:`~graspaff.tui.session.Session`."""

    TITLE = "graspaff"
    CSS = """
    .-refused { display: none; color: $error; text-style: bold; }
    """
    BINDINGS = [
        Binding("r", "rebuild", "rebuild"),
        Binding("question_mark", "help", "help", key_display="?"),
        Binding("q", "quit", "quit"),
    ]

    def __init__(self, session: Session, *, rebuild: Rebuild | None = None,
                 follow: Follow | None = None, subtitle: str = "", notice: str = "",
                 operator_note: str = ""):
        super().__init__()
        self.session = session
        self._rebuild = rebuild
        self._follow = follow
        self._stop = threading.Event()
        self.rebuilding = False
        self.sub_title = subtitle
        self.label_screen = LabelScreen(session, notice, operator_note)
        self.label_keys = self.label_screen.label_keys
        self.store_keys = STORE_KEYS
        self.announcements = 0
        self.refused_announcements = 0
        self.key_pressed = None

    async def on_event(self, event: events.Event) -> None:
        # Bindings run while the app handles a key; the key event (with the time it was
        # read from the terminal) is kept meanwhile, so the label action can debounce on
        # the time of the press rather than the time it is handled.
        if not isinstance(event, events.Key):
            await super().on_event(event)
            return
        self.key_pressed = event
        typed_into = self.screen if isinstance(self.screen, (NoteDialog, CommandPalette)) else None
        try:
            await super().on_event(event)
        finally:
            self.key_pressed = None
        if typed_into is not None and event.key in self.label_keys:
            self._typed_label_key(typed_into, event.key)

    def _typed_label_key(self, where: Screen, key: str) -> None:
        """A label key typed as text (note, palette): visibly NOT a label."""
        what = "the note" if isinstance(where, NoteDialog) else "the command palette"
        if isinstance(where, NoteDialog):
            where.typed(key)
        else:
            self.notify(f"“{key}” typed into {what} — NOT recorded as a label",
                        severity="warning", timeout=4)
        self.label_screen.status.also(f"key {key} NOT recorded: it was typed into {what}",
                                      "bold red")

    def get_default_screen(self) -> Screen:
        return self.label_screen

    def on_mount(self) -> None:
        if self._follow is not None:
            self.run_worker(self._follow_work, thread=True, group="follow", name="follow",
                            exit_on_error=False)

    def on_resize(self, event: events.Resize) -> None:
        # The labelling screen must know at once when the terminal gets too small for it.
        if self.label_screen.is_mounted:
            self.label_screen.size_changed(event.size.width, event.size.height)

    def on_unmount(self) -> None:
        self._stop.set()

    # --- palette -----------------------------------------------------------------------------
    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        # Nothing here changes the store: labels, x, z, Z and m are keys only (the guard).
        yield from super().get_system_commands(screen)  # its Quit is our action_quit
        ls = self.label_screen
        yield SystemCommand("Rebuild tables", "Rebuild the tables from the store (background)",
                            self.action_rebuild)
        yield SystemCommand("Note for the next label", "Attach a note to the next label",
                            ls.action_note)
        yield SystemCommand("Note for the last label", "Show and edit the newest label's note",
                            ls.action_note_last)
        yield SystemCommand("Count matrix", "Labels so far per object and action",
                            lambda: self.push_screen(CountsScreen(self.session)))
        yield SystemCommand("Keys", "Show the key bindings", self.action_help)

    async def action_quit(self) -> None:
        """Quit; a typed note that no label took is not dropped silently: ask first."""
        note = self.session.pending_note
        if not note:
            self.exit()
            return
        if isinstance(self.screen, ConfirmDialog):
            return

        def done(yes: bool | None) -> None:
            if yes:
                self.session.tally.note_dropped_at_quit = note
                self.exit()
            else:
                self.label_screen.status.say(f"still running: the note \"{note}\" waits for "
                                             f"the next label")
        self.push_screen(ConfirmDialog(
            "Quit with a note no label took?",
            f"The note \"{note}\" for {self.session.trial_text(self.session.current)} is not "
            f"saved: it goes with the next label.\ny / Enter: quit without it · n / Esc: stay"),
            done)

    def action_help(self) -> None:
        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen(self.session.goal.states))

    # --- rebuild -----------------------------------------------------------------------------
    def action_rebuild(self) -> None:
        ls = self.label_screen
        if self._rebuild is None:
            ls.status.say("rebuild is not available (no compiler configured)", "warning")
            return
        if self.rebuilding:
            ls.status.say("a rebuild is already running", "warning")
            return
        self.rebuilding = True
        self._rebuild_progress("rebuild: starting")
        self.run_worker(self._rebuild_work, thread=True, group="rebuild", name="rebuild",
                        exit_on_error=False)

    def _rebuild_work(self) -> None:
        # In a thread: never touch widgets or the session here, only call_from_thread.
        def progress(text: str) -> None:
            self.call_from_thread(self._rebuild_progress, text)
        try:
            table, pool = self._rebuild(progress)
        except Exception as exc:  # noqa: BLE001 — every failure must reach the operator
            msg = str(exc) if isinstance(exc, GraspaffError) else f"{type(exc).__name__}: {exc}"
            self.call_from_thread(self._rebuild_failed, msg)
            return
        self.call_from_thread(self._rebuild_done, table, pool)

    def _rebuild_progress(self, text: str) -> None:
        self.label_screen.rebuild_text = text
        self.label_screen.query_one("#progress").show(self.session, text)

    def _rebuild_done(self, table: Any, pool: Any) -> None:
        self.rebuilding = False
        self.session.set_table(table, pool)
        # The progress line, not the status line: a "recorded #id" there must stay visible.
        self.label_screen.rebuild_text = "tables rebuilt"
        self.label_screen.refresh_view()

    def _rebuild_failed(self, message: str) -> None:
        self.rebuilding = False
        self.label_screen.rebuild_text = "rebuild FAILED (old table kept)"
        self.label_screen.refresh_view()
        self.push_screen(ErrorDialog("Rebuild failed — the old table stays", message))

    # --- robot link --------------------------------------------------------------------------
    def _follow_work(self) -> None:
        from textual.worker import get_current_worker
        worker = get_current_worker()

        def deliver(obj, features, action, text=""):
            self.call_from_thread(self._announced, obj, features, action, text)

        def rejected(text: str) -> None:
            self.call_from_thread(self._refused, text)
        def stopped() -> bool:
            return self._stop.is_set() or worker.is_cancelled
        try:
            n_args = len(inspect.signature(self._follow).parameters)
        except (TypeError, ValueError):
            n_args = 2
        try:
            self._follow(*((deliver, stopped, rejected) if n_args >= 3 else (deliver, stopped)))
        except Exception as exc:  # noqa: BLE001
            self.call_from_thread(self.label_screen.status.say,
                                  f"robot link stopped: {exc}", "error")

    def _announced(self, obj, features, action, text: str = "") -> None:
        self.announcements += 1
        ls = self.label_screen
        s = self.session
        left = len(s.left_unlabelled)
        try:
            spec = s.follow(obj, features, action, reason=text or "announced by the robot")
        except GraspaffError as exc:
            what = obj if obj is not None else f"features {tuple(features or ())}"
            self._refused(f"{what}, action {action}{f' ({text})' if text else ''}: {exc}")
            return
        ls.status.say(f"robot: NEW TRIAL {s.trial_text(spec)} — label keys wait "
                      f"{s.guard.debounce:g} s once it is on screen")
        if len(s.left_unlabelled) > left:
            self.bell()
            ls.status.also(f"⚠ {s.left_unlabelled[-1].text} was left UNLABELLED: the robot "
                           f"announced the next trial first", "bold yellow")
        ls.trial_changed()

    def _refused(self, text: str) -> None:
        """An announcement that cannot be followed: say what arrived and why, keep the trial."""
        self.refused_announcements += 1
        self.bell()
        self.label_screen.status.say(
            f"robot announcement REFUSED — {text}; the trial on screen is still "
            f"{self.session.trial_text(self.session.current)}", "error")
