"""StopSignals: the stop flag of serve and follow, raised by SIGINT / SIGTERM in a handler that
only records the signal (runtime/commands/stopping.py)."""

import os
import signal
import threading
import time

import pytest

from graspaff.runtime.commands.stopping import POLL_SECONDS, StopSignals


def test_sigterm_is_seen_by_a_waiting_loop_within_the_poll_and_means_exit_0():
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as stop:
        assert not stop.is_set() and stop.wait(0.05) is False
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
        t0 = time.monotonic()
        assert stop.wait(30) is True
        assert time.monotonic() - t0 < 0.05 + POLL_SECONDS + 1.0
        assert stop.received == signal.SIGTERM and stop.exit_status() == 0
    assert signal.getsignal(signal.SIGTERM) is before        # restored on exit


def test_sigint_means_exit_130_and_never_raises_keyboardinterrupt():
    before = signal.getsignal(signal.SIGINT)
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100):                # the handler runs at the next bytecode boundary
            if stop.is_set():
                break
            time.sleep(0.01)
        assert stop.received == signal.SIGINT and stop.exit_status() == 130
    assert signal.getsignal(signal.SIGINT) is before


def test_an_ignored_sigint_stays_ignored_and_sigint_false_leaves_it_alone():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopSignals():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        signal.signal(signal.SIGINT, signal.default_int_handler)
        stop = StopSignals().install(sigint=False)
        try:
            assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
            assert signal.getsignal(signal.SIGTERM) == stop._record
        finally:
            stop.restore()
    finally:
        signal.signal(signal.SIGINT, before)


def test_set_stops_and_a_timeout_returns_false_off_the_main_thread_too():
    stop, seen = StopSignals(), []
    t = threading.Thread(target=lambda: seen.append((stop.install()._previous, stop.wait(0.05))))
    t.start()
    t.join()
    assert seen == [({}, False)]            # no handler off the main thread; the timeout ran out
    stop.set()
    assert stop.is_set() and stop.wait(0) is True and stop.exit_status() == 0


@pytest.mark.parametrize("timeout", [0.0, 0.25])
def test_wait_returns_after_its_timeout(timeout):
    stop = StopSignals()
    t0 = time.monotonic()
    assert stop.wait(timeout) is False
    assert timeout <= time.monotonic() - t0 < timeout + 1.0
