"""The station line in the app: a TUI whose store was taken over refuses labels and says so."""

from __future__ import annotations

import pytest

pytest.importorskip("textual")

from graspaff.store import TrialStore  # noqa: E402
from graspaff.tui.app import GraspaffApp  # noqa: E402
from graspaff.tui.guard import KeyGuard  # noqa: E402
from graspaff.tui.plan import Plan, PlanSettings  # noqa: E402
from graspaff.tui.session import Session  # noqa: E402
from graspaff.tui.station import Station  # noqa: E402

from test_tui_pilot import SIZE, text, wait_for  # noqa: E402


async def test_taken_over_tui_refuses_labels_and_says_so(schema, store, tmp_path):
    plan = Plan.create(store, PlanSettings(("cup",), 1, 1, seed=2))
    mine = Station(store, holder="ana@pc1", beat=0.05)
    app = GraspaffApp(Session(store, plan, operator="ana", guard=KeyGuard(debounce=0.0),
                              station=mine))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("1")
        assert text(app, "#status").startswith("recorded #")
        assert not app.label_screen.query_one("#station").has_class("-shown")  # all is well
        with TrialStore.open(store.path) as other:
            Station(other, holder="ben@pc2", take_over=True)
            await wait_for(pilot, lambda: "NOT RECORDING" in text(app, "#station"))
            assert "taken over by ben@pc2" in text(app, "#station")
            assert app.label_screen.query_one("#station").has_class("-shown")
            await pilot.press("2")
            await wait_for(pilot, lambda: "NOT recorded" in text(app, "#status"))
            assert other.count()["trials"] == 1
