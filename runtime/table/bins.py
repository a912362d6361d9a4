"""Measured features: a number (a height in mm, a mass in g) → the state code its cut points
give it. The one binning rule of graspaff: the trial CSV, the store, the learner, the
runtime's queries and the C export (``graspaff_bin`` in the exported header, the same rule
written in C) all bin through it, so they can never disagree.

The rule, for a variable with declared range ``[lo, hi]`` and strictly increasing cut points
``c_1 < … < c_k`` (``lo < c_1``, ``c_k < hi``, at most 255 of them)::

    value is NaN, ±inf, < lo or > hi  → unknown (None)
    otherwise                         → the number of cut points <= value  (0-based code)

so state ``j`` is ``[c_j, c_{j+1})``: a value exactly on a cut point belongs to the state
above it, ``lo`` to the first state and ``hi`` to the last. Constant time: one bisection over
at most 255 edges (8 comparisons).

Standard library only: the controller runtime imports it.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Mapping, Sequence

__all__ = ["MAX_CUTS", "Bins", "bin_value", "check_cuts", "parse_measurement", "states_for_numbers"]

#: at most 255 edges: a code still fits a byte with room for "unknown"
MAX_CUTS = 255


def bin_value(value: float, cuts: Sequence[float], lo: float, hi: float) -> int | None:
    """The 0-based state code of ``value`` (see the module docstring), ``None`` = unknown."""
    # `not lo <= value <= hi` is also true for NaN (every comparison with NaN is false)
    if not lo <= value <= hi:
        return None
    return bisect_right(cuts, value)


def check_cuts(cuts: Sequence[float], lo: float, hi: float, n_states: int) -> str | None:
    """What is wrong with ``cuts`` for a variable of ``n_states`` states and range
    ``[lo, hi]``, or ``None`` when they are usable (one line, for error messages)."""
    if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float))
            and math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        return f"the range must be two finite numbers lo < hi, got [{lo!r}, {hi!r}]"
    if len(cuts) > MAX_CUTS:
        return f"{len(cuts)} cut points; at most {MAX_CUTS}"
    if len(cuts) > n_states - 1:
        return f"{len(cuts)} cut points for {n_states} states; at most {n_states - 1}"
    prev = lo
    for k, c in enumerate(cuts):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c):
            return f"cut point {k + 1} is {c!r}; cut points are finite numbers"
        if not c > prev:
            what = f"the range's lower end {lo:g}" if k == 0 else f"cut point {k} ({prev:g})"
            return f"cut point {k + 1} ({c:g}) is not above {what}; cut points strictly increase inside the range"
        prev = c
    if cuts and not cuts[-1] < hi:
        return f"the last cut point ({cuts[-1]:g}) is not below the range's upper end {hi:g}"
    return None


def parse_measurement(token: str, unit: str) -> float | None:
    """A measurement as written in a CSV or on a command line: a number, optionally followed
    by the variable's own unit (``61.5``, ``61.5mm``, ``61.5 mm``); ``None`` when ``token`` is
    not one (a state name, another unit, text). NaN and infinities parse (as floats)."""
    text = token.strip()
    if unit and text.lower().endswith(unit.lower()):
        text = text[: len(text) - len(unit)].rstrip()
    if not text or text[0].isalpha() and text.lower() not in ("nan", "inf", "infinity"):
        return None
    try:
        return float(text)
    except ValueError:
        return None


@dataclass(frozen=True)
class Bins:
    """One measured variable's binning as a table carries it: unit, range, cut points and
    where they came from (``schema`` or ``learned:<method>``)."""

    unit: str
    lo: float
    hi: float
    cuts: tuple[float, ...]
    origin: str = "schema"

    def code(self, value: float) -> int | None:
        """The state code of ``value``; ``None`` = unknown (NaN, ±inf, outside the range)."""
        if not self.lo <= value <= self.hi:
            return None
        return bisect_right(self.cuts, value)

    def edges_text(self) -> str:
        """``[lo, c1) [c1, c2) … [ck, hi]`` with the unit: what a state covers."""
        e = (self.lo, *self.cuts, self.hi)
        parts = [f"[{a:g}, {b:g})" for a, b in zip(e[:-2], e[1:-1])] + [f"[{e[-2]:g}, {e[-1]:g}]"]
        return " ".join(parts) + (f" {self.unit}" if self.unit else "")

    def to_dict(self) -> dict:
        return {"unit": self.unit, "range": [float(self.lo), float(self.hi)],
                "cuts": [float(c) for c in self.cuts], "origin": self.origin}

    @classmethod
    def from_dict(cls, d: Mapping) -> "Bins":
        lo, hi = d["range"]
        return cls(unit=str(d.get("unit", "")), lo=float(lo), hi=float(hi),
                   cuts=tuple(float(c) for c in d["cuts"]), origin=str(d.get("origin", "schema")))


def states_for_numbers(spec: Mapping, schema, match=None) -> dict:
    """An object given as feature → value, with every number for a measured feature replaced
    by its state name (``None`` = unknown), binned by the table's cut points: what JSON lines
    does before it reads the object as states (``answer_object``; a YARP Bottle's values
    are states, codes or ``?`` by then — yarp/commands.py refuses a float before).

    ``schema`` is the table's :class:`~graspaff.runtime.table.spec.TableSchema`; ``match``
    (name list, key) → index resolves a key as the transport does (default: exact names)."""
    names, out = schema.names, {}
    for key, value in spec.items():
        # only a number can be a measurement: a state name or null passes unmatched (the
        # codec matches every key once anyway), so a query naming states pays no lookup here
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            i = match(names, key) if match is not None else (names.index(key) if key in names else None)
            b = schema.bins[i] if i is not None and schema.bins else None
            if b is not None:
                code = b.code(float(value))
                value = None if code is None else schema.states[i][code]
        out[key] = value
    return out
