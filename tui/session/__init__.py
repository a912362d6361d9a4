"""The labelling session without any UI (:class:`Session`, in :mod:`.core`; its rules are
listed there).

Split by seam: :mod:`.counts` (label counts kept current per write), :mod:`.words` (names
for the operator), :mod:`.predict` (the table's prediction and contradictions),
:mod:`.resume` (the plan state a restart resumes from), :mod:`.shared` (a station's lease,
shared plan and outages), :mod:`.history` (undo, redo,
notes), :mod:`.records` (the plain records handed to the screens) and :mod:`.summary`
(what a session did, at quit).
"""

from graspaff.tui.session.core import MODES, Session
from graspaff.tui.session.records import LabelRow, Prediction, Recorded, TrialSpec, UndoTarget

__all__ = ["LabelRow", "MODES", "Prediction", "Recorded", "Session", "TrialSpec", "UndoTarget"]
