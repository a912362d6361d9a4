"""Small schemas and data sets for the tests that run the code on a schema other than the
grasp one (imported as ``from helpers import ...``; ``tests/conftest.py`` puts ``tests/support/`` on ``sys.path``).

A schema is written as TOML text, exactly what a user would put in a file, so every test
still goes through :func:`graspaff.schema.parse_schema`; :func:`schema_toml` only saves
spelling the same ``[[variable]]`` tables out again in every test module.

:class:`FakeTable` stands in for a runtime table where only its ``stability`` answer matters
(the labelling session and the TUI tests).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.schema import Schema, parse_schema

__all__ = ["FakeStability", "FakeTable", "dataset_from", "random_dataset", "schema_from", "schema_toml"]

# A variable: (name, role, states) or (name, role, states, {extra key: value}), e.g.
# ("sound", "effect", ["quiet", "loud"], {"layer": 3}).
Variable = Sequence


def _toml(value) -> str:
    """A TOML value (strings, numbers, booleans, arrays, inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string for the plain names used here
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(f"cannot write a {type(value).__name__} as TOML")


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def schema_toml(name: str, variables: Sequence[Variable], *, goal: str | None = None,
                state: str | None = None, weights: Mapping[str, float] | None = None,
                objects: Mapping[str, object] | None = None) -> str:
    """The TOML text of a schema: ``[schema]``, ``[goal]`` (only the keys given), one
    ``[[variable]]`` per entry of ``variables`` and ``[objects]`` (name → a mapping feature →
    state, or a list of states or 1-based codes)."""
    lines = ["[schema]", f"name = {_toml(name)}"]
    goal_keys = {"variable": goal, "state": state, "weights": weights}
    if any(v is not None for v in goal_keys.values()):
        lines.append("[goal]")
        lines += [f"{k} = {_toml(v)}" for k, v in goal_keys.items() if v is not None]
    for var in variables:
        vname, role, states, *extra = var
        lines += ["[[variable]]", f"name = {_toml(vname)}", f"role = {_toml(role)}"]
        for k, v in (extra[0] if extra else {}).items():
            lines.append(f"{_key(k)} = {_toml(v)}")
        lines.append(f"states = {_toml(list(states))}")
    if objects:
        lines.append("[objects]")
        lines += [f"{_key(k)} = {_toml(v)}" for k, v in objects.items()]
    return "\n".join(lines) + "\n"


def schema_from(name: str, variables: Sequence[Variable], **kwargs) -> Schema:
    """:func:`schema_toml` parsed (keyword arguments as there)."""
    return parse_schema(schema_toml(name, variables, **kwargs), source=f"{name}.toml")


def dataset_from(schema: Schema, values, objects: Sequence[str] | str = "") -> Dataset:
    """A :class:`Dataset` of 0-based ``values`` (rows × variables) with the schema's
    ``intervened`` flags on every row; ``objects`` is one name per row, or one for all."""
    vals = np.asarray(values, dtype=np.int64)
    flags = np.array([v.intervened for v in schema.variables], dtype=bool)
    inter = np.broadcast_to(flags, vals.shape).copy()
    names = (objects,) * len(vals) if isinstance(objects, str) else tuple(objects)
    return Dataset(schema, vals, inter, names)


def random_dataset(schema: Schema, n: int, seed: int, objects: Sequence[str] | str = "") -> Dataset:
    """``n`` rows of independent uniform codes, drawn variable by variable in schema order
    from ``numpy.random.default_rng(seed)`` (no dependence between the variables)."""
    rng = np.random.default_rng(seed)
    return dataset_from(schema, np.stack([rng.integers(c, size=n) for c in schema.cards], axis=1),
                        objects)


@dataclass(frozen=True)
class FakeStability:
    """The fields of a runtime stability answer that the labelling session reads."""

    probs: tuple
    raw: tuple
    support: int
    novel: bool


class FakeTable:
    """Predicts ``probs`` with ``support`` trials for every query; records the queries in
    ``calls`` as ``(object, action, network)``."""

    def __init__(self, probs=(0.9, 0.08, 0.02), support=12):
        self.probs, self.support, self.calls = probs, support, []

    def stability(self, obj, action, network=None):
        self.calls.append((obj, action, network))
        return FakeStability(self.probs, self.probs, self.support, False)
