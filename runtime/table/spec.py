"""What a query may name: the table's light schema and the parsing of object, action and
network specs into the extended indices the lookups use.

:class:`TableSchema` is the schema as stored in a table (names, states, roles, catalog,
goal), enough to parse and label queries without :mod:`graspaff.schema`.
:class:`SpecParser` is the half of :class:`~graspaff.runtime.table.lookup.Table` that turns specs
into indices: an object is a mixed-radix index over the extended object space
(``unknown`` = a feature's ``card``), an action likewise over the extended action space.
``Table`` inherits from it, so a parse is one ordinary method call (no extra indirection).

Objects may be given as a catalog name, a sequence of 0-based codes per object feature
(``None`` = unknown) or a mapping feature name → state name or code (missing = unknown).
Actions as an action index (mixed radix over the action variables, e.g.
``grasp * n_probe + probe``), a sequence of codes (``None`` = unknown) or a mapping.

Standard library only.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, Sequence

from graspaff.runtime.table.bins import Bins, parse_measurement
from graspaff.runtime.errors import (QueryError, UnknownNetwork, UnknownObject,
                                     UnknownVariable, ValueOutOfRange)

__all__ = ["TableSchema"]

_UNKNOWN_TOKENS = ("?", "unknown", "*")


@dataclass(frozen=True, eq=False)
class TableSchema:
    """The schema as stored in a table: what the runtime needs to parse and label queries."""

    name: str
    names: tuple[str, ...]
    cards: tuple[int, ...]
    roles: tuple[str, ...]
    states: tuple[tuple[str, ...], ...]
    labels: tuple[tuple[str, ...], ...]
    object_vars: tuple[int, ...]
    action_vars: tuple[int, ...]
    goal: str
    goal_index: int
    goal_state: int
    goal_states: tuple[str, ...]
    weights: tuple[float, ...]
    catalog: Mapping[str, tuple[int, ...]]
    raw: Mapping
    # per variable: its Bins when it is a measured feature (the table's `measured` map)
    bins: tuple = ()

    @classmethod
    def from_dict(cls, d: Mapping, measured: Mapping | None = None) -> "TableSchema":
        """Build from a validated payload ``schema`` map (and its ``measured`` map)."""
        vs = d["variables"]
        measured = measured or {}
        bins = tuple(Bins.from_dict(measured[v["name"]]) if v["name"] in measured else None
                     for v in vs) if measured else ()
        names = tuple(v["name"] for v in vs)
        roles = tuple(v["role"] for v in vs)
        states = tuple(tuple(v["states"]) for v in vs)
        g = names.index(d["goal"])
        return cls(name=d["name"], names=names, cards=tuple(len(s) for s in states), roles=roles,
                   states=states, labels=tuple(tuple(v["labels"]) for v in vs),
                   object_vars=tuple(i for i, r in enumerate(roles) if r == "object"),
                   action_vars=tuple(i for i, r in enumerate(roles) if r == "action"),
                   goal=d["goal"], goal_index=g, goal_state=d["goal_state"],
                   goal_states=states[g], weights=tuple(float(w) for w in d["weights"]),
                   catalog=MappingProxyType({n: tuple(c) for n, c in d["catalog"]}),
                   raw=MappingProxyType(dict(d)), bins=bins)

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self.names[i] for i in self.object_vars)

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(self.names[i] for i in self.action_vars)

    @property
    def object_cards(self) -> tuple[int, ...]:
        return tuple(self.cards[i] for i in self.object_vars)

    @property
    def action_cards(self) -> tuple[int, ...]:
        return tuple(self.cards[i] for i in self.action_vars)

    def code(self, var: int, value: object, field: str) -> int:
        """0-based code of ``value`` for variable ``var``; ``card`` for unknown.

        ``value`` is a code, a state name (case-insensitive), ``None`` or ``"?"``/``"unknown"``.
        """
        card = self.cards[var]
        if value is None:
            return card
        bins = self.bins[var] if self.bins else None
        if bins is not None:
            # a measured feature: a float (or a number written as text, with or without its
            # unit) is a measurement, binned by the table's cut points; NaN, ±inf and values
            # outside the declared range are unknown. An int stays a code (binary frames).
            if isinstance(value, float) or (hasattr(value, "dtype") and not hasattr(value, "__index__")):
                code = bins.code(float(value))
                return card if code is None else code
            if isinstance(value, str) and value.strip().lower() not in _UNKNOWN_TOKENS:
                x = parse_measurement(value, bins.unit)
                if x is not None and not any(s.lower() == value.strip().lower()
                                             for s in self.states[var]):
                    code = bins.code(x)
                    return card if code is None else code
        if not isinstance(value, (bool, str)) and hasattr(value, "__index__"):
            code = value.__index__()  # ints, and numpy integers from the compiler side
            if 0 <= code < card:
                return code
        elif isinstance(value, str):
            low = value.strip().lower()
            for k, s in enumerate(self.states[var]):
                if s.lower() == low:
                    return k
            if low in _UNKNOWN_TOKENS:
                return card
        measured = (f", a measurement in {bins.unit} as a float ({bins.lo:g}..{bins.hi:g}; "
                    f"outside: unknown)" if bins is not None else "")
        raise ValueOutOfRange(
            f"not a state of {self.names[var]}", field=field, value=value,
            allowed=f"0-based codes 0..{card - 1}, state names {', '.join(self.states[var])}"
                    f"{measured}, or None for unknown")

    def to_schema(self):
        """The full :class:`graspaff.schema.Schema` (standard library only)."""
        from graspaff.schema import Schema   # lazy (start-up): a controller answering never needs it
        return Schema.from_dict(self.raw)


def offsets(ext_cards: Sequence[int], strides: Sequence[int]) -> list[int]:
    """``Σ stride_k · code_k`` for every point of the space, in C order."""
    out = [0]
    for card, st in zip(ext_cards, strides):
        out = [base + st * c for base in out for c in range(card)]
    return out


class SpecParser:
    """Object, action and network specs → extended indices, and back to codes.

    The base of :class:`~graspaff.runtime.table.lookup.Table`; :meth:`_init_space` lays out the
    extended space from the schema and the payload's validated ``space`` map.
    """

    schema: TableSchema
    networks: tuple[str, ...]
    default_network: int

    def _init_space(self, schema: TableSchema, space: Mapping) -> None:
        s = self.schema = schema
        self.n_actions = int(space["n_actions"])
        self.n_object_points = int(space["n_object_points"])
        self.n_action_points = int(space["n_action_points"])
        self._obj_strides = tuple(space["object_strides"])
        self._act_strides = tuple(space["action_strides"])
        self._obj_ext = tuple(s.cards[i] + 1 for i in s.object_vars)
        self._act_ext = tuple(s.cards[i] + 1 for i in s.action_vars)
        # (card, stride) per position: a known code is < card, unknown is card itself.
        self._obj_axes = tuple((e - 1, st) for e, st in zip(self._obj_ext, self._obj_strides))
        self._act_axes = tuple((e - 1, st) for e, st in zip(self._act_ext, self._act_strides))
        self._obj_pos = {s.names[i]: k for k, i in enumerate(s.object_vars)}
        self._act_pos = {s.names[i]: k for k, i in enumerate(s.action_vars)}
        # Known actions: index (mixed radix over known codes) -> extended action index.
        self._known_actions = tuple(offsets([e - 1 for e in self._act_ext], self._act_strides))
        self._obj_fast, self._act_fast = _fast_parser(self._obj_axes), _fast_parser(self._act_axes)
        self._catalog_ext = {name: self._ext(codes, self._obj_strides)
                             for name, codes in s.catalog.items()}

    @staticmethod
    def _ext(codes: Sequence[int], strides: Sequence[int]) -> int:
        return sum(c * st for c, st in zip(codes, strides))

    def _codes(self, spec, vars_: tuple[int, ...], pos: dict, role: str) -> list[int]:
        s = self.schema
        codes = [s.cards[v] for v in vars_]
        if isinstance(spec, Mapping):
            for key, val in spec.items():
                if key not in pos:
                    raise UnknownVariable(f"not an {role} variable", field=role, value=key,
                                          allowed=", ".join(pos))
                codes[pos[key]] = s.code(vars_[pos[key]], val, f"{role}.{key}")
            return codes
        if isinstance(spec, (list, tuple)):
            if len(spec) != len(vars_):
                raise QueryError(f"expected {len(vars_)} values, one per {role} variable",
                                 field=role, value=list(spec), allowed=", ".join(pos))
            return [s.code(v, val, f"{role}.{s.names[v]}") for v, val in zip(vars_, spec)]
        raise QueryError(f"cannot read an {role} from a {type(spec).__name__}", field=role,
                         value=spec, allowed="a sequence of codes (None = unknown) or a "
                         "mapping variable name → state" + (" or a catalog name" if role == "object"
                                                             else " or an action index"))

    def object_index(self, obj) -> int:
        """Extended mixed-radix index of an object spec (unknown features = their card)."""
        if type(obj) is str:
            try:
                return self._catalog_ext[obj]
            except KeyError:
                raise UnknownObject("not in the table's catalog", field="object", value=obj,
                                    allowed=", ".join(sorted(self._catalog_ext)) or "(empty catalog)") from None
        if type(obj) in (list, tuple):
            idx = self._obj_fast(obj)
            if idx is not None:
                return idx
        return self._ext(self._codes(obj, self.schema.object_vars, self._obj_pos, "object"),
                         self._obj_strides)

    def action_index(self, action) -> int:
        """Extended mixed-radix index of an action spec (``None``: no action variable known)."""
        if action is None:
            return self.n_action_points - 1
        if type(action) is int:
            if 0 <= action < self.n_actions:
                return self._known_actions[action]
            raise ValueOutOfRange("action index out of range", field="action", value=action,
                                  allowed=f"0..{self.n_actions - 1}")
        if type(action) in (list, tuple):
            idx = self._act_fast(action)
            if idx is not None:
                return idx
        if isinstance(action, str):
            raise QueryError("cannot read an action from a string", field="action", value=action,
                             allowed="an action index 0..%d, a sequence of codes (None = unknown) "
                             "or a mapping variable name -> state" % (self.n_actions - 1))
        return self._ext(self._codes(action, self.schema.action_vars, self._act_pos, "action"),
                         self._act_strides)

    def network_index(self, network: int | str | None = None) -> int:
        """Index of a network given by index, name or ``None`` (the default)."""
        if network is None:
            return self.default_network
        if type(network) is int and 0 <= network < len(self.networks):
            return network
        if isinstance(network, str):
            if network in self.networks:
                return self.networks.index(network)
        elif isinstance(network, int) and not isinstance(network, bool):
            if 0 <= network < len(self.networks):
                return network
        raise UnknownNetwork("no such network", field="network", value=network,
                             allowed=", ".join(f"{i}={n}" for i, n in enumerate(self.networks)))

    # --- back from indices to codes and labels ----------------------------------------------
    def action_codes(self, index: int) -> tuple[int, ...]:
        """0-based codes of known action ``index``, one per action variable."""
        if not (isinstance(index, int) and 0 <= index < self.n_actions):
            raise ValueOutOfRange("action index out of range", field="action", value=index,
                                  allowed=f"0..{self.n_actions - 1}")
        return self.ext_codes(self._known_actions[index], "action")

    def action_label(self, index: int) -> str:
        """State names of action ``index`` joined by ``/`` (``large-power/rotate``)."""
        s = self.schema
        return "/".join(s.states[v][c] for v, c in zip(s.action_vars, self.action_codes(index)))

    def ext_codes(self, ext: int, role: str = "object") -> tuple[int | None, ...]:
        """Codes of an extended index (``None`` where unknown)."""
        cards, strides = ((self._obj_ext, self._obj_strides) if role == "object"
                          else (self._act_ext, self._act_strides))
        out = []
        for card, st in zip(cards, strides):
            c = (ext // st) % card
            out.append(None if c == card - 1 else c)
        return tuple(out)


def _fast_parser(axes: Sequence[tuple[int, int]]):
    """``f(spec) -> extended index`` for the common case, a list/tuple of int codes or None,
    or ``None`` for anything else (the general parser then explains what is wrong).

    Generated straight-line code for this schema's (card, stride) per position: the
    generic loop it replaces cost ~3× as much, and a query by codes
    should cost about what a query by catalog name does. Only validated integers are
    formatted into the source."""
    n = len(axes)
    if n == 0:
        return lambda spec: 0 if len(spec) == 0 else None
    # type/int as defaults: local loads, not builtins lookups; a wrong length fails the unpack
    lines = ["def f(spec, type=type, int=int):\n", "    try:\n",
             f"        {', '.join(f'c{k}' for k in range(n))}{',' if n == 1 else ''} = spec\n",
             "    except ValueError:\n        return None\n"]
    terms = []
    for k, (card, stride) in enumerate(axes):
        card, stride = int(card), int(stride)
        term = f"c{k}" if stride == 1 else f"c{k} * {stride}"
        lines += [f"    if type(c{k}) is int and 0 <= c{k} < {card}:\n        i{k} = {term}\n",
                  f"    elif c{k} is None:\n        i{k} = {card * stride}\n",
                  "    else:\n        return None\n"]
        terms.append(f"i{k}")
    lines.append(f"    return {' + '.join(terms)}\n")
    ns: dict = {}
    exec(compile("".join(lines), "<graspaff spec parser>", "exec"), ns)
    return ns["f"]
