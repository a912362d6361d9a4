"""The session's label counts: one pass over the store at start-up, then updated with every
write, so that per-label work does not grow with the store."""

from __future__ import annotations

from collections import Counter
from typing import Sequence

from graspaff.schema import Schema
from graspaff.tui.plan import action_index

__all__ = ["LabelCounts"]


class LabelCounts:
    """Effective labels per (object, action) split by goal state, and per *role cell* — the
    codes of the object, action and goal variables, the others 0 — which the suggestion pools
    over (:func:`graspaff.tui.suggest.suggest` ``counts``)."""

    def __init__(self, schema: Schema):
        self.schema = schema
        self.by_trial: dict[tuple[str, int], Counter] = {}
        self.cells: Counter = Counter()
        self._keep = set(schema.object_vars) | set(schema.action_vars) | {schema.goal_index}
        self._goal_card = schema.variables[schema.goal_index].card

    def load(self, store) -> None:
        """Count the store's effective labels afresh (``store.effective_counts()``)."""
        self.by_trial, self.cells = {}, Counter()
        for (obj, codes), n in store.effective_counts().items():
            self.add(obj, codes, n)

    def add(self, obj: str, codes: Sequence[int], k: int) -> None:
        """Add ``k`` labels (negative: remove) of ``obj`` with 0-based ``codes``."""
        c = self.by_trial.setdefault((obj, self.action_of(codes)), Counter())
        c[codes[self.schema.goal_index]] += k
        self.cells[self.role_codes(codes)] += k

    def action_of(self, codes: Sequence[int]) -> int:
        """Action index of a trial's 0-based codes."""
        return action_index(self.schema, [codes[i] for i in self.schema.action_vars])

    def role_codes(self, codes: Sequence[int]) -> tuple[int, ...]:
        return tuple(int(c) if i in self._keep else 0 for i, c in enumerate(codes))

    def outcome_counts(self, obj: str, action: int) -> tuple[int, ...]:
        """Effective labels of (object, action) per goal state."""
        c = self.by_trial.get((obj, action), Counter())
        return tuple(c.get(k, 0) for k in range(self._goal_card))

    def outcome_matrix(self, plan_objects: Sequence[str]) -> tuple[list[str], list[list[tuple[int, ...]]]]:
        """Objects (``plan_objects`` in order, then the others counted) × actions × goal
        states."""
        objs = list(dict.fromkeys(plan_objects))
        objs += sorted({o for o, _ in self.by_trial} - set(objs) - {""})
        return objs, [[self.outcome_counts(o, a) for a in range(self.schema.n_actions())]
                      for o in objs]

    def outcome_totals(self) -> tuple[int, ...]:
        """Effective labels per goal state, over the whole store."""
        g = self.schema.goal_index
        out = [0] * self._goal_card
        for codes, n in self.cells.items():
            out[codes[g]] += n
        return tuple(out)
