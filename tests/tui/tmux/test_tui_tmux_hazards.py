"""Issue 22's hazards replayed in a real terminal (tmux) under 2 busy background processes, as
the issue judges them (slow: ``-m slow``). Each one ends with what the store holds."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from graspaff.schema import default_schema
from graspaff.store import TrialStore

from tmux_term import term, needs_tmux, tui_argv  # noqa: F401 (term: fixture)
from proto_support import free_udp_port

pytestmark = [*needs_tmux, pytest.mark.slow,
              pytest.mark.skipif(pytest.importorskip("textual") is None, reason="textual missing")]

GAP = 0.8  # more than the window (0.4 s) and the repeat interval (0.7 s)


@pytest.fixture(autouse=True)
def busy():
    """Two processes that keep both cores busy while the hazard is replayed."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def _effective(path) -> list[tuple[int, str]]:
    with TrialStore.open(path) as s:
        return [(t.trial_id, t.object) for t in s.effective_trials()]


class Robot:
    def __init__(self, port: int):
        from graspaff.runtime.protocol.codec import Layout
        self.layout = Layout.from_schema(default_schema())
        self.port, self.seq = port, 0
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def announce(self, obj: str, action: tuple[int, int]) -> None:
        from graspaff.runtime.protocol.codec import ANNOUNCE, Announce, encode_request
        self.seq += 1
        payload = encode_request(Announce(seq=self.seq, object_id=self.layout.catalog_id(obj),
                                          action=action), self.layout)[1]
        self.tx.sendto(bytes((ANNOUNCE,)) + payload, ("127.0.0.1", self.port))


def _start(term, store, *extra):
    term.run(tui_argv(store, *extra))
    term.wait_for(r"plan \d+/\d+")
    time.sleep(GAP)


@pytest.mark.parametrize("cover", ["help", "counts", "note", "too-small"])
def test_2_a_trial_announced_under_a_cover_takes_no_key_until_seen(term, tmp_path, cover):
    port = free_udp_port()
    store = tmp_path / "s.sqlite"
    _start(term, store, "--follow-udp", f"127.0.0.1:{port}")
    robot = Robot(port)
    opener, waits = {"help": ("?", r"label stable"), "counts": ("c", r"cells:"),
                     "note": ("n", r"Note for the next label"),
                     "too-small": (None, r"it is 79×24")}[cover]
    if opener:
        term.keys(opener)
    else:
        term.resize(79, 24)
    term.wait_for(waits)
    robot.announce("dvd", (2, 1))
    time.sleep(1.5)  # a long time under the cover
    if opener:
        term.keys("Escape")
    else:
        term.resize(80, 24)
    term.wait_for(r"dvd · large-precision · up-down")
    time.sleep(0.15)
    term.keys("1")
    term.wait_for(r"key 1 NOT recorded: (the trial has been on screen only \d+ ms|the trial is "
                  r"not on screen)")
    assert _effective(store) == []
    time.sleep(GAP)
    term.keys("2")
    term.wait_for(r"recorded #1 unstable — dvd")


def test_5_an_unlabelled_announcement_is_kept_on_screen_and_in_the_summary(term, tmp_path):
    port = free_udp_port()
    store = tmp_path / "s.sqlite"
    _start(term, store, "--follow-udp", f"127.0.0.1:{port}")
    robot = Robot(port)
    robot.announce("dvd", (2, 1))
    term.wait_for(r"robot: NEW TRIAL dvd")
    time.sleep(GAP)
    robot.announce("cup", (0, 0))
    term.wait_for(r"dvd · large-precision/up-down was left")
    term.wait_for(r"1 left unlabelled")
    term.keys("q")
    assert term.exit_status() == 0
    term.wait_for(r"1 announced trial\(s\) left unlabelled")
    term.wait_for(r"dvd · large-precision/up-down — replaced by cup")


@pytest.mark.parametrize("typed", [False, True])
def test_6_a_burst_of_store_keys_changes_the_store_once(term, tmp_path, typed):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    if typed:
        for k in "2x1z3m1":
            term.keys(k)
            time.sleep(0.08)
    else:
        term.burst(*"2x1z3m1")
    time.sleep(2.0)  # everything handled (the status line may show a later key's refusal)
    with TrialStore.open(store) as s:
        eff = s.effective_trials()
        retracted = s.retracted_ids()
    if not typed:  # one write: the first key labels, nothing else acts
        assert [t.trial_id for t in eff] == [1] and not retracted
        assert "mode: plan" in term.screen()
        return
    # Typed one by one (each a tmux call: 80 ms and more on a loaded machine): a later key
    # may act, but only once the trial after the previous change had been on screen for
    # the window (so a label never lands within 0.4 s of the previous one).
    import datetime as dt
    at = [dt.datetime.fromisoformat(t.recorded_at) for t in eff]
    assert {t.trial_id for t in eff} | retracted >= {1}
    assert all((b - a).total_seconds() >= 0.4 for a, b in zip(at, at[1:])), at


def test_7_the_palette_runs_no_store_command_and_says_not_recorded(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    time.sleep(GAP)
    term.keys("C-p")
    term.wait_for(r"Search for commands")
    term.keys("u")
    time.sleep(0.5)
    assert "Undo" not in term.screen() and "Not executed" not in term.screen()
    term.keys("2")  # a label key typed into the palette: text, and said so
    term.wait_for(r"key 2 NOT recorded: it was typed into the command palette")
    term.keys("Escape")
    time.sleep(GAP)
    term.keys("C-p")
    term.wait_for(r"Search for commands")
    term.keys("u", "Enter")  # whatever runs (Quit matches "u"): nothing changes the store
    time.sleep(2.0)
    assert _effective(store) == [(1, "cup")]
    with TrialStore.open(store) as s:
        assert not s.retracted_ids()


def test_blank_operator_is_one_line_and_exit_2(term, tmp_path):
    term.run(tui_argv(tmp_path / "s.sqlite", operator="   "))
    assert term.exit_status() == 2
    out = term.history(200)
    assert "--operator '   ': a name is needed" in out and "Traceback" not in out
