"""The station line: this terminal's lease, outages and the other stations of the plan.

Self-contained so the labelling screen only mounts it: it ticks the session's station once
a second (heartbeat, journal upload, the other stations' progress) and shows one line —
hidden on a single-station store while all is well, always shown on a shared store.
"""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from graspaff.errors import GraspaffError

__all__ = ["StationLine"]


class StationLine(Static):
    """Ticks ``session`` (see :meth:`graspaff.tui.session.Session.tick`) and shows its state."""

    DEFAULT_CSS = """
    StationLine { height: auto; padding: 0 1; display: none; }
    StationLine.-shown { display: block; }
    StationLine.-alarm { background: $error 40%; }
    """

    def __init__(self, session, **kw):
        super().__init__("", **kw)
        self.session = session
        self.said = ""   # the last line a tick returned (the database is back, uploads)

    def on_mount(self) -> None:
        if self.session.station is not None:
            self.set_interval(1.0, self.tick)
            self.show()

    def tick(self) -> None:
        s = self.session
        before = dict(s.done)
        try:
            said = s.tick()
        except GraspaffError as exc:  # e.g. a journal upload the database refused
            said = f"station: {exc}"
        if said:
            self.said = said
        self.show()
        if s.done != before and hasattr(self.screen, "refresh_view"):
            self.screen.refresh_view()  # other stations' labels: the progress moved

    def show(self) -> None:
        s = self.session
        st = s.station
        if st is None:
            return
        alarm = bool(st.lost or st.offline)
        t = Text(st.status(), style="bold" if alarm else "")
        if st.shared and s.stations:
            t.append(" · ")
            t.append(" · ".join(
                f"{i.station}{'' if i.alive else ' (gone)'}: "
                f"{'item ' + str(i.item) if i.item is not None else 'no item'}, {i.labels} labels"
                for i in s.stations))
            p = s.progress
            t.append(f" · experiment {p.done}/{p.planned}")
        if self.said and not alarm:
            t.append(f" · {self.said}", style="dim")
        self.set_class(alarm or st.shared, "-shown")
        self.set_class(alarm, "-alarm")
        self.update(t)
