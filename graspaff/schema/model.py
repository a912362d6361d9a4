"""The schema model: variables, their states and roles, the catalog, and the structural rules.

The schema is data (a TOML file), never code: every other part of graspaff reads variable
names, cardinalities, roles, layers, interventions, the goal effect and the PDA weights from
a :class:`Schema`. This module holds the frozen dataclasses (:class:`State`,
:class:`Variable`, :class:`CatalogObject`, :class:`Schema`), their plain-data round trip and
digest, and :func:`iter_points` (the C-order walk of a mixed-radix space). Reading and
validating a TOML file into a :class:`Schema` is :mod:`graspaff.schema.parse`.

Codes are **0-based** everywhere inside graspaff; the 1-based codes of the thesis appear
only at the file boundary (CSV, schema catalog, CLI).

Standard library only: the controller runtime may import it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from graspaff.runtime.table.bins import bin_value

__all__ = ["LEARN_METHODS", "PEA_PRIORS", "ROLES", "RESERVED_COLUMNS", "CatalogObject", "Measure",
           "Schema", "State", "Variable", "iter_points"]

ROLES = ("object", "action", "effect")
# PEA's P(a) in Bayes' rule (thesis eq. 5): the design's action frequencies, or uniform.
PEA_PRIORS = ("design", "uniform")
# Column names the trial CSV uses for its own bookkeeping; a variable may not take them.
RESERVED_COLUMNS = ("trial", "object", "operator", "recorded_at", "note")


@dataclass(frozen=True)
class State:
    """One state of a variable: a short machine name and a human label."""

    name: str
    label: str


#: how a measured variable's cut points may be learned at build (docs/method.md)
LEARN_METHODS = ("held-out", "bdeu", "equal-width", "equal-frequency", "mdlp")


@dataclass(frozen=True)
class Measure:
    """What makes a variable *measured*: its unit, its declared range ``[lo, hi]`` and either
    given cut points (``cuts``) or a request to learn them at build (``learn`` names the
    method, ``max_states`` bounds the states the learned cuts may use: at most
    ``max_states - 1`` cut points). The binning rule: :mod:`graspaff.runtime.table.bins`."""

    unit: str
    lo: float
    hi: float
    cuts: tuple[float, ...] | None = None
    learn: str | None = None
    max_states: int = 0

    def provisional_cuts(self, n_states: int) -> tuple[float, ...]:
        """The cut points that code a value before any build: the given ones, else (cuts to
        be learned) ``n_states`` equal-width bins over the declared range — a placeholder
        the store keeps beside the raw value; a build bins the raw values again."""
        if self.cuts is not None:
            return self.cuts
        w = (self.hi - self.lo) / n_states
        return tuple(self.lo + w * k for k in range(1, n_states))

    def to_dict(self) -> dict:
        d = {"unit": self.unit, "range": [float(self.lo), float(self.hi)]}
        if self.cuts is not None:
            d["cuts"] = [float(c) for c in self.cuts]
        else:
            d["learn"] = {"method": self.learn, "max_states": int(self.max_states)}
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "Measure":
        lo, hi = d["range"]
        learn = d.get("learn")
        return cls(unit=str(d["unit"]), lo=float(lo), hi=float(hi),
                   cuts=tuple(float(c) for c in d["cuts"]) if "cuts" in d else None,
                   learn=learn["method"] if learn else None,
                   max_states=int(learn["max_states"]) if learn else 0)


@dataclass(frozen=True)
class Variable:
    """A discrete variable. ``layer`` orders variables for layering; ``intervened`` says the
    experimenter sets it in every trial (perfect intervention, Cooper & Yoo). ``measure``:
    set for a measured object feature (a number binned into the states, :class:`Measure`)."""

    name: str
    role: str
    states: tuple[State, ...]
    layer: int
    intervened: bool
    measure: Measure | None = None

    @property
    def card(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    def code_of(self, token: str | int) -> int | None:
        """0-based code of ``token`` (a 1-based code or a state name); ``None`` if invalid."""
        if isinstance(token, int):
            return token - 1 if 1 <= token <= self.card else None
        text = token.strip()
        if text.isdigit():
            value = int(text)
            return value - 1 if 1 <= value <= self.card else None
        low = text.lower()
        for i, s in enumerate(self.states):
            if s.name.lower() == low:
                return i
        return None

    def refusal(self, token) -> str:
        """Why ``token`` is not a value of this variable, with the closest state name when
        one is close (``not a state of result; did you mean 'slips'?``)."""
        import difflib
        what = "value out of range" if str(token).strip().lstrip("-").isdigit() else \
            f"not a state of {self.name}"
        names = {st.name.lower(): st.name for st in self.states}
        hits = difflib.get_close_matches(str(token).strip().lower(), list(names), n=1, cutoff=0.6)
        return what + (f"; did you mean {names[hits[0]]!r}?" if hits else "")

    def bin(self, value: float) -> int | None:
        """A measured variable's code for ``value`` under its schema cut points (provisional
        equal-width ones while the cuts are to be learned); ``None`` = unknown (NaN, ±inf,
        outside the declared range). The rule: :func:`graspaff.runtime.table.bins.bin_value`."""
        m = self.measure
        return bin_value(value, m.provisional_cuts(self.card), m.lo, m.hi)

    def allowed_text(self) -> str:
        """What :meth:`code_of` accepts, for error messages."""
        codes = ", ".join(f"{i + 1}={s.name}" for i, s in enumerate(self.states))
        return f"codes 1..{self.card} or state names ({codes})"


@dataclass(frozen=True)
class CatalogObject:
    """A named object with its feature codes (0-based, in the schema's object-variable order)."""

    name: str
    features: tuple[int, ...]


@dataclass(frozen=True)
class Schema:
    """A parsed, validated schema. Build with :func:`load_schema` or :func:`parse_schema`."""

    name: str
    variables: tuple[Variable, ...]
    goal: str
    goal_state: int
    weights: tuple[float, ...]
    catalog: tuple[CatalogObject, ...] = ()
    k2_order: tuple[str, ...] = ()
    engineered: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    within_layer_edges: bool = False
    forbidden_edges: tuple[tuple[str, str], ...] = ()
    description: str = ""
    pea_prior: str | None = None
    source: str = field(default="", compare=False, repr=False)

    # --- lookups -----------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variables)

    @property
    def cards(self) -> tuple[int, ...]:
        return tuple(v.card for v in self.variables)

    @property
    def n(self) -> int:
        return len(self.variables)

    def index(self, name: str) -> int:
        """Position of variable ``name``; KeyError with the known names otherwise."""
        for i, v in enumerate(self.variables):
            if v.name == name:
                return i
        raise KeyError(f"unknown variable {name!r}; known: {', '.join(self.names)}")

    def variable(self, name: str) -> Variable:
        return self.variables[self.index(name)]

    def indices(self, role: str) -> tuple[int, ...]:
        """Positions of the variables with ``role`` (object / action / effect)."""
        return tuple(i for i, v in enumerate(self.variables) if v.role == role)

    @property
    def measured_vars(self) -> tuple[int, ...]:
        """Indices of the measured variables (a number binned into states)."""
        return tuple(i for i, v in enumerate(self.variables) if v.measure is not None)

    @property
    def object_vars(self) -> tuple[int, ...]:
        return self.indices("object")

    @property
    def action_vars(self) -> tuple[int, ...]:
        return self.indices("action")

    @property
    def effect_vars(self) -> tuple[int, ...]:
        return self.indices("effect")

    @property
    def goal_index(self) -> int:
        return self.index(self.goal)

    def catalog_object(self, name: str) -> CatalogObject:
        for obj in self.catalog:
            if obj.name == name:
                return obj
        raise KeyError(f"unknown object {name!r}; catalog: {', '.join(o.name for o in self.catalog)}")

    def n_object_points(self) -> int:
        """Size of the object feature space (every combination of object-feature states)."""
        out = 1
        for i in self.object_vars:
            out *= self.variables[i].card
        return out

    def n_actions(self) -> int:
        """Number of actions (every combination of action-variable states)."""
        out = 1
        for i in self.action_vars:
            out *= self.variables[i].card
        return out

    # --- structural rules ----------------------------------------------------------------
    def allowed_edges(self, layering: bool = False) -> list[list[bool]]:
        """``mask[j][i]`` is True when the edge j → i may exist.

        Always: no self loops, no edge in ``forbidden_edges``. With ``layering``: only edges
        from a lower layer to a higher one, plus within-layer edges if the schema says so.
        The thesis's layering (objects | actions | stability, edges only into stability) is
        objects and actions in layer 1, stability in layer 2, no within-layer edges.
        """
        n = self.n
        mask = [[j != i for i in range(n)] for j in range(n)]
        for a, b in self.forbidden_edges:
            mask[self.index(a)][self.index(b)] = False
        if layering:
            for j, vj in enumerate(self.variables):
                for i, vi in enumerate(self.variables):
                    if vj.layer > vi.layer or (vj.layer == vi.layer and not self.within_layer_edges):
                        mask[j][i] = False
        return mask

    def engineered_parents(self) -> dict[str, tuple[str, ...]]:
        """EN topology: parents per child. Default: every effect gets all object and action
        variables as parents (the schema may list an explicit, smaller set)."""
        if self.engineered:
            return {k: tuple(v) for k, v in self.engineered.items()}
        pa = tuple(self.names[i] for i in self.object_vars + self.action_vars)
        return {self.names[i]: pa for i in self.effect_vars}

    def k2_node_order(self) -> tuple[str, ...]:
        """K2's node order: the schema's, else objects, actions, effects in file order."""
        if self.k2_order:
            return self.k2_order
        return tuple(self.names[i] for i in self.object_vars + self.action_vars + self.effect_vars)

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain-data form (JSON/msgpack-safe), the inverse of :meth:`from_dict`."""
        return {
            "name": self.name,
            "description": self.description,
            # "measured" only where a variable is measured: every other schema's dict, digest
            # and table bytes stay what they were before measured features existed
            "variables": [
                {"name": v.name, "role": v.role, "layer": v.layer, "intervened": v.intervened,
                 "states": [s.name for s in v.states], "labels": [s.label for s in v.states]}
                | ({"measured": v.measure.to_dict()} if v.measure is not None else {})
                for v in self.variables],
            "goal": self.goal,
            "goal_state": self.goal_state,
            "weights": list(self.weights),
            "catalog": [[o.name, list(o.features)] for o in self.catalog],
            "k2_order": list(self.k2_order),
            "engineered": {k: list(v) for k, v in self.engineered.items()},
            "within_layer_edges": self.within_layer_edges,
            "forbidden_edges": [list(e) for e in self.forbidden_edges],
        } | ({"pea_prior": self.pea_prior} if self.pea_prior is not None else {})

    @classmethod
    def from_dict(cls, d: Mapping) -> "Schema":
        variables = tuple(
            Variable(name=v["name"], role=v["role"], layer=int(v["layer"]),
                     intervened=bool(v["intervened"]),
                     states=tuple(State(n, l) for n, l in zip(v["states"], v["labels"])),
                     measure=Measure.from_dict(v["measured"]) if "measured" in v else None)
            for v in d["variables"])
        return cls(
            name=d["name"], description=d.get("description", ""), variables=variables,
            goal=d["goal"], goal_state=int(d["goal_state"]),
            weights=tuple(float(w) for w in d["weights"]),
            catalog=tuple(CatalogObject(n, tuple(int(c) for c in f)) for n, f in d["catalog"]),
            k2_order=tuple(d.get("k2_order", ())),
            engineered={k: tuple(v) for k, v in d.get("engineered", {}).items()},
            within_layer_edges=bool(d.get("within_layer_edges", False)),
            forbidden_edges=tuple(tuple(e) for e in d.get("forbidden_edges", ())),
            pea_prior=d.get("pea_prior"))

    def sha256(self) -> str:
        """Digest of the semantic content (not the file's comments or layout)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()


def iter_points(cards: Iterable[int]):
    """All code tuples of a mixed-radix space, last position fastest (C order)."""
    cards = list(cards)
    if not cards:
        yield ()
        return
    idx = [0] * len(cards)
    while True:
        yield tuple(idx)
        k = len(cards) - 1
        while k >= 0:
            idx[k] += 1
            if idx[k] < cards[k]:
                break
            idx[k] = 0
            k -= 1
        if k < 0:
            return
