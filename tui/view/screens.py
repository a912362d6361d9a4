"""Screens over the labelling one (:mod:`graspaff.tui.view.label`): the count matrix, help;
and the keys of the goal's states.

The keys for the goal's states are made from the schema: ``1``..``r`` in state order, plus
each state's first free letter (stable/unstable/lost → ``s``/``u``/``l``; stable/slips/drops →
``s``/``l``/``d``).
"""

from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen, Screen
from textual.widgets import Footer, Header, Static

from graspaff.tui.view.dialogs import RefusesLabelKeys
from graspaff.tui.view.widgets import CountMatrix

__all__ = ["CountsScreen", "HelpScreen", "MIN_SIZE", "STORE_KEYS", "keys_text", "state_keys"]

# Keys that other bindings use; a state's letter may not take them ('y' confirms an undo).
_TAKEN = set("xzncmrq?hoy")

#: The keys besides the label keys that change the store: they pass the same guard.
STORE_KEYS = {"x": "not executed", "z": "undo", "Z": "redo", "m": "mode"}

#: Below this terminal size the screen says so and takes no label (the layout needs it).
MIN_SIZE = (80, 24)


def state_keys(states) -> list[list[str]]:
    """Keys per goal state: its number (1..9), and the first letter of its name that no
    other binding and no earlier state has taken (stable/unstable/lost → s/u/l;
    stable/slips/drops → s/l/d: ``slips`` skips the ``s`` ``stable`` took). A state
    whose every letter is taken has its number only."""
    used = set(_TAKEN)
    out = []
    for k, st in enumerate(states):
        keys = [str(k + 1)] if k < 9 else []
        letter = next((c for c in st.name.lower() if "a" <= c <= "z" and c not in used), None)
        if letter is not None:
            used.add(letter)
            keys.append(letter)
        out.append(keys)
    return out


def keys_text(states) -> str:
    """``1/s stable, 2/l slips, 3/d drops``: the label keys as the screen names them."""
    return ", ".join(f"{'/'.join(keys) or '(no key)'} {st.name}"
                     for st, keys in zip(states, state_keys(states)))


class CountsScreen(RefusesLabelKeys, Screen):
    """The count matrix (object × action, split by outcome) with a legend of the actions."""

    # The matrix scrolls in what the legend leaves: the legend is always on screen.
    DEFAULT_CSS = """
    CountsScreen #counts { height: 1fr; }
    CountsScreen #legend { height: auto; padding: 0 1; }
    """
    BINDINGS = [Binding("escape,c,q", "app.pop_screen", "back")]
    COVER = "the count matrix is open"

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
        cells = ("labels (outcomes hidden: blind mode)" if self.session.blind
                 else f"{states} labels")
        yield Static(f"cells: {cells} (· none)\n" + legend, id="legend")
        yield Static(classes="-refused")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one(CountMatrix).show(self.session)


HELP = """\
Run the trial shown, then press the key of its outcome. The label is
committed to the trial store before the screen says "recorded #id".
A key that changes the store (a label, x, z, Z, m) acts only once the
trial has been on screen {debounce} s (drawn, nothing over it); a key
held down or pressed again within {repeat} s counts once (auto-repeat):
release it and press again. The screen says "NOT recorded" and why.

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
    COVER = "help is open"

    def __init__(self, states):
        super().__init__()
        self.states = states

    def compose(self) -> ComposeResult:
        lines = [f"  {', '.join(keys):<10} label {s.name}"
                 for s, keys in zip(self.states, state_keys(self.states))]
        guard = self.app.session.guard
        with VerticalScroll():
            yield Static(classes="-refused")
            yield Static(Text(HELP.format(states="\n".join(lines), debounce=f"{guard.debounce:g}",
                                          repeat=f"{guard.repeat:g}")))
