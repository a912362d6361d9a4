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

    def measured_words(self, spec: TrialSpec | None) -> list[tuple[str, str]]:
        """(variable, text) per measured object feature of the trial's object: the value the
        robot measured in its latest trial with one, its unit, how many trials measured it,
        their range, and the state the value falls in — what the operator checks against the
        object in front of the robot. Empty for a schema without measured features."""
        if spec is None or not self.schema.measured_vars:
            return []
        seen = self._measured_values().get(spec.object, {})
        out = []
        for i in self.schema.measured_vars:
            v = self.schema.variables[i]
            vals = seen.get(i, [])
            if not vals:
                out.append((v.name, f"not measured yet ({v.measure.unit})"))
                continue
            code = v.bin(vals[-1])
            state = "unknown" if code is None else v.states[code].label
            spread = (f", {min(vals):g}..{max(vals):g} over {len(vals)} trials" if len(vals) > 1
                      else "")
            out.append((v.name, f"{vals[-1]:g} {v.measure.unit} → {state}{spread}"))
        return out

    def _measured_values(self) -> dict[str, dict[int, list[float]]]:
        """object → variable index → its measured values in trial order (cached per change
        of the store, so a redraw does not read the store)."""
        version = self.store.data_version()
        cache = getattr(self, "_measured_cache", None)
        if cache is not None and cache[0] == version:
            return cache[1]
        out: dict[str, dict[int, list[float]]] = {}
        for t in self.store.effective_trials():
            if t.values:
                for i in self.schema.measured_vars:
                    if t.values[i] is not None:
                        out.setdefault(t.object, {}).setdefault(i, []).append(float(t.values[i]))
        self._measured_cache = (version, out)
        return out

    def trial_text(self, spec: TrialSpec | None) -> str:
        """``object · action`` of a trial, ``nothing`` for none."""
        return "nothing" if spec is None else f"{spec.object} · {self.action_text(spec.action)}"
