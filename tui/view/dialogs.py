"""Modal dialogs: typing a note, reporting an error.

A focused :class:`~textual.widgets.Input` swallows key bindings, so the note is typed in a
modal of its own: the labelling keys cannot fire while the operator types, and Enter /
Escape are the only ways out; a label key typed there is text, and the dialog says it is NOT
recorded (:meth:`NoteDialog.typed`). The other dialogs take no text: a label key or another
store key pressed in them is answered with "NOT recorded — close the dialog"
(:class:`RefusesLabelKeys`). Each names what it covers (``COVER``) for the key guard.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Label, Static

__all__ = ["ConfirmDialog", "ErrorDialog", "NoteDialog", "RefusesLabelKeys"]


class RefusesLabelKeys:
    """For screens and dialogs over the labelling screen: a label key pressed here is not
    lost silently — the dialog says "not recorded — close the dialog" and so does the
    labelling screen's status line (the old "recorded #id" line must not stay as if the key
    had worked)."""

    def on_key(self, event) -> None:
        keys = getattr(self.app, "label_keys", {})
        store = getattr(self.app, "store_keys", {})
        if event.key not in keys and (event.key not in store or self._answers(event.key)):
            return
        event.stop()
        event.prevent_default()
        self.app.bell()
        msg = f"key {event.key} NOT recorded — close the dialog first (Esc)"
        for w in self.query(".-refused"):
            w.update(msg)
            w.display = True
        ls = getattr(self.app, "label_screen", None)
        if ls is not None and ls.is_mounted:
            ls.status.say(f"key {event.key} NOT recorded: it was pressed while a dialog was "
                          f"open", "error")

    def _answers(self, key: str) -> bool:
        """Keys the dialog itself binds (they are answers here, not store keys)."""
        return any(key in b.key.split(",") for b in getattr(self, "BINDINGS", ()))


class NoteDialog(ModalScreen[str | None]):
    """Ask for a note; dismisses with the text (Enter) or ``None`` (Escape)."""

    DEFAULT_CSS = """
    NoteDialog { align: center middle; }
    NoteDialog > Vertical { width: 70; height: auto; border: thick $accent; padding: 1 2;
                            background: $surface; }
    """
    BINDINGS = [Binding("escape", "cancel", "cancel")]
    COVER = "the note dialog is open"

    def __init__(self, title: str, value: str = ""):
        super().__init__()
        self._title, self._value = title, value

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(self._title)
            # Not selected on focus: an existing note is edited, not replaced by a keystroke.
            yield Input(value=self._value, placeholder="note (Enter to keep, Esc to cancel)",
                        id="note-input", select_on_focus=False)
            yield Static(id="typed", classes="-typed")

    def typed(self, key: str) -> None:
        """A label key went into the note as text: say it was not a label."""
        self.query_one("#typed", Static).update(
            f"“{key}” typed into the note — NOT recorded as a label")

    def on_mount(self) -> None:
        field = self.query_one(Input)
        field.focus()
        field.cursor_position = len(self._value)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.dismiss(event.value)

    def action_cancel(self) -> None:
        self.dismiss(None)


class ErrorDialog(RefusesLabelKeys, ModalScreen[None]):
    """Say what went wrong; Enter, Escape or the button closes it."""

    DEFAULT_CSS = """
    ErrorDialog { align: center middle; }
    ErrorDialog > Vertical { width: 72; height: auto; max-height: 20; border: thick $error;
                             padding: 1 2; background: $surface; }
    ErrorDialog Button { margin-top: 1; }
    """
    BINDINGS = [Binding("escape,enter", "close", "close")]
    COVER = "an error dialog is open"

    def __init__(self, title: str, message: str):
        super().__init__()
        self._title, self._message = title, message

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(f"[b]{self._title}[/b]", id="error-title")
            yield Static(self._message, id="error-message", markup=False)
            yield Static(classes="-refused")
            yield Button("OK", variant="error", id="error-ok")

    def on_mount(self) -> None:
        self.query_one(Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(None)

    def action_close(self) -> None:
        self.dismiss(None)


class ConfirmDialog(RefusesLabelKeys, ModalScreen[bool]):
    """A yes/no question: ``y`` or Enter → ``True``; ``n`` or Escape → ``False``."""

    DEFAULT_CSS = """
    ConfirmDialog { align: center middle; }
    ConfirmDialog > Vertical { width: 72; height: auto; border: thick $warning; padding: 1 2;
                               background: $surface; }
    """
    BINDINGS = [Binding("y,enter", "answer(True)", "yes"), Binding("n,escape", "answer(False)", "no")]
    COVER = "a question is open"

    def __init__(self, title: str, question: str):
        super().__init__()
        self._title, self._question = title, question

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(f"[b]{self._title}[/b]", id="confirm-title")
            yield Static(self._question, id="confirm-question", markup=False)
            yield Static(classes="-refused")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)
