"""The labelling screen of issue 13 through Textual's pilot: keys that never vanish, the
too-small screen, the trial banner, operator and counts, blind mode, help, another schema."""

from __future__ import annotations

import pytest

pytest.importorskip("textual")

from graspaff.schema import parse_schema  # noqa: E402
from graspaff.store import TrialStore  # noqa: E402
from graspaff.tui.app import GraspaffApp  # noqa: E402
from graspaff.tui.view.dialogs import ConfirmDialog, ErrorDialog  # noqa: E402
from graspaff.tui.guard import KeyGuard  # noqa: E402
from graspaff.tui.plan import Plan, PlanSettings  # noqa: E402
from graspaff.tui.view.screens import CountsScreen, HelpScreen  # noqa: E402
from graspaff.tui.session import Session  # noqa: E402

from helpers import FakeTable, schema_toml  # noqa: E402
from test_schema import OTHER  # noqa: E402

SIZE = (80, 24)


def make_app(store, objects=("cup", "dvd"), debounce=0.0, operator_note="", **kw):
    plan = Plan.create(store, PlanSettings(objects, 1, 1, seed=2))
    session = Session(store, plan, operator="ann", guard=KeyGuard(debounce=debounce, repeat=0), **kw)
    return GraspaffApp(session, operator_note=operator_note)


def text(app, selector: str) -> str:
    content = app.label_screen.query_one(selector).content
    return content.plain if hasattr(content, "plain") else str(content)


async def test_label_keys_in_any_dialog_say_not_recorded(store):
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("1")
        assert text(app, "#status").startswith("recorded #1")
        for opener, kind in (("question_mark", HelpScreen), ("c", CountsScreen)):
            await pilot.press(opener)
            assert isinstance(app.screen, kind)
            await pilot.press("2")
            refused = app.screen.query_one(".-refused")
            assert refused.display and "key 2 NOT recorded — close the dialog" in str(
                refused.content)
            await pilot.press("escape")
            assert "key 2 NOT recorded: it was pressed while a dialog was open" in \
                text(app, "#status")
        app.push_screen(ErrorDialog("Rebuild failed — the old table stays", "boom"))
        await pilot.pause()
        await pilot.press("s")  # a state's letter key too
        assert "key s NOT recorded" in str(app.screen.query_one(".-refused").content)
        await pilot.press("escape")
        assert store.count()["trials"] == 1


async def test_second_undo_asks_and_y_confirms(store):
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("1", "2", "3")
        await pilot.press("z", "z")
        assert isinstance(app.screen, ConfirmDialog)
        assert "Undo #2 too?" in str(app.screen.query_one("#confirm-question").content)
        await pilot.press("1")  # a label key in the question: refused, not an answer
        assert isinstance(app.screen, ConfirmDialog) and store.retracted_ids() == {3}
        await pilot.press("y")
        assert store.retracted_ids() == {2, 3}
        assert text(app, "#status").startswith("undone #2")
        await pilot.press("Z")
        assert "(redo of #2)" in text(app, "#status")


async def test_too_small_takes_no_label(store):
    app = make_app(store)
    async with app.run_test(size=(40, 12)) as pilot:
        await pilot.pause()
        assert app.label_screen.too_small
        assert "terminal too small (need 80×24)" in str(
            app.label_screen.query_one("#too-small").content)
        await pilot.press("1")
        assert store.count()["trials"] == 0
        assert "key 1 NOT recorded" in str(app.label_screen.query_one("#too-small").content)
        await pilot.resize_terminal(80, 24)
        await pilot.pause()
        assert not app.label_screen.too_small
        await pilot.press("1")
        assert store.count()["trials"] == 1


async def test_banner_operator_counts_and_lasting_marks(store):
    app = make_app(store, table=FakeTable((0.95, 0.04, 0.01), support=9),
                   operator_note="login name: --operator NAME")
    async with app.run_test(size=SIZE) as pilot:
        panel = text(app, "#trial")
        assert panel.startswith(" TRIAL item 1/16   cup · ")
        assert "operator ann ⚠ login name" in text(app, "#info")
        await pilot.press("3")  # contradicts the confident table
        assert "◀ NEW TRIAL" in text(app, "#trial") and "◀ changed" in text(app, "#trial")
        await pilot.press("1", "1")
        assert "labels stable 2 unstable 0 lost 1" in text(app, "#info")
        latest = text(app, "#latest").splitlines()
        assert latest[0].split()[:4] == ["#", "object", "action", "label"]
        marked = [ln for ln in latest[1:] if "⚠" in ln]
        assert len(marked) == 1 and marked[0].startswith("1 ")  # the mark stays on #1
        # Counts by outcome on the counts screen.
        await pilot.press("c")
        row = app.screen.query_one("#counts").get_row_at(0)
        assert row[0] == "cup" and sorted(c for c in row[1:-1] if c != "·") == \
            ["0/0/1", "1/0/0", "1/0/0"]


async def test_large_terminal_shows_block_letters_and_more_labels(store):
    for _ in range(30):
        store.add_trial((0,) * store.schema.n, object="cup")
    app = make_app(store)
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.pause()
        panel = text(app, "#trial")
        assert sum("██" in line for line in panel.splitlines()) >= 5
        assert len(text(app, "#latest").splitlines()) > 15


async def test_blind_mode_hides_the_prediction_until_recorded(store):
    app = make_app(store, table=FakeTable((0.95, 0.04, 0.01), support=9), blind=True)
    async with app.run_test(size=SIZE) as pilot:
        assert "stable 0.95" not in text(app, "#trial")
        assert "hidden (blind mode)" in text(app, "#trial")
        await pilot.press("1")
        assert "the table said stable 0.95" in text(app, "#status")
        assert "(blind)" in text(app, "#progress")


async def test_every_binding_is_in_the_footer_or_the_help(store):
    from textual.widgets._footer import FooterKey
    app = make_app(store)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        from graspaff.tui.view.label import LabelScreen
        footer = {k.key_display for k in app.screen.query(FooterKey)}
        bindings = set(app.label_screen.label_keys)
        bindings |= {k for b in LabelScreen.BINDINGS + GraspaffApp.BINDINGS
                     for k in b.key.split(",")}
        await pilot.press("question_mark")
        help_text = str(app.screen.query(".-refused").first().parent.children[1].content)
        in_help = {k.strip() for line in help_text.splitlines() if line.startswith("  ")
                   for k in line[:13].split(",") if k.strip()}
        for key in bindings:
            shown = {"question_mark": "?"}.get(key, key)
            assert shown in footer or shown in in_help, (key, in_help)
        assert {"c", "N", "Z", "r", "q"} <= in_help


async def test_another_schema_through_the_pilot(tmp_path):
    schema = parse_schema(OTHER, source="other.toml")
    with TrialStore(tmp_path / "o.sqlite", schema) as store:
        app = make_app(store, objects=("ball", "brick"))
        async with app.run_test(size=SIZE) as pilot:
            assert "TRIAL item 1/24" in text(app, "#trial")
            await pilot.press("3")  # the goal 'moved' has three states
            assert text(app, "#status").startswith("recorded #1 far — ")
            await pilot.press("x", "m")
            assert app.session.current.source == "suggest"
            assert "labels none 0 near 0 far 1" in text(app, "#info")


async def test_counts_legend_stays_on_screen_at_80x24(store):
    plan = Plan.create(store, PlanSettings(tuple(o.name for o in store.schema.catalog)))
    app = GraspaffApp(Session(store, plan, operator="ann", guard=KeyGuard(debounce=0, repeat=0)))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("1", "c")
        await pilot.pause()
        legend = app.screen.query_one("#legend")
        assert legend.region.height >= 3 and legend.region.bottom <= SIZE[1] - 1
        assert "stable/unstable/lost labels" in str(legend.content)
        assert app.screen.query_one("#counts").row_count == 21  # scrolls, all rows there


async def test_a_bounced_x_skips_one_trial_only(store):
    clock = [100.0]
    plan = Plan.create(store, PlanSettings(("cup", "dvd"), 1, 1, seed=2))
    app = GraspaffApp(Session(store, plan, operator="ann",
                              guard=KeyGuard(debounce=0.4, clock=lambda: clock[0])))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        clock[0] += 1  # the start has been on screen a while
        first = app.session.current
        await pilot.press("x", "x")  # a bounce: the second x is a repeat
        assert "key x NOT taken: auto-repeat" in text(app, "#status")
        assert app.session._deferrals == {first.plan_item: 1}


async def test_the_prediction_shows_its_credible_interval(store):
    """With a table that stores intervals (format 2), the desired state's probability is
    shown with its interval, exactly the table's."""
    from graspaff.runtime import default_table_path, load_table
    table = load_table(default_table_path())
    app = make_app(store, table=table)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        spec = app.session.current
        lo, hi = table.interval(tuple(spec.features), spec.action)
        assert f"[{lo:.2f}–{hi:.2f}]" in text(app, "#trial")


KITCHEN = schema_toml(
    "kitchen",
    [("tool", "action", ["tongs", "spatula"]), ("pan", "object", ["small", "big"]),
     ("food", "object", ["egg", "steak"]), ("grip", "effect", ["firm", "loose"]),
     ("result", "effect", ["stable", "slips", "drops"])],
    goal="result", state="stable", weights={"stable": 3, "slips": -1, "drops": -4},
    objects={"omelette": ["small", "egg"], "roast": ["big", "steak"]})


def test_state_keys_take_the_first_free_letter():
    from graspaff.tui.view.screens import keys_text, state_keys
    names = [type("S", (), {"name": n})() for n in ("stable", "slips", "drops")]
    assert state_keys(names) == [["1", "s"], ["2", "l"], ["3", "d"]]
    assert keys_text(names) == "1/s stable, 2/l slips, 3/d drops"
    grasp = [type("S", (), {"name": n})() for n in ("stable", "unstable", "lost")]
    assert state_keys(grasp) == [["1", "s"], ["2", "u"], ["3", "l"]]
    # every letter taken (q, x, n... are bindings; 'nx' has none free): the number only
    assert state_keys([type("S", (), {"name": "nx"})()]) == [["1"]]


async def test_an_own_schemas_states_get_keys_shown_and_refused_keys_say_so(tmp_path):
    schema = parse_schema(KITCHEN, source="kitchen.toml")
    with TrialStore(tmp_path / "k.sqlite", schema) as store:
        app = make_app(store, objects=("omelette", "roast"))
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause()
            assert "1/s stable, 2/l slips, 3/d drops" in text(app, "#status")
            await pilot.press("u")                      # no state of this goal
            status = text(app, "#status")
            assert "key u NOT recorded: not a label key" in status
            assert "1/s stable, 2/l slips, 3/d drops" in status
            await pilot.press("l")                      # slips, by its letter
            assert text(app, "#status").startswith("recorded #1 slips — ")
            await pilot.press("question_mark")
            help_text = str(app.screen.query(".-refused").first().parent.children[1].content)
            assert "2, l" in help_text and "label slips" in help_text and "3, d" in help_text
