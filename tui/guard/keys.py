"""When a key that changes the store may act: the trial must have been *seen*, and a held key
is one press.

Every key that changes the store — a label, ``x`` (not executed), ``z`` (undo), ``Z`` (redo),
``m`` (mode) — asks :meth:`KeyGuard.check` first. Two rules, both on the key event's own
timestamp (the time it was read from the terminal, not the time it is handled):

* **The window.** A key counts only once the trial on screen has been *visible* for
  ``debounce`` seconds (default :data:`DEBOUNCE`). Visible means drawn: the screen calls
  :meth:`shown` after the frame with the trial was painted with nothing over it (no help,
  count matrix, note, palette, too-small screen), and :meth:`hidden` when something covers
  it. Every change of trial and every store change (:meth:`changed`) starts from zero again,
  so a slow frame under load cannot shrink the window: it opens when the frame is drawn.
  Time the same trial was visible before an overlay covered it still counts.
* **Auto-repeat is one press.** A held key arrives as a stream of key events: the first
  repeat after the keyboard's delay (250–660 ms on common desktops), then 25–30 a second.
  A key event of the same key less than ``repeat`` seconds (default :data:`REPEAT`, above the
  longest common delay) after the previous event of that key — counted or refused — is taken
  as a repeat and refused; each refused repeat restarts the interval, so holding a key down
  never produces a second press. To press the same key again, release it and wait
  ``repeat`` seconds (another key is not held back).

Undo also keeps :data:`CONFIRM_UNDO`: a second undo within that time asks first.

Times are ``time.monotonic()`` seconds (Textual's key events carry the same clock); a test
passes its own ``clock``, and then key events are stamped with it (:meth:`event_time`).
Plain Python, no Textual.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["CONFIRM_UNDO", "DEBOUNCE", "REPEAT", "KeyGuard"]

DEBOUNCE = 0.4      # seconds the trial must have been on screen before a key counts
REPEAT = 0.7        # seconds: a same-key event closer than this is auto-repeat (X: 660 ms)
CONFIRM_UNDO = 5.0  # seconds in which a further undo asks first


@dataclass
class KeyGuard:
    """Remembers what is on screen since when, and each store key's last event."""

    debounce: float = DEBOUNCE
    confirm_undo: float = CONFIRM_UNDO
    clock: Callable[[], float] = time.monotonic
    repeat: float = REPEAT
    change_why: str = "start"
    visible_at: float | None = None   # the trial on screen is visible since (None: it is not)
    hidden_why: str = "not drawn yet"
    last_undo: float = float("-inf")
    _seen: float = 0.0                # visible time of this trial before it was covered
    _last_key: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0 <= self.debounce <= 10:
            raise ValueError(f"debounce {self.debounce} s: allowed 0..10")
        if not 0 <= self.repeat <= 5:
            raise ValueError(f"repeat {self.repeat} s: allowed 0..5")

    def now(self, at: float | None = None) -> float:
        return self.clock() if at is None else at

    def event_time(self, event_time: float | None) -> float:
        """The time to judge a key event by: its own (real clock), else the test clock's now."""
        if event_time is None or self.clock is not time.monotonic:
            return self.clock()
        return event_time

    # --- what the screen reports ---------------------------------------------------------
    def changed(self, why: str, at: float | None = None) -> None:
        """The trial on screen changed, or the store did (``why`` is shown with a refusal):
        the window starts again once the new state is drawn (:meth:`shown`)."""
        self.change_why, self._seen = why, 0.0
        self.visible_at, self.hidden_why = None, f"not drawn yet after the change ({why})"

    def hidden(self, why: str, at: float | None = None) -> None:
        """Something covers the trial (a dialog, the too-small screen)."""
        if self.visible_at is not None:
            self._seen = max(0.0, self.now(at) - self.visible_at)
        self.visible_at, self.hidden_why = None, why

    def shown(self, at: float | None = None) -> None:
        """The frame showing the trial, with nothing over it, has been drawn."""
        if self.visible_at is None:
            self.visible_at = self.now(at) - self._seen

    def seen_for(self, at: float | None = None) -> float:
        """Seconds the trial on screen has been visible (0 while it is not)."""
        return 0.0 if self.visible_at is None else max(0.0, self.now(at) - self.visible_at)

    @property
    def active(self) -> bool:
        """False when both rules are off (``debounce`` and ``repeat`` 0: tests, benchmarks)."""
        return self.debounce > 0 or self.repeat > 0

    # --- the question ----------------------------------------------------------------------
    def check(self, key: str, at: float | None = None) -> str | None:
        """Why ``key`` pressed at ``at`` may not act, or ``None`` when it may.

        Every call counts as an event of ``key`` for the auto-repeat rule."""
        t = self.now(at)
        prev = self._last_key.get(key)
        self._last_key[key] = max(t, prev) if prev is not None else t
        if prev is not None and 0 <= t - prev < self.repeat:
            return (f"auto-repeat ({1000 * (t - prev):.0f} ms after the previous {key}: a held "
                    f"or bouncing key) — release it, then press again")
        if self.debounce <= 0:
            return None
        if self.visible_at is None:
            return f"the trial is not on screen ({self.hidden_why}) — look at it, then press again"
        if t < self.visible_at:
            return (f"key pressed before the trial was on screen ({self.change_why}) — look at "
                    f"it, then press again")
        if t - self.visible_at < self.debounce:
            return (f"the trial has been on screen only {1000 * (t - self.visible_at):.0f} ms "
                    f"({self.change_why}) — look at it, then press again")
        return None

    def refuse(self, at: float | None = None) -> str | None:
        """The window alone (no key): why a key at ``at`` would not count, or ``None``."""
        saved = dict(self._last_key)
        try:
            return self.check("\0", at)
        finally:
            self._last_key = saved

    # --- undo ------------------------------------------------------------------------------
    def undo_needs_confirmation(self, at: float | None = None) -> bool:
        return self.now(at) - self.last_undo < self.confirm_undo

    def undone(self, at: float | None = None) -> None:
        self.last_undo = self.now(at)
