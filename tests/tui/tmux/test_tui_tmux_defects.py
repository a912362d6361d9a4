"""Issue 13's reproduced defects 1-8, each driven as an operator would in a real terminal
(tmux), each showing the new behaviour on screen and in the store."""

from __future__ import annotations

import os
import socket
import subprocess
import time

import pytest

from graspaff.schema import default_schema
from graspaff.store import TrialStore

from tmux_term import term, Terminal, banner, needs_tmux, tui_argv  # noqa: F401 (term: fixture)
from proto_support import free_udp_port

pytestmark = [*needs_tmux, pytest.mark.skipif(pytest.importorskip("textual") is None,
                                              reason="textual missing")]

GAP = 0.8  # more than the window (0.4 s) and the repeat interval (0.7 s)




def _effective(path) -> list[tuple[int, str, str]]:
    with TrialStore.open(path) as s:
        return [(t.trial_id, t.object, t.note) for t in s.effective_trials()]


def _start(term, store, *extra, **kw):
    term.run(tui_argv(store, *extra, **kw))
    term.wait_for(r"plan \d+/\d+")
    time.sleep(GAP)  # the start is a change of trial: keys wait the debounce


def test_1_a_double_press_labels_one_trial_only(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    first = banner(term.screen())
    term.burst("1", "1")  # a bouncing switch: two presses in one write
    term.wait_for(r"recorded #1\b")
    term.wait_for(r"key 1 NOT recorded: auto-repeat \(\d+ ms after the previous 1")
    assert [t[0] for t in _effective(store)] == [1]
    # the next trial is drawn in the frame after "recorded #1" (docs/tui.md): wait for it
    term.wait_for(r"◀ NEW TRIAL")
    assert banner(term.screen()) != first  # the next trial is shown, not labelled
    assert [t[0] for t in _effective(store)] == [1]
    # After a change of trial (x) a key at once is refused too, and says why.
    time.sleep(GAP)
    term.burst("x", "2")
    term.wait_for(r"key 2 NOT recorded: the trial (has been on screen only \d+ ms \(not|is not "
                  r"on screen \(not drawn yet after the change)")
    assert [t[0] for t in _effective(store)] == [1]
    time.sleep(GAP)
    term.keys("2")
    term.wait_for(r"recorded #2\b")


def test_2_undo_confirms_redoes_and_reaches_an_earlier_session(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    for k, n in (("1", 1), ("2", 2), ("3", 3)):
        term.keys(k)
        term.wait_for(rf"recorded #{n}\b")
        time.sleep(GAP)
    term.burst(*"zzzzzz")  # six fast presses: one undo, the rest auto-repeat
    term.wait_for(r"undone #3")
    term.wait_for(r"key z NOT taken: auto-repeat")
    assert [t[0] for t in _effective(store)] == [1, 2]
    time.sleep(GAP)
    term.keys("z")  # a second undo within seconds: a question
    term.wait_for(r"Undo another label\?")
    term.wait_for(r"Undo #2 too\?")
    term.keys("n")
    term.wait_for(r"undo cancelled: #2 stays recorded")
    assert [t[0] for t in _effective(store)] == [1, 2]
    term.keys("BSpace")  # Backspace is no undo key any more, and says so
    term.wait_for(r"z undoes the last label")
    time.sleep(GAP)
    assert [t[0] for t in _effective(store)] == [1, 2]
    term.keys("Z")  # redo
    term.wait_for(r"recorded #4 lost .*\(redo of #3\)")
    assert [t[0] for t in _effective(store)] == [1, 2, 4]
    # A new session of the same operator: undo reaches the last label of the earlier one.
    term.keys("q")
    assert term.exit_status() == 0
    _start(term, store)
    term.keys("z")
    term.wait_for(r"undone #4 from an earlier session \(lost — cup")
    assert [t[0] for t in _effective(store)] == [1, 2]


def test_3_a_note_stays_with_its_trial_and_N_shows_the_old_note(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    term.keys("n")
    term.wait_for(r"Note for the next label of cup")
    term.keys("slipped", "Enter")
    term.wait_for(r"note\s+slipped")
    term.keys("x")  # the robot could not run it: the note must not move to the next trial
    term.wait_for(r'note "slipped" dropped: it was for the trial before')
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    assert _effective(store) == [(1, "cup", "")]
    time.sleep(GAP)
    term.keys("n")
    term.wait_for(r"Note for the next label")
    term.keys("wet", "Enter")
    term.wait_for(r"note\s+wet")
    term.keys("2")
    term.wait_for(r"recorded #2 .*note: wet")
    term.keys("N")  # the existing note is shown for editing, not replaced blindly
    term.wait_for(r"Note of #2, the last label")
    term.wait_for(r"▊?wet")
    term.keys(" surface", "Enter")
    term.wait_for(r"note: wet surface")
    assert _effective(store)[-1][1:] == ("cup", "wet surface")


def test_4_kill_and_restart_show_the_trial_that_was_on_screen(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    time.sleep(GAP)
    term.keys("x")  # a skip (lives in the store now)
    term.wait_for(r"not executed")
    time.sleep(GAP)  # m is a store key too: it waits until the new trial has been seen
    term.keys("m")
    term.wait_for(r"mode: suggest")
    time.sleep(GAP)
    term.keys("m")
    term.wait_for(r"mode: plan")
    before = banner(term.settled())
    term.sigkill()
    _start(term, store)
    after = term.settled()
    assert banner(after) == before and "resumed:" in after
    # Suggestion mode and its trial come back too.
    term.keys("m")
    term.wait_for(r"mode: suggest")
    before = banner(term.settled())
    term.keys("q")
    term.exit_status()
    _start(term, store)
    after = term.settled()
    assert banner(after) == before and "mode: suggest" in after


def test_5_label_keys_in_a_dialog_say_not_recorded(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    # A fresh store with one label: the real rebuild fails (too few trials to learn from)
    # or succeeds; either way the help dialog is a modal over the labelling screen.
    term.keys("?")
    term.wait_for(r"label stable")
    time.sleep(GAP)
    term.keys("2")
    term.wait_for(r"key 2 NOT recorded — close the dialog first")
    term.keys("Escape")
    term.wait_for(r"key 2 NOT recorded: it was pressed while a dialog was open")
    assert "recorded #1" not in term.screen()  # the old line does not pretend it worked
    assert [t[0] for t in _effective(store)] == [1]


def test_5b_rebuild_failed_dialog(term, tmp_path):
    store = tmp_path / "s.sqlite"
    _start(term, store)
    term.keys("r")  # an empty store: the rebuild fails and opens a dialog
    term.wait_for(r"Rebuild failed", timeout=60)
    term.keys("1")
    term.wait_for(r"key 1 NOT recorded — close the dialog first")
    term.keys("Escape")
    term.wait_for(r"key 1 NOT recorded: it was pressed while a dialog was open")
    assert _effective(store) == []


def test_6_invalid_announcements_are_shown_and_never_retarget_a_key(term, tmp_path):
    from graspaff.runtime.protocol.codec import ANNOUNCE, Announce, Layout, encode_request
    layout = Layout.from_schema(default_schema())
    port = free_udp_port()
    store = tmp_path / "s.sqlite"
    # A 2 s debounce: the test must hold on a busy machine (the rule is the same at 0.4 s).
    _start(term, store, "--follow-udp", f"127.0.0.1:{port}", "--debounce", "2")
    time.sleep(2)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(payload: bytes) -> None:
        tx.sendto(bytes((ANNOUNCE,)) + payload, ("127.0.0.1", port))
    try:
        before = banner(term.screen())
        payload = bytearray(encode_request(Announce(seq=4, object_id=layout.catalog_id("cup"),
                                                    action=(0, 0)), layout)[1])
        payload[2] = 30  # catalog id 30: there is no such object
        send(bytes(payload))
        term.wait_for(r"announcement REFUSED — frame 04 00 1e")
        assert banner(term.screen()) == before
        # An announcement, and the operator's key 100 ms later: not put on the new trial.
        time.sleep(2.1)
        send(encode_request(Announce(seq=5, object_id=layout.catalog_id("dvd"),
                                     action=(2, 1)), layout)[1])
        time.sleep(0.1)
        term.keys("1")
        term.wait_for(r"key 1 NOT recorded: (the trial has been on screen only \d+ ms|key "
                      r"pressed before the trial was on screen|the trial is not on screen)")
        assert "dvd · large-precision · up-down" in term.screen()
        assert _effective(store) == []
        time.sleep(2.1)
        term.keys("1")
        term.wait_for(r"recorded #1 stable — dvd")
    finally:
        tx.close()


def test_7_too_small_takes_no_label_and_a_large_terminal_uses_its_rows(term, tmp_path):
    store = tmp_path / "s.sqlite"
    with TrialStore(store, default_schema()) as s:  # 30 labels already in the store
        for _ in range(30):
            s.add_trial((0,) * s.schema.n, object="cup", operator="old")
    term.resize(40, 12)
    term.run(tui_argv(store))
    term.wait_for(r"terminal too small \(need 80×24\)\s+it is 40×12: no label is taken")
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"it is 40×12: key 1 NOT recorded")
    assert len(_effective(store)) == 30
    term.resize(160, 48)
    term.wait_for(r"Latest labels")
    screen = term.settled()
    assert sum("██" in line for line in screen.splitlines()) >= 5  # block letters
    ids = [int(x) for x in __import__("re").findall(r"│ (\d+)\s+cup ", screen)]
    assert len(ids) >= 15 and ids[0] == 30  # more than 8 labels: the rows are used
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"recorded #31\b")


def _damage(path) -> None:
    with TrialStore(path, default_schema()) as s:
        for _ in range(400):
            s.add_trial((0,) * s.schema.n, object="cup")
        s.connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    with open(path, "r+b") as f:  # the header (page 1) stays valid
        f.seek(4096 * 3)
        f.write(b"\xa5" * 4096 * 2)


def test_8_damaged_or_read_only_store_is_one_line_and_exit_2(term, tmp_path, capsys):
    bad = tmp_path / "bad.sqlite"
    _damage(bad)
    term.run(tui_argv(bad))
    assert term.exit_status() == 2
    out = term.screen(joined=True)
    assert "the store is damaged (" in out and "Traceback" not in out, out
    from graspaff.cli import main
    assert main(["tui", "--store", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the store is damaged (" in err, err
    # Read-only, with a plan already present and without one.
    for with_plan in (True, False):
        ro = tmp_path / f"ro{int(with_plan)}.sqlite"
        with TrialStore(ro, default_schema()) as s:
            if with_plan:
                from graspaff.tui.plan import Plan, PlanSettings
                Plan.create(s, PlanSettings(("cup", "dvd"), 1, 1))
            s.connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        undo = _make_read_only(ro)
        try:
            term.run(tui_argv(ro))
            assert term.exit_status() == 2
            out = term.screen(joined=True)
            assert "the store cannot be written" in out and "Traceback" not in out, out
            # The same as a plain command: one line on stderr, exit status 2.
            from graspaff.cli import main
            assert main(["tui", "--store", str(ro)]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "the store cannot be written" in err, err
        finally:
            undo()


def _make_read_only(path):
    """chmod for a normal user; root ignores modes, so the immutable flag instead."""
    if os.geteuid() != 0:
        os.chmod(path, 0o444)
        return lambda: os.chmod(path, 0o644)
    done = subprocess.run(["chattr", "+i", str(path)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"running as root and chattr +i failed ({done.stderr.strip()!r}): "
                    f"cannot make a read-only store")
    return lambda: subprocess.run(["chattr", "-i", str(path)], check=True)
