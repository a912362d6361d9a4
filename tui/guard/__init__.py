"""When a key that changes the store may act (see :mod:`graspaff.tui.guard.keys`)."""

from graspaff.tui.guard.keys import CONFIRM_UNDO, DEBOUNCE, REPEAT, KeyGuard

__all__ = ["CONFIRM_UNDO", "DEBOUNCE", "REPEAT", "KeyGuard"]
