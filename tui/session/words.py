"""How the session names actions, objects and trials for the operator (state labels, or
their short names)."""

from __future__ import annotations

from typing import Sequence

from graspaff.schema import Schema
from graspaff.tui.plan import action_codes
from graspaff.tui.session.records import TrialSpec

__all__ = ["Words"]


class Words:
    """Mixed into :class:`~graspaff.tui.session.Session`: words over its ``schema``."""

    schema: Schema

    def action_words(self, action: int, *, short: bool = False) -> list[tuple[str, str]]:
        """(variable, state label) per action variable; ``short`` uses state names."""
        out = []
        for i, c in zip(self.schema.action_vars, action_codes(self.schema, action)):
            v = self.schema.variables[i]
            out.append((v.name, v.states[c].name if short else v.states[c].label))
        return out

    def action_text(self, action: int) -> str:
        """The action's state names joined by ``/``."""
        return "/".join(s for _, s in self.action_words(action, short=True))

    def feature_words(self, features: Sequence[int]) -> list[tuple[str, str]]:
        """(variable, state label) per object feature of 0-based ``features``."""
        return [(self.schema.variables[i].name, self.schema.variables[i].states[c].label)
                for i, c in zip(self.schema.object_vars, features)]

    def trial_text(self, spec: TrialSpec | None) -> str:
        """``object · action`` of a trial, ``nothing`` for none."""
        return "nothing" if spec is None else f"{spec.object} · {self.action_text(spec.action)}"
