"""The real program in a real terminal: tmux at 80×24, keys in, screen out, SIGKILL at
chosen moments right after the screen says "recorded" (and, with ``-m slow``, at random
moments 30 times or more), restart, and every label the screen had shown as recorded must be
in the store — which must open cleanly — and the trial on screen must come back."""

from __future__ import annotations

import os
import random
import time

import pytest

from graspaff.store import TrialStore

from tmux_term import term, Terminal, banner, check_store, needs_tmux, shown_ids, tui_argv  # noqa: F401 (term: fixture)

pytestmark = [*needs_tmux, pytest.mark.skipif(pytest.importorskip("textual") is None,
                                              reason="textual missing")]

GAP = 0.8  # seconds between keys: more than the window (0.4 s) and the repeat interval (0.7 s)




def _shown_ids(screen):
    return shown_ids(screen)


def _check_store(path, shown, retracted=frozenset()):
    effective = check_store(path, set(shown))
    with TrialStore.open(path) as store:
        assert set(retracted) <= store.retracted_ids()
    return effective


def test_sigkill_right_after_recorded_loses_nothing(term, tmp_path):
    store = tmp_path / "trials.sqlite"
    argv = tui_argv(store)
    shown: set[int] = set()

    # Moment 1: the very first label, killed as soon as it is shown.
    term.run(argv)
    term.wait_for(r"plan item 1 of 16")
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    term.sigkill()
    shown |= _shown_ids(term.screen())
    assert shown == {1}
    _check_store(store, shown)

    # Moment 2: after a restart the plan resumes; two quick labels, killed after the second.
    term.run(argv)
    term.wait_for(r"resumed plan #1")
    term.wait_for(r"plan 1/16")
    time.sleep(GAP)  # a resume is a change of trial: keys wait the debounce
    term.keys("2")
    term.wait_for(r"recorded #2\b")
    time.sleep(GAP)
    term.keys("l")
    term.wait_for(r"recorded #3\b")
    term.sigkill()
    shown |= _shown_ids(term.screen())
    assert {1, 2, 3} <= shown
    _check_store(store, shown)

    # Moment 3: a note and a label, killed while a rebuild runs in the background.
    term.run(argv)
    term.wait_for(r"plan 3/16")
    term.keys("n")
    term.wait_for(r"Note for the next label")
    term.keys("slipped", "Enter")
    term.wait_for(r"note\s+slipped")
    term.keys("r")
    time.sleep(GAP)
    term.keys("3")
    term.wait_for(r"recorded #4\b.*note: slipped")
    term.sigkill()
    shown |= _shown_ids(term.screen())
    _check_store(store, shown)
    with TrialStore.open(store) as s:
        assert [t.note for t in s.effective_trials() if t.trial_id == 4] == ["slipped"]
    table = tmp_path / "t.msgpack"
    if table.exists():  # the rebuild may or may not have finished: never a torn file
        from graspaff.runtime import load_table
        load_table(table)

    # A finished rebuild switches the predictions; a restart loads the rebuilt table.
    term.run(argv)
    term.wait_for(r"plan 4/16")
    term.keys("r")
    term.wait_for(r"tables rebuilt")
    term.wait_for(r"support \d+")
    term.sigkill()
    term.run(argv)
    term.wait_for(r"table t\.msgpack")
    term.wait_for(r"support \d+")
    term.sigkill()
    _check_store(store, shown)

    # Moment 4: undo, killed as soon as the screen says so; then a label and an instant kill.
    term.run(argv)
    term.wait_for(r"plan 4/16")
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"recorded #5\b")
    time.sleep(GAP)  # undo is a store key: it waits until the next trial has been seen
    term.keys("z")
    term.wait_for(r"undone #5")
    term.sigkill()
    _check_store(store, shown, retracted={5})
    term.run(argv)
    term.wait_for(r"plan 4/16")
    time.sleep(GAP)
    term.keys("2")
    term.sigkill()  # no wait at all: whatever the screen showed must be stored
    shown_now = _shown_ids(term.screen())
    effective = _check_store(store, shown_now)
    assert {1, 2, 3, 4} <= effective and 5 not in effective


@pytest.mark.slow
def test_sigkill_at_random_moments_loses_nothing_and_resumes_exactly(term, tmp_path, request):
    """≥ 30 SIGKILLs at random moments of a random session (labels with gaps and bursts,
    faults, mode switches, undo with its confirmation, notes). After each: every label the
    screen showed as recorded is in the store; after a kill on a settled screen the restart
    shows the same trial."""
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the random-kill sweep takes minutes: run it with -m slow")
    kills = int(os.environ.get("GRASPAFF_KILLS", "30"))
    rng = random.Random(int(os.environ.get("GRASPAFF_KILL_SEED", "13")))
    store = tmp_path / "trials.sqlite"
    argv = tui_argv(store, objects="cup,dvd,pump", reps=2)
    shown: set[int] = set()
    expect_banner = None
    compared = 0
    for cycle in range(kills):
        term.run(argv)
        term.wait_for(r"plan \d+/48")
        screen = term.settled(0.2)
        if expect_banner is not None:
            assert banner(screen) == expect_banner, (cycle, expect_banner, screen)
            compared += 1
        time.sleep(GAP)
        for _ in range(rng.randint(1, 6)):
            what = rng.choices(["label", "burst", "x", "m", "z", "note"],
                               weights=[6, 1, 1, 1, 1, 1])[0]
            if what == "label":
                term.keys(rng.choice("123sul"))
            elif what == "burst":
                term.burst("1", "1")
            elif what in ("x", "m"):
                term.keys(what)
            elif what == "z":
                term.keys("z")
                time.sleep(0.3)
                if "Undo another label?" in term.screen():
                    term.keys(rng.choice("yn"))
            else:
                term.keys("n")
                term.wait_for(r"Note for the next label|no trial on screen")
                if "Note for the next label" in term.screen():
                    term.keys("note", "Enter")
            time.sleep(rng.choice([0.05, 0.2, GAP, GAP + 0.2]))
        settled = rng.random() < 0.5
        if settled:
            screen = term.settled(0.3)
        else:
            time.sleep(rng.random() * 0.3)
            screen = term.screen()
        term.sigkill()
        shown |= shown_ids(screen)
        check_store(store, shown)
        b = banner(screen)
        expect_banner = b if settled and b and "Undo another" not in screen else None
    assert len(shown) >= kills // 3 and compared >= kills // 6, (len(shown), compared)


def test_a_station_on_postgresql_never_shows_its_password(term, tmp_path, pg_cluster):
    """Issue 35: every byte in the pane — the station screen, an outage, a misspelt URL's
    refusal — is free of the password."""
    import sys

    from pg_cluster import ADMIN_PW
    url = pg_cluster.new_db()
    base = [sys.executable, "-m", "graspaff", "tui", "--objects", "cup,dvd", "--reps-min", "1",
            "--reps-max", "1", "--table", str(tmp_path / "t.msgpack"), "--operator", "tmux",
            "--journal", str(tmp_path / "j.sqlite")]
    term.run([*base, "--store", url, "--station", "cell-1"])
    term.wait_for(r"station cell-1 holds its lease")
    time.sleep(GAP)
    term.keys("1")
    term.wait_for(r"recorded #1\b")
    pg_cluster.stop("immediate")
    try:
        time.sleep(GAP)
        term.keys("2")
        term.wait_for(r"DATABASE UNREACHABLE")
        screens = [term.screen()]
    finally:
        pg_cluster.start()
    term.wait_for(r"uploaded 1 journaled", timeout=60)
    screens.append(term.screen())
    term.keys("q")
    term.exit_status()
    screens.append(term.screen())
    bad = url.replace("postgresql://", "postgresq://")
    term.run([*base, "--store", bad, "--station", "cell-1"])
    assert term.exit_status() == 2
    screens.append(term.screen())
    assert "did you mean postgresql://" in screens[-1]
    for s in screens:
        assert ADMIN_PW not in s
