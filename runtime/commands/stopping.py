"""Stopping a long-running command on a signal, safely: ``serve`` and ``follow``.

:class:`StopSignals` is the stop flag those commands wait on (``is_set``, ``wait``, ``set``,
like a :class:`threading.Event`) and installs the handlers that raise it: SIGTERM (a service
manager: exit 0) and SIGINT (Ctrl-C: exit 130, the shell's convention). A handler only
records the signal number; the waiting loop sees it within :data:`POLL_SECONDS`. Nothing
more happens in the handler because it runs in the main thread between two bytecodes,
perhaps while that thread holds the very lock an Event's ``set`` would take (a deadlock),
and a KeyboardInterrupt can surface anywhere on the shutdown path.

A SIGINT that was ignored when the process started (``nohup cmd &``, a background job of
a script) stays ignored, as Python itself leaves it: Ctrl-C in that terminal is not meant for
the command. Off the main thread no handler can be installed and nothing is changed.
"""

from __future__ import annotations

import signal
import threading
import time

__all__ = ["POLL_SECONDS", "StopSignals"]

POLL_SECONDS = 0.1  # how soon a recorded signal is seen by a waiting loop


class StopSignals:
    """A stop flag raised by :meth:`set` or by SIGINT / SIGTERM once :meth:`install` ran;
    :meth:`restore` puts the previous handlers back (also on ``with`` exit)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._event = threading.Event()
        self._previous: dict[int, object] = {}

    def install(self, sigint: bool = True) -> "StopSignals":
        """The handlers: SIGTERM, and SIGINT unless ``sigint`` is False (then Ctrl-C stays a
        KeyboardInterrupt: ``follow`` is stopped by it even mid-learning)."""
        if threading.current_thread() is not threading.main_thread():
            return self
        for sig in (signal.SIGINT, signal.SIGTERM):
            if sig == signal.SIGINT and (not sigint or signal.getsignal(sig) is signal.SIG_IGN):
                continue
            self._previous[sig] = signal.signal(sig, self._record)
        return self

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> "StopSignals":
        return self.install()

    def __exit__(self, *exc) -> None:
        self.restore()

    def _record(self, signum, _frame) -> None:
        self.received = signum          # an attribute store: safe in a handler

    def set(self) -> None:
        self._event.set()

    def is_set(self) -> bool:
        return self.received is not None or self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Until set or a signal, at most ``timeout`` seconds; True when stopped."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.is_set():
            left = POLL_SECONDS if end is None else min(POLL_SECONDS, end - time.monotonic())
            if left <= 0:
                break
            self._event.wait(left)
        return self.is_set()

    def exit_status(self) -> int:
        """130 after SIGINT, else 0 (SIGTERM, :meth:`set`, a duration that ran out)."""
        return 130 if self.received == signal.SIGINT else 0
