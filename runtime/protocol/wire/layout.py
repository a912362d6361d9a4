"""How one schema's variables sit in frames: :class:`Layout`.

The wire's limits on a schema (states per variable, variables per frame, actions, catalog
size) are checked here, once, when a layout is built from a schema or a table's
``TableSchema``; the codec then reads the cardinalities it keeps per frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Sequence

from graspaff.errors import InputError

__all__ = ["Layout"]


@dataclass(frozen=True, kw_only=True)
class Layout:
    """How one schema's variables sit in frames: names, state names, catalog order.

    Object features and action variables travel as 4-bit codes (0xF = unknown), so each may
    have at most 15 states and together at most 10 of them fit the 5 payload bytes after seq,
    network and object id. The goal distribution travels as u16 fixed point when it has at
    most 3 states (stability: stable, unstable, lost), else as u8 (at most 6 states).
    """

    schema_name: str
    object_names: tuple[str, ...]
    object_states: tuple[tuple[str, ...], ...]
    action_names: tuple[str, ...]
    action_states: tuple[tuple[str, ...], ...]
    goal_name: str
    goal_states: tuple[str, ...]
    catalog: tuple[tuple[str, tuple[int, ...]], ...] = ()
    # hex SHA-256 of the schema (``Schema.sha256()``), "" if unknown; INFO carries its first
    # 4 bytes so that a client can check it encodes with the server's schema
    schema_sha256: str = field(default="", compare=False)
    # INTERVAL (0x06) is a request only for a table that stores credible intervals; for any
    # other it is an unknown message, as on a controller built from such a table.
    intervals: bool = field(default=False, compare=False)
    # NEXT (0x07) and NEXT_SET (0x08) likewise exist only for a table that stores the
    # next-trial choice of every network.
    next_trial: bool = field(default=False, compare=False)

    def __post_init__(self):
        if len(self.object_names) != len(self.object_states) or not self.object_names:
            raise ValueError("object_names and object_states must match and be non-empty")
        if len(self.action_names) != len(self.action_states) or not self.action_names:
            raise ValueError("action_names and action_states must match and be non-empty")
        nib = len(self.object_names) + len(self.action_names)
        if nib > 10:
            raise ValueError(f"{nib} object+action variables do not fit one frame (at most 10)")
        for name, states in zip(self.object_names + self.action_names,
                                self.object_states + self.action_states):
            if not 2 <= len(states) <= 15:
                raise ValueError(f"variable {name!r} has {len(states)} states; the wire allows 2..15")
        if len(self.action_names) > 6:
            raise ValueError("at most 6 action variables fit a PEA response")
        if not 2 <= len(self.goal_states) <= 6:
            raise ValueError(f"goal {self.goal_name!r} has {len(self.goal_states)} states; allowed 2..6")
        if self.n_actions > 254:
            raise ValueError(f"{self.n_actions} actions; the u8 action index allows at most 254")
        if self.pda_frames > 16:
            raise ValueError(f"a PDA answer would need {self.pda_frames} frames; at most 16")
        if len(self.catalog) > 255:
            raise ValueError("at most 255 catalog objects (id 0xFF means 'by features')")
        for name, feats in self.catalog:
            if len(feats) != len(self.object_names) or any(
                    not 0 <= c < len(s) for c, s in zip(feats, self.object_states)):
                raise ValueError(f"catalog object {name!r} has bad feature codes {feats}")
        # Derived values the codec reads per frame: computed once (not fields: equality and
        # hashing stay those of the data above).
        object.__setattr__(self, "object_cards", tuple(len(s) for s in self.object_states))
        object.__setattr__(self, "action_cards", tuple(len(s) for s in self.action_states))

    @classmethod
    def from_schema(cls, schema) -> "Layout":
        """Layout of a :class:`graspaff.schema.Schema` or a table's ``TableSchema``."""
        if hasattr(schema, "variables"):  # graspaff.schema.Schema
            names = schema.names
            states = tuple(v.state_names for v in schema.variables)
            catalog = tuple((o.name, tuple(o.features)) for o in schema.catalog)
            digest = schema.sha256()
        else:  # graspaff.runtime.table.lookup.TableSchema: catalog is a mapping name -> codes
            names, states = schema.names, schema.states
            catalog = tuple((n, tuple(c)) for n, c in schema.catalog.items())
            try:
                digest = schema.to_schema().sha256()
            except Exception:  # a schema map the core cannot rebuild: no digest to offer
                digest = ""
        return cls(
            schema_name=schema.name,
            object_names=tuple(names[i] for i in schema.object_vars),
            object_states=tuple(tuple(states[i]) for i in schema.object_vars),
            action_names=tuple(names[i] for i in schema.action_vars),
            action_states=tuple(tuple(states[i]) for i in schema.action_vars),
            goal_name=names[schema.goal_index],
            goal_states=tuple(states[schema.goal_index]),
            catalog=catalog, schema_sha256=digest)

    @classmethod
    def problem(cls, schema) -> str | None:
        """Which of the protocol's limits ``schema`` breaks (PROTOCOL.md, "Other schemas"),
        or ``None`` when its tables can travel over CAN and sockets."""
        try:
            cls.from_schema(schema)
        except ValueError as exc:
            return str(exc)
        return None

    @classmethod
    def for_protocol(cls, schema) -> "Layout":
        """:meth:`from_schema`, with a schema past the protocol's limits refused by one
        :class:`~graspaff.errors.InputError` that says which limit and what to do."""
        problem = cls.problem(schema)
        if problem:
            raise InputError(f"schema {schema.name!r} does not fit the CAN/socket protocol: "
                             f"{problem}", allowed="the limits of PROTOCOL.md ('Other schemas'); "
                             "a table of this schema is for in-process use only "
                             "(graspaff build --no-protocol)")
        return cls.from_schema(schema)

    @classmethod
    @functools.cache
    def default(cls) -> "Layout":
        """Layout of the bundled grasp schema (the one ``grasp.dbc`` is rendered for)."""
        from graspaff.schema import default_schema   # lazy (start-up): not on a controller's path
        return cls.from_schema(default_schema())

    @property
    def n_actions(self) -> int:
        out = 1
        for c in (len(s) for s in self.action_states):
            out *= c
        return out

    @property
    def prob_bits(self) -> int:
        """Bits per goal probability in a STABILITY response (16, or 8 beyond 3 states)."""
        return 16 if len(self.goal_states) <= 3 else 8

    @property
    def pda_per_frame(self) -> int:
        """PDA values (u16) per PDA frame: 6 payload bytes after seq and index/flags."""
        return 3

    @property
    def pda_frames(self) -> int:
        return -(-self.n_actions // self.pda_per_frame)

    def action_codes(self, index: int) -> tuple[int, ...]:
        """Codes of action ``index`` (mixed radix over the action variables, last fastest)."""
        if not 0 <= index < self.n_actions:
            raise ValueError(f"action index {index} outside 0..{self.n_actions - 1}")
        codes = []
        for card in reversed(self.action_cards):
            index, c = divmod(index, card)
            codes.append(c)
        return tuple(reversed(codes))

    def action_index(self, codes: Sequence[int]) -> int:
        """Inverse of :meth:`action_codes`."""
        out = 0
        for c, card in zip(codes, self.action_cards, strict=True):
            out = out * card + c
        return out

    def action_name(self, index: int) -> str:
        """``large-power/rotate`` style name of action ``index``."""
        return "/".join(s[c] for s, c in zip(self.action_states, self.action_codes(index)))

    def catalog_id(self, name: str) -> int:
        """0-based catalog id of object ``name`` (KeyError if not in the catalog)."""
        for i, (n, _) in enumerate(self.catalog):
            if n == name:
                return i
        raise KeyError(name)
