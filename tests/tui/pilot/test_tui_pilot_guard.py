"""Issue 22's hazards through Textual's pilot, time driven by a hand-moved clock: a held key,
a trial changed out of sight, keys on the too-small screen, unlabelled announcements, key
bursts, the palette, load before the frame, blind mode, and the small items."""

from __future__ import annotations

import pytest

pytest.importorskip("textual")

from textual.command import CommandList, CommandPalette  # noqa: E402

from graspaff.tui.app import GraspaffApp  # noqa: E402
from graspaff.tui.guard import KeyGuard  # noqa: E402
from graspaff.tui.plan import Plan, PlanSettings  # noqa: E402
from graspaff.tui.session import Session  # noqa: E402
from graspaff.tui.session.summary import summary_lines  # noqa: E402
from graspaff.tui.view.dialogs import ConfirmDialog, NoteDialog  # noqa: E402
from graspaff.tui.view.screens import CountsScreen, HelpScreen  # noqa: E402

from helpers import FakeTable  # noqa: E402

SIZE = (80, 24)


class Clock:
    """A hand-moved monotonic clock: key events and paints are stamped with it."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def make_app(store, clock, objects=("cup", "dvd"), blind=False, table=None):
    plan = Plan.create(store, PlanSettings(objects, 1, 1, seed=2))
    guard = KeyGuard(debounce=0.4, repeat=0.7, clock=clock)
    return GraspaffApp(Session(store, plan, operator="ann", guard=guard, blind=blind,
                               table=table))


def text(app, selector: str) -> str:
    content = app.label_screen.query_one(selector).content
    return content.plain if hasattr(content, "plain") else str(content)


def labels(store) -> list[tuple[int, str, int]]:
    return [(t.trial_id, t.object, t.codes[store.schema.goal_index])
            for t in store.effective_trials()]


async def press(pilot, clock, dt: float, *keys: str) -> None:
    """Move the clock by ``dt``, press ``keys``, let the frame be drawn."""
    clock.t += dt
    await pilot.press(*keys)
    await pilot.pause()


async def started(pilot, clock) -> None:
    await pilot.pause()
    clock.t += 1.0  # the first trial has been on screen for a second


@pytest.mark.parametrize("delay,rate", [(0.25, 30), (0.66, 25)])  # 500 ms: test_session_resume
async def test_1_holding_a_label_key_records_one_label(store, delay, rate):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        first = app.session.current
        await press(pilot, clock, 0, "1")  # the press: recorded, the next trial is drawn
        assert text(app, "#status").startswith("recorded #1")
        await press(pilot, clock, delay, "1")  # the first repeat, after the keyboard's delay
        for _ in range(int(0.5 * rate)):       # then 25-30 a second (0.5 s of it)
            await press(pilot, clock, 1 / rate, "1")
        assert "key 1 NOT recorded: auto-repeat" in text(app, "#status")
        assert labels(store) == [(1, first.object, 0)]
        # Released: a press within the repeat interval of the last repeat is still refused,
        # a press after it counts (the next trial has long been on screen).
        await press(pilot, clock, 0.5, "1")
        assert labels(store) == [(1, first.object, 0)]
        await press(pilot, clock, 0.71, "1")
        assert [t[0] for t in labels(store)] == [1, 2]


@pytest.mark.parametrize("cover", ["help", "counts", "note", "too-small"])
async def test_2_a_trial_announced_under_a_cover_waits_until_seen(store, cover):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        if cover == "help":
            await press(pilot, clock, 0, "question_mark")
            assert isinstance(app.screen, HelpScreen)
        elif cover == "counts":
            await press(pilot, clock, 0, "c")
            assert isinstance(app.screen, CountsScreen)
        elif cover == "note":
            await press(pilot, clock, 0, "n")
            assert isinstance(app.screen, NoteDialog)
        else:
            await pilot.resize_terminal(79, 24)
            await pilot.pause()
        app._announced("dvd", None, 5)  # the robot moves on while the panel is covered
        await pilot.pause()
        assert "not on screen" in app.session.guard.refuse()
        clock.t += 3  # a long time under the cover: it does not count
        if cover == "too-small":
            await pilot.resize_terminal(80, 24)
        else:
            await pilot.press("escape")
        await pilot.pause()
        await press(pilot, clock, 0.15, "1")  # 150 ms after the new trial is visible
        assert "key 1 NOT recorded: the trial has been on screen only 150 ms (robot " \
               "announcement)" in text(app, "#status")
        assert labels(store) == []
        await press(pilot, clock, 0.3, "2")
        assert labels(store) == [(1, "dvd", 1)]



async def test_2b_time_seen_before_a_cover_counts_and_time_under_it_does_not(store):
    """The same trial, seen 250 ms, then covered by help for 3 s: after the help closes it
    needs 150 ms more, not 400 ms and not none (the seen time is carried across the cover;
    the covered time is not counted)."""
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        await press(pilot, clock, 0, "1")            # trial 1 labelled: the next one is drawn
        assert labels(store) == [(1, "cup", 0)]
        await press(pilot, clock, 0.25, "question_mark")
        assert isinstance(app.screen, HelpScreen)
        clock.t += 3
        assert app.session.guard.seen_for() == 0.0       # not visible while covered
        await pilot.press("escape")
        await pilot.pause()
        assert abs(app.session.guard.seen_for() - 0.25) < 1e-9
        await press(pilot, clock, 0.1, "2")          # 350 ms seen in all
        assert "key 2 NOT recorded: the trial has been on screen only 350 ms" in text(app, "#status")
        await press(pilot, clock, 0.1, "3")          # 450 ms
        assert labels(store) == [(1, "cup", 0), (2, "cup", 2)]

async def test_3_no_store_key_acts_on_the_too_small_screen(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        await press(pilot, clock, 0, "1")
        await press(pilot, clock, 1, "2")  # something to undo, and the undo window open
        await pilot.resize_terminal(79, 24)
        await pilot.pause()
        before = (labels(store), store.retracted_ids(), app.session.mode,
                  app.session.current, store.count())
        for k in ("z", "x", "m", "Z", "3", "n", "N"):
            await press(pilot, clock, 1, k)
            assert f"key {k} NOT" in str(app.label_screen.query_one("#too-small").content)
            assert app.screen is app.label_screen  # no dialog opened either
        assert (labels(store), store.retracted_ids(), app.session.mode, app.session.current,
                store.count()) == before
        await pilot.resize_terminal(80, 24)
        await pilot.pause()
        await press(pilot, clock, 0.5, "z")
        assert text(app, "#status").startswith("undone #2")


async def test_5_an_announced_trial_replaced_unlabelled_stays_visible(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        app._announced("dvd", None, 5)
        await pilot.pause()
        clock.t += 1
        app._announced("cup", None, 2)  # dvd was never labelled
        await pilot.pause()
        assert "dvd · large-precision/up-down was left UNLABELLED" in text(app, "#trial")
        assert "left UNLABELLED" in text(app, "#status")
        assert "1 left unlabelled" in text(app, "#info")
        await press(pilot, clock, 1, "1")  # labelled: the next announcement loses nothing
        app._announced("dvd", None, 1)
        await pilot.pause()
        assert "1 left unlabelled" in text(app, "#info")
        lines = summary_lines(app.session)
        assert "1 announced trial(s) left unlabelled" in lines[1]
        assert lines[2].startswith("  dvd · large-precision/up-down — replaced by cup")


async def test_6_a_typed_burst_changes_nothing_after_its_first_key(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        for k in "2x1z3m1":  # typed in 30 ms steps
            await press(pilot, clock, 0.03, k)
        assert [t[0] for t in labels(store)] == [1] and store.retracted_ids() == set()
        assert app.session.mode == "plan"
        assert "NOT recorded: auto-repeat" in text(app, "#status")  # the second 1


async def test_7_the_palette_changes_nothing_and_says_not_recorded(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        await press(pilot, clock, 0, "1")
        clock.t += 6
        # The note dialog: a label key is text, and the dialog says so.
        await press(pilot, clock, 0, "n", "s")
        assert isinstance(app.screen, NoteDialog)
        assert "“s” typed into the note — NOT recorded" in str(app.screen.query_one("#typed").content)
        await press(pilot, clock, 0, "escape")
        await pilot.press("ctrl+p")
        assert isinstance(app.screen, CommandPalette)
        for query in ("u", "undo", "mode"):
            await pilot.press(*query)
            await pilot.pause(0.1)  # the palette searches in the background
            cl = app.screen.query_one(CommandList)
            offered = " ".join(str(cl.get_option_at_index(i).prompt)
                               for i in range(cl.option_count))
            for word in ("Undo", "Redo", "Not executed", "Toggle", "plan / suggestion"):
                assert word not in offered, (query, offered)
            for _ in query:
                await pilot.press("backspace")
        await pilot.press("2")  # a label key typed into the palette: text, said so
        assert any("“2” typed into the command palette — NOT recorded" in n.message
                   for n in app._notifications)
        assert "key 2 NOT recorded: it was typed into the command palette" in text(app, "#status")
        await pilot.press("backspace", "u", "enter")  # whatever runs, it is no store change
        await pilot.pause()
        assert labels(store) == [(1, "cup", 0)] and store.retracted_ids() == set()
        assert app.session.mode == "plan"


async def test_8_load_before_the_frame_cannot_shrink_the_window(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        ls = app.label_screen
        ls.label_key(0, "1")  # recorded; the frame with the next trial is not drawn yet
        assert app.session.guard.visible_at is None
        clock.t += 5  # a slow machine: the frame comes 5 s later
        await pilot.pause()
        assert app.session.guard.visible_at == clock.t  # the window starts at the frame
        await press(pilot, clock, 0.1, "2")
        assert "on screen only 100 ms" in text(app, "#status") and len(labels(store)) == 1


async def test_recorded_comes_first_and_the_window_opens_with_the_next_trial(store):
    """'recorded #id' reaches the terminal in a frame before the one with the next trial
    (key→recorded), and the guard's window stays closed until that later frame is drawn."""
    clock = Clock()
    app = make_app(store, clock)
    frames: list[tuple[str, str, bool]] = []  # per frame: status, panel, window open
    real = app._display

    def display(screen, renderable):
        real(screen, renderable)
        if screen is app.label_screen:
            frames.append((text(app, "#status"), text(app, "#trial"),
                           app.session.guard.visible_at is not None))
    app._display = display
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        before = text(app, "#trial")
        frames.clear()
        await press(pilot, clock, 0, "1")
        await pilot.pause()
        recorded = [k for k, f in enumerate(frames) if f[0].startswith("recorded #1 ")]
        moved = [k for k, f in enumerate(frames) if f[1] != before]
        assert recorded and moved and recorded[0] < moved[0], frames
        assert not any(is_open for _, _, is_open in frames[recorded[0]:moved[0] + 1]), frames
        assert app.session.guard.visible_at == clock.t  # opened once the next trial was drawn
        assert text(app, "#trial") != before and labels(store) == [(1, "cup", 0)]


async def test_the_window_waits_for_a_frame_that_rendered_the_panel(store):
    """A paint callback that comes before any frame rendered the panel's new content (an
    event-loop ordering) does not open the window; the next frame that renders it does."""
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        ls, guard = app.label_screen, app.session.guard
        guard.changed("test")
        ls._gen += 1
        panel = ls.query_one("#trial")
        panel.unrendered = True  # as if show() had just run and no frame had followed
        ls._painted(ls._gen)
        assert guard.visible_at is None and "not drawn yet" in guard.check("1", clock.t + 1)
        clock.t += 2
        await pilot.pause(0.2)
        assert guard.visible_at == clock.t and not panel.unrendered


async def test_status_line_height_follows_its_text(store):
    """The status line skips the layout pass only while its height stays the same."""
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        status = app.label_screen.status
        for draw, rows in ((lambda: status.say("one"), 1), (lambda: status.also("two"), 2),
                           (lambda: status.also("three"), 2), (lambda: status.say("four"), 1),
                           (lambda: status.say("x " * 100), 3), (lambda: status.say("five"), 1)):
            draw()
            await pilot.pause()
            assert status.size.height == rows, (str(status.content), status.size)


async def test_blind_mode_hides_every_past_outcome_of_the_trial(store):
    for state in (2, 2, 0):  # cup × action 0: lost twice, stable once, before the session
        codes = [0] * store.schema.n
        for i, f in zip(store.schema.object_vars, store.schema.catalog_object("cup").features):
            codes[i] = f
        codes[store.schema.goal_index] = state
        store.add_trial(codes, object="cup")
    clock = Clock()
    app = make_app(store, clock, objects=("cup",), blind=True,
                   table=FakeTable((0.95, 0.04, 0.01), support=9))
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        while (app.session.current.object, app.session.current.action) != ("cup", 0):
            await press(pilot, clock, 1, "x")
        panel = text(app, "#trial")
        assert "3 label(s) (outcomes hidden: blind mode)" in panel
        assert "lost 2" not in panel and "stable 1" not in panel and "0.95" not in panel
        assert "lost" not in text(app, "#info") and "(blind)" in text(app, "#info")
        assert "lost" not in text(app, "#latest") and "(blind)" in text(app, "#latest")
        await press(pilot, clock, 0, "c")
        row = app.screen.query_one("#counts").get_row_at(0)
        assert row[1] == "3" and not any("/" in str(c) for c in row[1:-1])
        assert "outcomes hidden" in str(app.screen.query_one("#legend").content)


async def test_new_trial_marks_only_an_unseen_trial(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        ls = app.label_screen
        assert "◀ NEW TRIAL" not in text(app, "#trial")  # the first trial: nothing to compare
        await press(pilot, clock, 0, "1")
        assert "◀ NEW TRIAL" in text(app, "#trial")
        clock.t += 1
        ls._unfresh(ls._gen)  # the window and a second have passed: the mark goes
        assert "◀ NEW TRIAL" not in text(app, "#trial")
        shown = app.session.current
        app._announced(shown.object, None, shown.action)  # the robot announces it again
        await pilot.pause()
        assert "◀ NEW TRIAL" not in text(app, "#trial")
        await press(pilot, clock, 1, "z")  # the undone trial comes back: seen before
        assert app.session.current.object == "cup" and "◀ NEW TRIAL" not in text(app, "#trial")


async def test_backspace_says_z_undoes_and_a_pending_note_asks_at_quit(store):
    clock = Clock()
    app = make_app(store, clock)
    async with app.run_test(size=SIZE) as pilot:
        await started(pilot, clock)
        await press(pilot, clock, 0, "1")
        await press(pilot, clock, 1, "backspace")
        assert "z undoes the last label" in text(app, "#status") and not store.retracted_ids()
        await press(pilot, clock, 1, "n", *"wet", "enter")
        await press(pilot, clock, 0, "q")
        assert isinstance(app.screen, ConfirmDialog)
        await press(pilot, clock, 0, "n")
        assert app.is_running and "waits for the next label" in text(app, "#status")
        await press(pilot, clock, 0, "q")
        await press(pilot, clock, 0, "y")
    assert app.session.tally.note_dropped_at_quit == "wet"
    assert 'note "wet" was typed but no label took it' in summary_lines(app.session)[-1]


def test_a_blank_operator_is_one_line_and_exit_2(tmp_path, capsys):
    from graspaff.cli import main
    assert main(["tui", "--store", str(tmp_path / "t.sqlite"), "--operator", "   "]) == 2
    err = capsys.readouterr().err
    assert "--operator '   ': a name is needed" in err and err.count("\n") == 1
    assert not (tmp_path / "t.sqlite").exists()
