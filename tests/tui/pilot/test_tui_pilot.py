"""The Textual app driven by key presses (posting-style pilot tests), at 80×24."""

from __future__ import annotations

import sqlite3
import threading

import pytest

pytest.importorskip("textual")

from textual.command import CommandPalette  # noqa: E402

from graspaff.tui.app import GraspaffApp  # noqa: E402
from graspaff.tui.view.dialogs import ErrorDialog, NoteDialog  # noqa: E402
from graspaff.tui.guard import KeyGuard  # noqa: E402
from graspaff.tui.plan import Plan, PlanSettings  # noqa: E402
from graspaff.tui.view.screens import CountsScreen, HelpScreen  # noqa: E402
from graspaff.tui.session import Session  # noqa: E402

from helpers import FakeTable  # noqa: E402

SIZE = (80, 24)
CONFIDENT = (0.95, 0.04, 0.01)   # the table the tests label against: stable 0.95, support 9


def make_app(store, objects=("cup",), reps=1, table=None, debounce=0.0, session_kw=None, **kw):
    """The app on a new plan; ``debounce`` 0 unless a test is about it (keys come fast)."""
    plan = Plan.create(store, PlanSettings(objects, reps, reps, seed=2))
    return GraspaffApp(Session(store, plan, operator="ann", table=table,
                               guard=KeyGuard(debounce=debounce, repeat=0), **(session_kw or {})), **kw)


def text(app, selector: str) -> str:
    content = app.label_screen.query_one(selector).content
    return content.plain if hasattr(content, "plain") else str(content)


async def wait_for(pilot, cond, tries=200):
    for _ in range(tries):
        if cond():
            return
        await pilot.pause(0.02)
    raise AssertionError("condition not reached")


async def test_full_small_plan_by_key_presses(schema, store):
    app = make_app(store)
    keys = ["1", "u", "3", "s", "2", "l", "1", "2"]  # numbers and letters, 8 actions
    expect = [0, 1, 2, 0, 1, 2, 0, 1]
    async with app.run_test(size=SIZE) as pilot:
        assert "plan item 1 of 8" in text(app, "#trial")
        planned = [(i.object, i.action_index) for i in app.session.plan.items]
        shown = []
        for k in keys:
            cur = app.session.current
            shown.append((cur.object, cur.action))
            await pilot.press(k)
            status = text(app, "#status")
            assert status.startswith("recorded #")
            tid = int(status.split("#")[1].split()[0])
            # The id on screen is committed: another connection sees it.
            assert sqlite3.connect(store.path).execute(
                "SELECT COUNT(*) FROM trials WHERE id = ?", (tid,)).fetchone()[0] == 1
        assert "plan is complete" in text(app, "#trial")
        assert "plan 8/8" in text(app, "#progress")
    assert shown == planned
    g = schema.goal_index
    assert [t.codes[g] for t in store.effective_trials()] == expect
    assert Plan.active(store).progress(Plan.active(store).done_items(store)).complete


async def test_undo_and_not_executed(store):
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        first = app.session.current
        await pilot.press("3")
        await pilot.press("z")
        assert text(app, "#status").startswith("undone #1")
        assert app.session.current.plan_item == first.plan_item
        assert store.retracted_ids() == {1} and store.count()["trials"] == 1
        await pilot.press("backspace")  # not an undo key any more (too easy to hit)
        assert text(app, "#status").startswith("undone #1")
        assert store.retracted_ids() == {1}
        # Not executed: nothing written, the next item comes, the skipped one stays planned.
        await pilot.press("x")
        assert store.count()["trials"] == 1
        assert "stays planned" in text(app, "#status")
        assert app.session.current.plan_item != first.plan_item
        assert "plan 0/8" in text(app, "#progress")


async def test_note_goes_with_the_next_label_and_input_swallows_keys(store):
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("n")
        assert isinstance(app.screen, NoteDialog)
        await pilot.press(*"slid 1 cm")  # '1' and 's' type into the note, they do not label
        assert store.count()["trials"] == 0
        await pilot.press("enter")
        assert "slid 1 cm" in text(app, "#trial")
        await pilot.press("2")
        assert "note: slid 1 cm" in text(app, "#status")
        assert store.effective_trials()[-1].note == "slid 1 cm"
        # A note on the last label: a correction with the same codes.
        await pilot.press("N")  # shows the existing note for editing, cursor at its end
        assert isinstance(app.screen, NoteDialog)
        assert app.screen.query_one("#note-input").value == "slid 1 cm"
        await pilot.press(*", wet", "enter")
        eff = store.effective_trials()
        assert len(eff) == 1 and eff[0].note == "slid 1 cm, wet" and eff[0].trial_id == 2
        assert store.retracted_ids() == {1}
        # Escape cancels without changing anything.
        await pilot.press("n", "x", "escape")
        assert app.session.pending_note == "" and store.count()["trials"] == 2


async def test_contradiction_warning(store):
    app = make_app(store, table=FakeTable(CONFIDENT, support=9))
    async with app.run_test(size=SIZE) as pilot:
        assert "stable 0.95" in text(app, "#trial") and "support 9" in text(app, "#trial")
        await pilot.press("1")
        assert "contradicts" not in text(app, "#status")
        await pilot.press("3")
        status = text(app, "#status")
        assert status.startswith("recorded #2")
        assert "contradicts the table: it predicted stable 0.95" in status
        assert app.label_screen.query_one("#status").has_class("-warning")


async def test_rebuild_while_labelling_switches_the_table(store):
    release = threading.Event()
    new_table = FakeTable((0.1, 0.2, 0.7), support=33)

    def rebuild(progress):
        progress("rebuild: learning (1/2)")
        assert release.wait(10)
        progress("rebuild: writing (2/2)")
        return new_table, None

    app = make_app(store, table=FakeTable(CONFIDENT, support=9), rebuild=rebuild)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("r")
        await wait_for(pilot, lambda: "learning (1/2)" in text(app, "#progress"))
        assert app.rebuilding
        # The UI stays responsive: labels are recorded while the worker runs.
        for k in ("1", "2", "3"):
            await pilot.press(k)
            assert text(app, "#status").startswith("recorded #")
        assert store.count()["effective"] == 3
        await pilot.press("r")
        assert "already running" in text(app, "#status")
        assert "stable 0.95" in text(app, "#trial")  # still the old table
        await pilot.press("1")
        release.set()
        await wait_for(pilot, lambda: not app.rebuilding)
        assert app.session.table is new_table
        assert "lost 0.70" in text(app, "#trial") and "support 33" in text(app, "#trial")
        assert "tables rebuilt" in text(app, "#progress")
        assert text(app, "#status").startswith("recorded #4")  # not overwritten


async def test_rebuild_failure_keeps_the_old_table(store):
    old = FakeTable(CONFIDENT, support=9)

    def rebuild(progress):
        raise RuntimeError("pgmpy exploded")

    app = make_app(store, table=old, rebuild=rebuild)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("r")
        await wait_for(pilot, lambda: isinstance(app.screen, ErrorDialog))
        msg = app.screen.query_one("#error-message").content
        assert "pgmpy exploded" in str(msg)
        await pilot.press("enter")
        assert app.session.table is old and not app.rebuilding
        assert "FAILED" in text(app, "#progress")
        await pilot.press("1")
        assert text(app, "#status").startswith("recorded #1")


def _label(store, schema, obj, action, state):
    feats = schema.catalog_object(obj).features
    codes = [0] * schema.n
    for i, f in zip(schema.object_vars, feats):
        codes[i] = f
    codes[schema.action_vars[0]], codes[schema.action_vars[1]] = divmod(action, 2)
    codes[schema.goal_index] = state
    store.add_trial(codes, object=obj)


async def test_suggestion_mode_picks_the_uncertain_trial(schema, store):
    # Many consistent labels everywhere except dvd × action 6: one stable, one lost.
    for obj in ("cup", "dvd"):
        for a in range(8):
            if (obj, a) == ("dvd", 6):
                _label(store, schema, obj, a, 0)
                _label(store, schema, obj, a, 2)
            else:
                for _ in range(6):
                    _label(store, schema, obj, a, 1)
    app = make_app(store, objects=("cup", "dvd"))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("m")
        cur = app.session.current
        assert (cur.object, cur.action, cur.source) == ("dvd", 6, "suggest")
        panel = text(app, "#trial")
        assert "suggestion" in app.label_screen.query_one("#trial").border_title
        assert "small precision grasp" in panel and "rotation of the forearm" in panel
        assert "stable 1, lost 1" in panel and "disagree" in panel and "nats" not in panel
        assert "mode: suggest" in text(app, "#progress")
        await pilot.press("2")  # labelled in suggestion mode, linked to the plan item
        assert store.effective_trials()[-1].object == "dvd"
        assert app.session.done  # the plan item of dvd × 6 counts as done
        await pilot.press("m")
        assert app.session.current.source == "plan"


async def test_fits_80x24_with_every_key_in_the_footer(store):
    from textual.widgets._footer import FooterKey
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        keys = list(app.screen.query(FooterKey))
        shown = {k.key_display: k.description for k in keys}
        assert shown == {"1": "stable", "2": "unstable", "3": "lost", "x": "fault", "z": "undo",
                         "n": "note", "m": "mode", "r": "rebuild", "?": "help", "q": "quit"}
        for k in keys:  # nothing cut off at the right edge
            assert 0 <= k.region.x and k.region.right <= SIZE[0], (k.key_display, k.region)
        for sel in ("#trial", "#status", "#progress", "#latest"):
            r = app.label_screen.query_one(sel).region
            assert r.width > 0 and r.height > 0 and r.bottom <= SIZE[1] - 1, (sel, r)


async def test_help_palette_and_counts(store):
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("question_mark")
        assert isinstance(app.screen, HelpScreen)
        await pilot.press("escape")
        await pilot.press("1", "c")
        assert isinstance(app.screen, CountsScreen)
        table = app.screen.query_one("#counts")
        assert table.row_count == 1
        row = table.get_row_at(0)
        assert row[0] == "cup" and row[-1] == "1/8" and "1/0/0" in row[1:-1]
        await pilot.press("escape")
        # The palette runs our commands (none that changes the store: test_tui_pilot_guard).
        await pilot.press("ctrl+p")
        assert isinstance(app.screen, CommandPalette)
        await pilot.press(*"count matrix")
        from textual.command import CommandList
        await wait_for(pilot, lambda: app.screen.query_one(CommandList).option_count > 0
                       and "Count matrix" in str(
                           app.screen.query_one(CommandList).get_option_at_index(0).prompt))
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(app.screen, CountsScreen))


def test_two_follow_links_are_refused_in_one_line(schema):
    """--follow-udp with --follow-yarp: the TUI's own error (not any exception), naming both."""
    from graspaff.tui.errors import LinkError
    from graspaff.tui.link import make_follower
    with pytest.raises(LinkError, match="one of --follow-udp"):
        make_follower(schema, udp="7601", yarp="/x")


async def test_follow_the_robot_over_udp(schema, store):
    import socket

    from graspaff.runtime.protocol.codec import ANNOUNCE, Announce, Layout, encode_request
    from graspaff.tui.link import make_follower

    follow = make_follower(schema, udp="127.0.0.1:0")
    layout = Layout.from_schema(schema)
    app = make_app(store, objects=("cup", "dvd"), follow=follow)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def announce(seq, **kw):
        off, payload = encode_request(Announce(seq=seq, **kw), layout)
        assert off == ANNOUNCE
        tx.sendto(bytes((ANNOUNCE,)) + payload, follow.address)

    try:
        async with app.run_test(size=SIZE) as pilot:
            assert app.session.current.object == "cup"
            announce(7, object_id=layout.catalog_id("dvd"), action=(2, 1))
            await wait_for(pilot, lambda: app.announcements == 1)
            cur = app.session.current
            assert (cur.object, cur.action, cur.source) == ("dvd", 5, "robot")
            assert "robot: NEW TRIAL dvd · large-precision/up-down" in text(app, "#status")
            assert "announced by the robot (seq 7)" in text(app, "#trial")
            await pilot.press("1")
            last = store.effective_trials()[-1]
            item = store.connection.execute("SELECT plan_item FROM trials WHERE id = ?",
                                            (last.trial_id,)).fetchone()[0]
            linked = app.session.plan.item(item)
            assert last.object == "dvd" and (linked.object, linked.action_index) == ("dvd", 5)
            # By features (a catalog object's), then garbage that must be ignored.
            announce(8, features=schema.catalog_object("cup").features, action=(0, 0))
            await wait_for(pilot, lambda: app.announcements == 2)
            assert (app.session.current.object, app.session.current.action) == ("cup", 0)
            # Garbage is shown (what arrived, why refused), not dropped silently.
            tx.sendto(b"\x05garbage!", follow.address)
            await wait_for(pilot, lambda: app.refused_announcements == 1)
            status = text(app, "#status")
            assert "announcement REFUSED — frame 67 61 72 62 61 67 65 21" in status
            assert "still cup · large-power/rotate" in status
            announce(9, features=(0, 0, 0, 0, 0), action=(0, 0))  # no such catalog object
            await wait_for(pilot, lambda: app.announcements == 3)
            status = text(app, "#status")
            assert "REFUSED — features (0, 0, 0, 0, 0), action 0" in status
            assert "match no catalog object" in status
            assert app.session.current.object == "cup"
    finally:
        tx.close()


async def test_follow_the_robot_over_a_virtual_can_bus(schema, store):
    can = pytest.importorskip("can")
    from graspaff.runtime.protocol.codec import ANNOUNCE, DEFAULT_BASE_ID, Announce, Layout, encode_request
    from graspaff.tui.link import make_follower

    channel = f"tui-test-{id(store)}"
    follow = make_follower(schema, can=f"virtual:{channel}")
    layout = Layout.from_schema(schema)
    app = make_app(store, objects=("cup", "dvd"), follow=follow)
    controller = can.Bus(interface="virtual", channel=channel)
    try:
        async with app.run_test(size=SIZE) as pilot:
            _, payload = encode_request(Announce(seq=1, object_id=layout.catalog_id("dvd"),
                                                 action=(3, 0)), layout)
            controller.send(can.Message(arbitration_id=DEFAULT_BASE_ID + ANNOUNCE, data=payload,
                                        is_extended_id=False))
            await wait_for(pilot, lambda: app.announcements == 1)
            assert (app.session.current.object, app.session.current.action) == ("dvd", 6)
    finally:
        controller.shutdown()


async def test_real_rebuild_from_the_store(schema, store, tmp_path):
    pytest.importorskip("pgmpy")
    from graspaff.simulate import simulate_trials
    from graspaff.tui.tables import make_rebuilder
    store.add_trials(simulate_trials(schema, seed=3))
    target = tmp_path / "t.msgpack"
    rebuild = make_rebuilder(store.path, target, schema, networks=("en", "k2"), pool=True)
    app = make_app(store, objects=("cup", "dvd"), rebuild=rebuild)
    async with app.run_test(size=SIZE) as pilot:
        assert "no prediction" in text(app, "#trial")
        await pilot.press("r")
        await pilot.press("2")  # labelling goes on meanwhile
        await wait_for(pilot, lambda: not app.rebuilding, tries=1500)
        assert "tables rebuilt" in text(app, "#progress")
        assert store.count()["trials"] == 759
        table = app.session.table
        assert target.exists() and table.networks == ("en", "k2")
        cur = app.session.current
        st = table.stability(cur.features, cur.action)
        panel = text(app, "#trial")
        for s, p in zip(schema.variable("stability").states, st.probs):
            assert f"{s.name} {p:.2f}" in panel
        assert f"support {st.support}" in panel
        # The suggestion pools by the default network's goal parents (EN: all but colour).
        assert app.session.pool == tuple(schema.index(n) for n in
                                         ("shape", "height", "rigidity", "texture", "grasp", "probe"))


def test_cli_errors_are_one_line(tmp_path, capsys):
    from graspaff.cli import main
    store = str(tmp_path / "t.sqlite")
    cases = [
        (["--objects", "cup,teapot"], "unknown object 'teapot'"),
        (["--reps-min", "4", "--reps-max", "2"], "1 <= reps-min <= reps-max"),
        (["--networks", "en,magic"], "'magic' is not a network"),
        (["--warn-below", "2"], "--warn-below: 2 is out of range; allowed [0, 1]"),
        (["--debounce", "20"], "--debounce: 20 is out of range; allowed [0, 10]"),
        (["--follow-udp", "notaport"], "allowed PORT or HOST:PORT"),
        (["--follow-can", "nochannel"], "allowed INTERFACE:CHANNEL"),
    ]
    from graspaff.runtime import default_table_path
    if default_table_path().exists():  # the shipped table answers for unknown networks
        cases.append((["--network", "nope"], "--network 'nope': the table"))
    for extra, message in cases:
        try:
            rc = main(["tui", "--store", store, *extra])
        except SystemExit as exc:      # refused by the option's type (graspaff.argtypes)
            rc = exc.code
        assert rc == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
