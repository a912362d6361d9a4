"""The TUI shows the measured values of the trial's object (the robot's numbers, their unit,
spread and state) on the trial panel."""

import pytest

from graspaff.schema import parse_schema
from graspaff.store import TrialStore
from graspaff.tui.plan import Plan, PlanSettings
from graspaff.tui.session import Session

from tests.measured.schemas import GIVEN

CATALOG = GIVEN + """
[objects]
cup = { height = "normal", texture = "smooth" }
box = { height = "tall", texture = "rough" }
"""


def _store(tmp_path):
    s = parse_schema(CATALOG)
    store = TrialStore(tmp_path / "s.sqlite", s)
    v = s.variables[0]
    for x in (61.5, 62.25, 60.0):
        store.add_trial((v.bin(x), 0, 0, 0), object="cup", values=(x, None, None, None))
    return store


def test_session_words_for_measured_values(tmp_path):
    store = _store(tmp_path)
    plan = Plan.create(store, PlanSettings(("cup", "box"), 1, 1, seed=2))
    s = Session(store, plan, operator="ann")
    spec = s.current
    words = dict(s.measured_words(spec))
    if spec.object == "cup":
        assert words["height"] == "60 mm → normal, 60..62.25 over 3 trials"
    else:
        assert words["height"] == "not measured yet (mm)"
    store.close()


def test_trial_panel_shows_them(tmp_path):
    pytest.importorskip("textual")
    import asyncio

    from graspaff.tui.app import GraspaffApp
    from graspaff.tui.guard import KeyGuard
    store = _store(tmp_path)
    plan = Plan.create(store, PlanSettings(("cup",), 1, 1, seed=2))
    app = GraspaffApp(Session(store, plan, operator="ann", guard=KeyGuard(debounce=0.0, repeat=0)))

    async def run():
        async with app.run_test(size=(120, 40)) as pilot:
            await pilot.pause(0.05)
            content = app.label_screen.query_one("#trial").content
            return content.plain if hasattr(content, "plain") else str(content)
    text = asyncio.run(run())
    assert "height" in text and "60 mm → normal" in text
    store.close()
