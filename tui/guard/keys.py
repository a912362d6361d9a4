"""When a label key may count: debounce after a label and after any change of trial.

A switch that bounces, a key that auto-repeats, or a robot announcement that lands a moment
before the operator's key press would otherwise put a label on a trial nobody ran. The rule
is one interval (``debounce`` seconds, default :data:`DEBOUNCE`):

* a label key pressed less than ``debounce`` after the previous label is ignored;
* a label key pressed less than ``debounce`` after the trial on screen changed (``x``, ``m``,
  an announcement, an undo, a resume) is ignored — and so is a key pressed *before* the
  change but handled after it (the key's own timestamp is compared, not the time it is
  handled), so an announcement never retargets a key press already received.

Undo: a second undo within :data:`CONFIRM_UNDO` seconds of the previous one needs a
confirmation (six fast ``z`` presses must not retract six labels).

Times are ``time.monotonic()`` seconds (Textual's key events carry the same clock). Plain
Python, no Textual.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

__all__ = ["CONFIRM_UNDO", "DEBOUNCE", "KeyGuard"]

DEBOUNCE = 0.4      # seconds; longer than a key repeat's first delay on most systems
CONFIRM_UNDO = 5.0  # seconds in which a further undo asks first


@dataclass
class KeyGuard:
    """Remembers when the last label and the last change of trial happened."""

    debounce: float = DEBOUNCE
    confirm_undo: float = CONFIRM_UNDO
    clock: Callable[[], float] = time.monotonic
    last_label: float = float("-inf")
    last_change: float = float("-inf")
    change_why: str = ""
    last_undo: float = float("-inf")

    def __post_init__(self) -> None:
        if not 0 <= self.debounce <= 10:
            raise ValueError(f"debounce {self.debounce} s: allowed 0..10")

    def now(self, at: float | None = None) -> float:
        return self.clock() if at is None else at

    def labelled(self, at: float | None = None) -> None:
        self.last_label = self.now(at)

    def changed(self, why: str, at: float | None = None) -> None:
        """The trial on screen changed (``why`` says how: shown with an ignored key)."""
        self.last_change, self.change_why = self.now(at), why

    def refuse(self, at: float | None = None) -> str | None:
        """Why a label key pressed at ``at`` does not count, or ``None`` when it does."""
        t = self.now(at)
        if t < self.last_change:
            return (f"key pressed before the trial changed ({self.change_why}) — look at the "
                    f"new trial, then press again")
        if t - self.last_change < self.debounce:
            return (f"the trial changed {1000 * (t - self.last_change):.0f} ms ago "
                    f"({self.change_why}) — look at it, then press again")
        if t - self.last_label < self.debounce:
            return (f"{1000 * (t - self.last_label):.0f} ms after the last label (bounce or "
                    f"key repeat?)")
        return None

    def undo_needs_confirmation(self, at: float | None = None) -> bool:
        return self.now(at) - self.last_undo < self.confirm_undo

    def undone(self, at: float | None = None) -> None:
        self.last_undo = self.now(at)
