"""Issue 22 in a real terminal (tmux): a label key held down with a desktop's auto-repeat
(each repeat a separate key event, as the terminal delivers it) records one label; on the
too-small screen no key changes the store."""

from __future__ import annotations

import time

import pytest

from graspaff.store import TrialStore

from tmux_term import term, needs_tmux, tui_argv  # noqa: F401 (term: fixture)

pytestmark = [*needs_tmux, pytest.mark.skipif(pytest.importorskip("textual") is None,
                                              reason="textual missing")]

GAP = 0.8  # more than the window (0.4 s) and the repeat interval (0.7 s)


def _effective(path) -> list[int]:
    with TrialStore.open(path) as s:
        return [t.trial_id for t in s.effective_trials()]


def hold(term, key: str, seconds: float, delay: float, rate: float) -> int:
    """Send ``key`` as a held key: once, again after ``delay``, then ``rate`` a second."""
    term.keys(key)
    t0 = time.monotonic()
    time.sleep(delay)
    sent = 1
    while time.monotonic() - t0 < seconds:
        term.keys(key)
        sent += 1
        time.sleep(max(0.0, 1 / rate - 0.004))  # a tmux call takes a few ms itself
    return sent


@pytest.mark.parametrize("delay,rate", [(0.66, 25),  # X.org's default
                                        pytest.param(0.25, 30, marks=pytest.mark.slow)])
def test_holding_a_label_key_records_one_label(term, tmp_path, delay, rate):
    store = tmp_path / "s.sqlite"
    term.run(tui_argv(store))
    term.wait_for(r"plan \d+/\d+")
    time.sleep(GAP)
    sent = hold(term, "1", 2.0, delay, rate)
    assert sent >= 15  # (fewer than the rate gives when tmux itself is slow)
    term.wait_for(r"recorded #1\b")
    term.wait_for(r"key 1 NOT recorded: auto-repeat")
    time.sleep(0.5)  # anything still queued is handled
    assert _effective(store) == [1], term.screen()
    time.sleep(GAP)  # released; pressed again: a second label
    term.keys("1")
    term.wait_for(r"recorded #2\b")


def test_no_key_changes_the_store_on_the_too_small_screen(term, tmp_path):
    store = tmp_path / "s.sqlite"
    term.run(tui_argv(store))
    term.wait_for(r"plan \d+/\d+")
    for k, n in (("1", 1), ("2", 2)):
        time.sleep(GAP)
        term.keys(k)
        term.wait_for(rf"recorded #{n}\b")
    term.resize(79, 24)
    term.wait_for(r"it is 79×24: no label is taken")
    with TrialStore.open(store) as s:
        before = (s.count(), s.connection.execute("SELECT * FROM plan_state").fetchall())
    for k in ("z", "x", "m", "Z", "3", "n", "N"):
        time.sleep(GAP)
        term.keys(k)
        term.wait_for(rf"it is 79×24: key {k} NOT")
    with TrialStore.open(store) as s:
        after = (s.count(), s.connection.execute("SELECT * FROM plan_state").fetchall())
    assert after == before and _effective(store) == [1, 2]
