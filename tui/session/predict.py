"""What the table predicts for the trial on screen, and when a label contradicts it."""

from __future__ import annotations

from typing import Any, Sequence

from graspaff.errors import GraspaffError
from graspaff.tui.session.records import Prediction, TrialSpec

__all__ = ["Predictions"]


class Predictions:
    """Mixed into :class:`~graspaff.tui.session.Session`: its ``table`` (anything with
    ``stability(features, action, network)``; format-2 tables also ``interval`` and
    ``misfit``) asked about a trial; ``low``/``high`` decide a contradiction."""

    table: Any
    pool: Sequence[int] | None
    network: str | None
    low: float
    high: float

    def set_table(self, table: Any, pool: Sequence[int] | None = None) -> None:
        """Switch predictions (and the suggestion's pooling) to a new table.

        The current trial stays: the robot may be executing it; the new pooling applies from
        the next suggestion on."""
        self.table, self.pool = table, pool

    def prediction(self, spec: TrialSpec | None = None) -> Prediction | None:
        spec = spec or self.current
        if self.table is None or spec is None:
            return None
        try:
            st = self.table.stability(tuple(spec.features), spec.action, self.network)
        except (GraspaffError, KeyError, ValueError, IndexError):
            return None
        probs = tuple(float(p) for p in st.probs)
        if len(probs) != self.goal.card:
            return None
        interval, state, misfit = None, None, None
        ask = getattr(self.table, "interval", None)    # tables of format 2 store intervals
        if ask is not None:
            try:
                interval = ask(tuple(spec.features), spec.action, self.network)
                state = self.table.schema.goal_state
                flag = getattr(self.table, "misfit", None)
                if interval is not None and flag is not None:
                    misfit = flag(tuple(spec.features), spec.action, self.network)
            except (GraspaffError, KeyError, ValueError, IndexError):
                interval = misfit = None
        return Prediction(probs, int(st.support), bool(st.novel), interval, state, misfit)

    def contradiction(self, spec: TrialSpec, state: int,
                      pred: Prediction | None = None) -> str | None:
        """A warning if ``state`` contradicts a confident prediction for ``spec``."""
        pred = pred or self.prediction(spec)
        if pred is None:
            return None
        best = max(range(len(pred.probs)), key=lambda k: pred.probs[k])
        if best == state or pred.probs[state] >= self.low or pred.probs[best] < self.high:
            return None
        names = self.goal.states
        return (f"contradicts the table: it predicted {names[best].name} "
                f"{pred.probs[best]:.2f} (support {pred.support}), "
                f"{names[state].name} only {pred.probs[state]:.2f}")
