"""What the labelling session hands the screens: plain frozen records, no behaviour.

Kept apart from :mod:`graspaff.tui.session` so the widgets and tests can name them without
the session's machinery; :mod:`graspaff.tui.session` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass

from graspaff.store import LabelRecord

__all__ = ["LabelRow", "Prediction", "Recorded", "TrialSpec", "UndoTarget"]


@dataclass(frozen=True)
class TrialSpec:
    """The trial the operator is asked to run. ``source``: plan, suggest, robot or undo."""

    object: str
    features: tuple[int, ...]
    action: int
    plan_item: int | None
    source: str
    reason: str = ""

    @property
    def key(self) -> tuple[str, int, int | None]:
        """What makes it the same trial (the reason text may differ)."""
        return (self.object, self.action, self.plan_item)


@dataclass(frozen=True)
class Prediction:
    """The current table's answer for a trial: goal-state probabilities and their support;
    ``interval`` is the table's credible interval of the desired state (``state``), if stored;
    ``misfit`` whether the entry is flagged misfit (its own trials disagree with the network),
    ``None`` without intervals."""

    probs: tuple[float, ...]
    support: int
    novel: bool
    interval: tuple[float, float] | None = None
    state: int | None = None
    misfit: bool | None = None


@dataclass(frozen=True)
class Recorded:
    """A label the store holds (committed). ``warning`` is set when it contradicts the table;
    ``prediction`` is what the table said (shown after the fact in blind mode)."""

    trial_id: int
    object: str
    action: int
    state: int
    note: str
    plan_item: int | None
    warning: str | None = None
    prediction: Prediction | None = None
    earlier_session: bool = False
    redo_of: int | None = None


@dataclass(frozen=True)
class LabelRow:
    """One line of the latest-labels view (``warning``: the lasting ⚠ mark)."""

    trial_id: int
    object: str
    action: int
    state: int
    note: str
    operator: str
    warning: str | None = None


@dataclass(frozen=True)
class UndoTarget:
    """The label ``z`` would retract now; ``earlier_session``: not labelled in this run."""

    record: LabelRecord
    earlier_session: bool
