"""The schema: which discrete variables exist, their states, roles and structural rules.

The schema is data (a TOML file), never code: every other part of graspaff reads variable
names, cardinalities, roles, layers, interventions, the goal effect and the PDA weights from
here. The bundled default (``graspaff/data/grasp.toml``) is the thesis's grasp domain, but a
schema with other features, three actions or several effects flows through the same code.

Codes are **0-based** everywhere inside graspaff; the 1-based codes of the thesis appear
only at the file boundary (CSV, schema catalog, CLI).

This module is standard library only: the controller runtime may import it.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Iterable, Mapping

from graspaff.errors import SchemaError

__all__ = ["PEA_PRIORS", "ROLES", "RESERVED_COLUMNS", "CatalogObject", "Schema", "State", "Variable",
           "default_schema", "default_schema_path", "load_schema", "parse_schema"]

ROLES = ("object", "action", "effect")
# PEA's P(a) in Bayes' rule (thesis eq. 5): the design's action frequencies, or uniform.
PEA_PRIORS = ("design", "uniform")
# Column names the trial CSV uses for its own bookkeeping; a variable may not take them.
RESERVED_COLUMNS = ("trial", "object", "operator", "recorded_at", "note")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class State:
    """One state of a variable: a short machine name and a human label."""

    name: str
    label: str


@dataclass(frozen=True)
class Variable:
    """A discrete variable. ``layer`` orders variables for layering; ``intervened`` says the
    experimenter sets it in every trial (perfect intervention, Cooper & Yoo)."""

    name: str
    role: str
    states: tuple[State, ...]
    layer: int
    intervened: bool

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
            "variables": [
                {"name": v.name, "role": v.role, "layer": v.layer, "intervened": v.intervened,
                 "states": [s.name for s in v.states], "labels": [s.label for s in v.states]}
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
                     states=tuple(State(n, l) for n, l in zip(v["states"], v["labels"])))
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


# --- loading ------------------------------------------------------------------------------

def default_schema_path() -> Path:
    """Path of the bundled thesis grasp schema."""
    return Path(str(resources.files("graspaff") / "data" / "grasp.toml"))


def default_schema() -> Schema:
    """The bundled thesis grasp schema (Tables 13–16)."""
    return load_schema(default_schema_path())


def load_schema(path: str | Path) -> Schema:
    """Read and validate a schema TOML file; :class:`SchemaError` names what is wrong."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SchemaError(f"cannot read schema file: {exc.strerror}", file=str(p)) from None
    if not raw.strip():
        raise SchemaError("the schema file is empty", file=str(p),
                          allowed="a TOML file with [schema], [goal] and [[variable]] tables")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise SchemaError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})",
                          file=str(p), line=line, allowed="UTF-8 encoded TOML") from None
    return parse_schema(text, source=str(p))


def parse_schema(text: str, source: str = "<schema>") -> Schema:
    """Parse schema TOML text. ``source`` names the file in error messages."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SchemaError(f"invalid TOML: {exc}", file=source,
                          line=int(m.group(1)) if m else None) from None
    return _build(doc, text, source)


def _fail(source: str, key: str, message: str, value: object = None, allowed: str | None = None):
    raise SchemaError(message, file=source, column=key, value=value, allowed=allowed)


def _build(doc: dict, text: str, src: str) -> Schema:
    known_top = {"schema", "goal", "structure", "variable", "objects"}
    for key in doc:
        if key not in known_top:
            _fail(src, key, "unknown top-level table", allowed=", ".join(sorted(known_top)))
    head = doc.get("schema", {})
    name = head.get("name", "")
    if not isinstance(name, str) or not name:
        _fail(src, "schema.name", "missing or empty schema name", name or None, "a non-empty string")

    raw_vars = doc.get("variable")
    if not isinstance(raw_vars, list) or not raw_vars:
        _fail(src, "variable", "no variables declared", allowed="one [[variable]] table per variable")
    variables: list[Variable] = []
    seen: set[str] = set()
    for k, rv in enumerate(raw_vars):
        where = f"variable[{k}]"
        vname = rv.get("name")
        if not isinstance(vname, str) or not _NAME.match(vname):
            _fail(src, f"{where}.name", "bad variable name", vname,
                  "a name of letters, digits, '_' or '-', starting with a letter")
        where = f"variable[{k}] ({vname})"
        if vname in seen:
            _fail(src, f"{where}.name", "duplicate variable name", vname, "unique names")
        if vname in RESERVED_COLUMNS:
            _fail(src, f"{where}.name", "name is reserved for a trial CSV column", vname,
                  "any name but " + ", ".join(RESERVED_COLUMNS))
        seen.add(vname)
        role = rv.get("role")
        if role not in ROLES:
            _fail(src, f"{where}.role", "unknown role", role, ", ".join(ROLES))
        states = rv.get("states")
        if not isinstance(states, list) or len(states) == 0:
            _fail(src, f"{where}.states", "a variable needs at least one state", states,
                  "a non-empty list of state names")
        if len(states) < 2:
            _fail(src, f"{where}.states", "a variable needs at least two states", states,
                  "a list of two or more state names")
        for s in states:
            if not isinstance(s, str) or not s or s.strip().isdigit() or s != s.strip():
                _fail(src, f"{where}.states", "bad state name", s,
                      "non-empty names that are not plain numbers")
        if len({s.lower() for s in states}) != len(states):
            _fail(src, f"{where}.states", "duplicate state names (case-insensitive)", states)
        labels = rv.get("labels", states)
        if not isinstance(labels, list) or len(labels) != len(states):
            _fail(src, f"{where}.labels", "labels must match states one to one", labels,
                  f"a list of {len(states)} strings")
        layer = rv.get("layer", {"object": 1, "action": 1, "effect": 2}[role])
        if not isinstance(layer, int) or isinstance(layer, bool):
            _fail(src, f"{where}.layer", "layer must be an integer", layer)
        intervened = rv.get("intervened", role != "effect")
        if not isinstance(intervened, bool):
            _fail(src, f"{where}.intervened", "intervened must be true or false", intervened)
        unknown = set(rv) - {"name", "role", "states", "labels", "layer", "intervened"}
        if unknown:
            _fail(src, f"{where}", f"unknown key {sorted(unknown)[0]!r}",
                  allowed="name, role, states, labels, layer, intervened")
        variables.append(Variable(vname, role, tuple(State(s, str(l)) for s, l in zip(states, labels)),
                                  layer, intervened))
    by_name = {v.name: v for v in variables}
    for role in ROLES:
        if not any(v.role == role for v in variables):
            _fail(src, "variable", f"no variable has role {role!r}",
                  allowed="at least one object, one action and one effect variable")

    goal_t = doc.get("goal", {})
    goal_keys = ("variable", "state", "weights", "pea_prior")
    for key in goal_t:
        if key not in goal_keys:
            _fail(src, f"goal.{key}", "unknown key in [goal]", key, ", ".join(goal_keys))
    effects = [v.name for v in variables if v.role == "effect"]
    goal = goal_t.get("variable", effects[0])
    if goal not in effects:
        _fail(src, "goal.variable", "the goal must be an effect variable", goal, ", ".join(effects))
    gv = by_name[goal]
    gstate = goal_t.get("state", gv.states[0].name)
    gcode = gv.code_of(gstate) if isinstance(gstate, (str, int)) else None
    if gcode is None:
        _fail(src, "goal.state", f"unknown state of {goal}", gstate, gv.allowed_text())
    wt = goal_t.get("weights")
    if wt is None:
        weights = tuple(1.0 if i == gcode else 0.0 for i in range(gv.card))
    else:
        if not isinstance(wt, dict) or set(wt) != set(gv.state_names):
            _fail(src, "goal.weights", f"weights must name every state of {goal} once", wt,
                  ", ".join(gv.state_names))
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in wt.values()):
            _fail(src, "goal.weights", "weights must be numbers", wt)
        weights = tuple(float(wt[s]) for s in gv.state_names)
    pea_prior = goal_t.get("pea_prior")
    if pea_prior is not None and pea_prior not in PEA_PRIORS:
        _fail(src, "goal.pea_prior", "unknown PEA action prior", pea_prior,
              " or ".join(f'"{p}"' for p in PEA_PRIORS))

    st = doc.get("structure", {})
    k2_order = tuple(st.get("k2_order", ()))
    if k2_order and sorted(k2_order) != sorted(by_name):
        _fail(src, "structure.k2_order", "the K2 order must list every variable exactly once",
              list(k2_order), ", ".join(by_name))
    engineered: dict[str, tuple[str, ...]] = {}
    for child, parents in st.get("engineered", {}).items():
        for x in (child, *parents):
            if x not in by_name:
                _fail(src, f"structure.engineered.{child}", "unknown variable", x, ", ".join(by_name))
        engineered[child] = tuple(parents)
    forbidden = []
    for e in st.get("forbidden_edges", ()):
        if not (isinstance(e, list) and len(e) == 2 and all(x in by_name for x in e)):
            _fail(src, "structure.forbidden_edges", "each forbidden edge is [from, to]", e,
                  "pairs of variable names")
        forbidden.append((e[0], e[1]))
    within = st.get("within_layer_edges", False)
    if not isinstance(within, bool):
        _fail(src, "structure.within_layer_edges", "must be true or false", within)

    obj_vars = [v for v in variables if v.role == "object"]
    catalog: list[CatalogObject] = []
    for oname, spec in doc.get("objects", {}).items():
        key = f"objects.{oname}"
        if isinstance(spec, list):
            if len(spec) != len(obj_vars):
                _fail(src, key, f"expected {len(obj_vars)} feature codes", spec,
                      "codes in the order " + ", ".join(v.name for v in obj_vars))
            pairs = list(zip(obj_vars, spec))
        elif isinstance(spec, dict):
            if set(spec) != {v.name for v in obj_vars}:
                _fail(src, key, "an object must give every object feature once", sorted(spec),
                      ", ".join(v.name for v in obj_vars))
            pairs = [(v, spec[v.name]) for v in obj_vars]
        else:
            _fail(src, key, "an object is a list of codes or a table of features", spec)
        feats = []
        for v, token in pairs:
            code = v.code_of(token) if isinstance(token, (int, str)) and not isinstance(token, bool) else None
            if code is None:
                _fail(src, f"{key}.{v.name}", "value out of range", token, v.allowed_text())
            feats.append(code)
        catalog.append(CatalogObject(oname, tuple(feats)))

    return Schema(name=name, description=str(head.get("description", "")),
                  variables=tuple(variables), goal=goal, goal_state=gcode, weights=weights,
                  catalog=tuple(catalog), k2_order=k2_order, engineered=engineered,
                  within_layer_edges=within, forbidden_edges=tuple(forbidden),
                  pea_prior=pea_prior, source=text)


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
