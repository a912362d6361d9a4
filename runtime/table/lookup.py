"""A compiled table in memory, and the loaders (bytes → file object → path).

Memory and load time in proportion to the file: the loader keeps each stored block's rows
as they are and, per block, one small generated *locator* that maps an extended index to
the block's row, ``Σ stride_k · code_k`` over the axes the block keeps (FORMAT.md); axes
with stride 0 cost nothing. Nothing is built per point of the extended space except the
coordinate tuples of the stability and support lookups, and those only within half the
file's size (``_coords``), so a table over 16 features loads as fast as its bytes decode. A
spec (object, action, network; parsed by :class:`~graspaff.runtime.table.spec.SpecParser`,
the base class) becomes an extended index, and each answer is a few integer operations (or
tuple subscripts) and one row read — a tuple subscript where the block is kept as tuples,
one ``unpack_from`` of the file's bytes elsewhere (``_rows``) — independent of the table's
size; custom PDA weights cost ``n_actions × r_goal`` multiplications on the stored
``P(s | a, o)`` rows. The raw methods are documented in ``_raw``.

Standard library and msgpack only.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from types import MappingProxyType
from typing import IO, Mapping, NamedTuple

from graspaff.runtime.table import format as fmt
from graspaff.runtime.errors import TableError, TableReadError, ValueOutOfRange
from graspaff.runtime.table import _rows
from graspaff.runtime.table import _coords
from graspaff.runtime.table._locate import Scaled, locator, raw_lookup, stability_answer
from graspaff.runtime.table._misfit import MisfitLookups
from graspaff.runtime.table._raw import RawLookups
from graspaff.runtime.table._rows import as_tuples, packed_best, tuple_blocks
from graspaff.runtime.table.spec import SpecParser, TableSchema

__all__ = ["Stability", "Table", "TableSchema", "default_table_path", "load_table",
           "load_table_file", "loads_table"]


class Stability(NamedTuple):
    """One outcome distribution: ``probs`` (floats), ``raw`` (fixed point, sums to the
    table's scale), ``support`` (training trials behind it) and ``novel`` (support == 0).

    A named tuple rather than a frozen dataclass: it is built on every query, and a tuple
    is built in less than half the time (≈ 0.25 µs against ≈ 0.6 µs here)."""

    probs: tuple[float, ...]
    raw: tuple[int, ...]
    support: int
    novel: bool


class Table(RawLookups, MisfitLookups, SpecParser):
    """A loaded, validated table. Build with :func:`load_table` or :func:`loads_table`.

    Attributes: ``format_version``, ``checksum`` (SHA-256 of the payload), ``built_at``
    (unix seconds, from the build inputs), ``networks`` (names), ``default_network``
    (index), ``scale`` and ``resolution`` (fixed point), ``schema`` (:class:`TableSchema`),
    ``n_actions``, ``n_object_points`` / ``n_action_points`` (extended), ``provenance``,
    ``size`` (bytes), ``source``, ``packed`` (every block kept as the file's bytes) and
    ``tuple_blocks`` (how many stability blocks are kept as tuples; runtime/table/_rows.py)
    and ``coord_bytes`` (what the coordinate tuples cost; runtime/table/_coords.py).
    """

    def __init__(self, contents: fmt.TableContents, source: str = "<bytes>"):
        p = contents.payload
        self.source = source
        self.format_version = contents.version
        self.checksum = contents.sha256
        self.size = contents.size
        s = TableSchema.from_dict(p["schema"], p.get("measured"))
        # measured features: name -> Bins (unit, range, cut points, origin); FORMAT.md
        self.measured = MappingProxyType({n: b for n, b in zip(s.names, s.bins) if b is not None})
        self.measured_meta = MappingProxyType(dict(p.get("measured", {})))
        self.provenance = MappingProxyType(dict(p["provenance"]))
        self.built_at = int(p["provenance"]["built_at"])
        self.scale = int(p["fixed_point"]["scale"])
        self.resolution = float(p["fixed_point"]["resolution"])
        nets = p["networks"]
        self.networks = tuple(n["name"] for n in nets)
        self.default_network = int(p["default_network"])
        self._net_meta = tuple(MappingProxyType(n) for n in nets)
        self._init_space(s, p["space"])
        self.object_strides, self.action_strides = self._obj_strides, self._act_strides
        n_obj_axes = len(self._obj_ext)
        cache: dict[int, tuple] = {}
        # Memory that follows the file (runtime/table/_rows.py): every block stays the file's
        # bytes, except the stability blocks (the hot path) that fit as tuples in a budget of
        # half the file's size. Floats are made per lookup, never kept.
        fast = tuple_blocks(p["blocks"], contents.rows, contents.size, _rows.TUPLE_BUDGET)
        self.packed = not fast
        self.tuple_blocks = len(fast)

        def block(ref: int):
            # Per *stored* block, once (shared by every network that refers to it): its rows,
            # float rows and best action per row, and the expression extended index -> row.
            if ref in cache:
                return cache[ref]
            b, rows = p["blocks"][ref], contents.rows[ref]
            st = b["strides"]
            o_axes = (self._obj_ext, self._obj_strides, st[:n_obj_axes])
            a_axes = ((self._act_ext, self._act_strides, st[n_obj_axes:])
                      if b["kind"] in ("stability", "support", "interval") else None)
            if ref in fast:
                rows = as_tuples(rows)
            f_rows = Scaled(rows, self.scale) if b["kind"] not in ("support", "next") else None
            best = packed_best(rows) if b["kind"] in ("pda", "pea") else None
            axes = tuple(k for k, x in enumerate(st) if x)
            cache[ref] = (rows, f_rows, best, o_axes, a_axes, axes)
            return cache[ref]

        by_kind = {kind: [block(n["blocks"][kind]) for n in nets]
                   for kind in ("stability", "support", "pda", "pea")}
        # Optional per network (format 2): the credible interval of the desired goal state.
        self._has_interval = tuple("interval" in n["blocks"] for n in nets)
        intervals = [block(n["blocks"]["interval"]) for n in nets if "interval" in n["blocks"]]
        # Optional per network: the stored next-trial choice (NEXT; FORMAT.md "Blocks").
        self._has_next = tuple("next" in n["blocks"] for n in nets)
        nexts = [block(n["blocks"]["next"]) for n in nets if "next" in n["blocks"]]
        # Optional per network (with its intervals): the sorted keys obj_ext * n_action_points
        # + action_ext of the misfit entries, as stored (a typed view: memory follows the file).
        self._misfit = tuple(contents.rows[n["blocks"]["misfit"]] if "misfit" in n["blocks"]
                             else () for n in nets)
        self.stored_rows = sum(len(b[0]) for b in cache.values())
        self._axes = {kind: tuple(b[5] for b in blocks) for kind, blocks in by_kind.items()}

        def per_net(kind: str, which: int):
            return [(b[which], b[3], b[4]) for b in by_kind[kind]]

        def locators(kind: str, which: int):
            return tuple(locator(rows, o, a) for rows, o, a in per_net(kind, which))

        # Per network: callables extended index(es) -> stored row (raw ints, floats) and the
        # best action of PDA and PEA rows (lowest index on ties). Memory is the stored rows.
        self._stab, self._sup = locators("stability", 0), locators("support", 0)
        self._pda, self._pda_f, self._best = (locators("pda", 0), locators("pda", 1),
                                              locators("pda", 2))
        self._pea_f, self._pea_best = locators("pea", 1), locators("pea", 2)
        # The raw lookups (protocol hot path): one generated, range-checked function each,
        # bound on the instance so that a call is a plain function call (no bound method).
        # The stability and support ones, then the query API's, read their offsets from
        # coordinate tuples while the budget lasts (runtime/table/_coords.py).
        n_o, n_a = self.n_object_points, self.n_action_points
        coords = _coords.Coordinates(_coords.COORD_BUDGET * contents.size)
        self.stability_raw = raw_lookup(per_net("stability", 0), n_o, n_a, self._range, coords)
        self.support_raw = raw_lookup(per_net("support", 0), n_o, n_a, self._range, coords)
        self._answer = tuple(
            stability_answer((st[0], st[3], st[4]), (su[0], su[3], su[4]), Stability, self.scale,
                             n_o, n_a, coords)
            for st, su in zip(by_kind["stability"], by_kind["support"]))
        self.coord_bytes = int(_coords.COORD_BUDGET * contents.size - coords.left)
        self.pda_raw = raw_lookup(per_net("pda", 0), n_o, None, self._range)
        self.pea_raw = raw_lookup(per_net("pea", 0), n_o, None, self._range)
        self.best_raw = raw_lookup(per_net("pda", 2), n_o, None, self._range)
        self.pea_best_raw = raw_lookup(per_net("pea", 2), n_o, None, self._range)
        if all(self._has_interval):
            self.interval_raw = raw_lookup([(b[0], b[3], b[4]) for b in intervals], n_o, n_a,
                                           self._range)
        else:   # some networks have none: the method below checks which, then looks up
            self._interval = tuple(locator(b[0], b[3], b[4]) for b in intervals)
        self.interval_level = float(self.provenance.get("params", {}).get("interval_level", 0.9))
        if all(self._has_next):
            self.next_raw = raw_lookup([(b[0], b[3], b[4]) for b in nexts], n_o, None, self._range)
        else:
            self._next = tuple(locator(b[0], b[3], b[4]) for b in nexts)

    def block_axes(self, kind: str, network: int | str | None = None) -> tuple[int, ...]:
        """Domain axes (object axes, then action axes) the ``kind`` block of a network varies
        along; along every other axis its answer is the same (stride 0)."""
        return self._axes[kind][self.network_index(network)]

    def interval(self, obj, action, network: int | str | None = None) -> tuple[float, float] | None:
        """The credible interval (``interval_level``, 0.9) of ``P(goal state | o, a)``, or
        ``None`` when the network stores none."""
        net = self.network_index(network)
        if not self._has_interval[net]:
            return None
        lo, hi = self.interval_raw(self.object_index(obj), self.action_index(action), net)
        return lo / self.scale, hi / self.scale

    # --- the query API ------------------------------------------------------------------------
    def stability(self, obj, action, network: int | str | None = None) -> Stability:
        """``P(goal | object, action)`` with its support and novelty flag."""
        net = self.network_index(network)
        o, a = self.object_index(obj), self.action_index(action)
        return self._answer[net](o, a)

    def support(self, obj, action=None, network: int | str | None = None) -> int:
        """Training trials behind the answer (``action=None``: any action)."""
        net = self.network_index(network)
        return self._sup[net](self.object_index(obj), self.action_index(action))

    def novel(self, obj, action=None, network: int | str | None = None) -> bool:
        """True when the answer rests on the prior alone (no supporting trial)."""
        return self.support(obj, action, network) == 0

    def pda(self, obj, network: int | str | None = None, weights=None) -> tuple[float, ...]:
        """PDA (thesis eq. 4, shifted so the worst action scores 0) over the known actions.

        ``weights`` (one per goal state, or a mapping state name → weight) replaces the
        schema's; the answer is then computed from the stored ``P(s | a, o)`` rows.
        """
        net = self.network_index(network)
        o = self.object_index(obj)
        if weights is None:
            return self._pda_f[net](o)
        w = self._weights(weights)
        get = self._stab[net]
        scores = [sum(wk * x for wk, x in zip(w, get(o, a))) / self.scale
                  for a in self._known_actions]
        lo = min(scores)
        shifted = [sc - lo for sc in scores]
        total = sum(shifted)
        n = len(scores)
        # The compiler's rule (affordances.pda): scores equal up to rounding are "ALL".
        if total <= 1e-12 * max(1.0, max(abs(x) for x in w)) * n:
            return (1.0 / n,) * n
        return tuple(x / total for x in shifted)

    def _weights(self, weights) -> tuple[float, ...]:
        states = self.schema.goal_states
        if isinstance(weights, Mapping):
            unknown = [k for k in weights if k not in states]
            if unknown or len(weights) != len(states):
                raise ValueOutOfRange("weights must name every goal state once", field="weights",
                                      value=dict(weights), allowed=", ".join(states))
            weights = [weights[k] for k in states]
        elif not isinstance(weights, (str, bytes)) and hasattr(weights, "__iter__"):
            weights = list(weights)
        if (not isinstance(weights, list) or len(weights) != len(states)
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           and math.isfinite(x) for x in weights)):
            raise ValueOutOfRange(f"expected {len(states)} finite numbers", field="weights",
                                  value=weights, allowed="one weight per state of "
                                  f"{self.schema.goal}: {', '.join(states)}")
        return tuple(float(x) for x in weights)

    def pea(self, obj, network: int | str | None = None) -> tuple[int, float]:
        """PEA (eq. 5): ``(action index, P(a | o, goal state))`` of the most likely action."""
        i, raw = self._pea_best[self.network_index(network)](self.object_index(obj))
        return i, raw / self.scale

    def pea_probs(self, obj, network: int | str | None = None) -> tuple[float, ...]:
        """``P(a | o, goal state)`` over the known actions."""
        return self._pea_f[self.network_index(network)](self.object_index(obj))

    def best_action(self, obj, network: int | str | None = None) -> tuple[int, float]:
        """``(action index, PDA)`` of the recommended action (lowest index on ties)."""
        i, raw = self._best[self.network_index(network)](self.object_index(obj))
        return i, raw / self.scale

    def best_actions(self, obj, network: int | str | None = None) -> tuple[int, ...]:
        """Every action whose PDA is within one fixed-point unit of the best; all of them
        means the thesis's "ALL" (no action is better than another)."""
        row = self._pda[self.network_index(network)](self.object_index(obj))
        top = max(row)
        return tuple(i for i, x in enumerate(row) if x >= top - 1)

    @property
    def in_process_only(self) -> bool:
        """True if the table was built with ``--no-protocol`` (not for CAN or sockets)."""
        return self.provenance.get("protocol", True) is False

    def network_info(self, network: int | str | None = None) -> Mapping:
        """Name, method, structure and settings of a network, as stored."""
        return self._net_meta[self.network_index(network)]

    def __repr__(self) -> str:
        return (f"<Table {self.schema.name!r} v{self.format_version} networks={list(self.networks)} "
                f"default={self.networks[self.default_network]!r} sha256={self.checksum.hex()[:12]}>")


# --- loaders: bytes → file object → path; the logic is in the first -------------------------

def _decoded(data: bytes, source: str, limits: fmt.Limits) -> fmt.TableContents:
    try:
        return fmt.decode_table(data, limits)
    except TableError as exc:
        raise exc.with_source(source) from None


def loads_table(data: bytes, *, source: str = "<bytes>",
                limits: fmt.Limits = fmt.DEFAULT_LIMITS) -> Table:
    """A :class:`Table` from file bytes; a :class:`TableError` subclass says what is wrong."""
    return Table(_decoded(data, source, limits), source)


def load_table_file(fh: IO[bytes], *, source: str | None = None,
                    limits: fmt.Limits = fmt.DEFAULT_LIMITS) -> Table:
    """A :class:`Table` from a binary file object (reads at most the size limit + 1 byte)."""
    src = str(source or getattr(fh, "name", None) or "<file>")
    try:
        data = _read_at_most(fh, limits.max_file_bytes + 1)
    except OSError as exc:
        raise TableReadError(f"cannot read the table: {exc.strerror or exc}", source=src) from None
    contents = _decoded(data, src, limits)
    del data      # decoded: the file's bytes are garbage before the lookups are generated
    return Table(contents, src)


def _read_at_most(fh: IO[bytes], limit: int) -> bytes:
    """Up to ``limit`` bytes. ``fh.read(limit)`` would allocate the whole limit (16 MiB) up
    front whatever the file's size; read in chunks instead, so memory follows the file."""
    chunks, total = [], 0
    while total < limit:
        chunk = fh.read(min(1 << 16, limit - total))
        if not chunk:
            break
        chunks.append(chunk)
        total += len(chunk)
    return b"".join(chunks)


def load_table(path: str | os.PathLike, *, limits: fmt.Limits = fmt.DEFAULT_LIMITS) -> Table:
    """A :class:`Table` from a file path (logged at DEBUG: size and load time)."""
    import time
    t0 = time.perf_counter()
    try:
        with open(path, "rb") as fh:
            table = load_table_file(fh, source=str(path), limits=limits)
            size = fh.tell()
    except OSError as exc:
        raise TableReadError(f"cannot open the table: {exc.strerror or exc} (give a table file: "
                             f"--table FILE, or build one with 'graspaff build')",
                             source=str(path)) from None
    import logging
    logging.getLogger("graspaff.runtime.table").debug(
        "loaded %s: %d B in %.1f ms", path, size, (time.perf_counter() - t0) * 1e3)
    return table


def default_table_path() -> Path:
    """Path of the shipped table (package data ``graspaff.tables/grasp.msgpack``)."""
    # The package's own folder, not importlib.resources: that would import tempfile, shutil,
    # zipfile and three compressors into a controller process that needs none of them.
    import graspaff.tables   # lazy (start-up): only for the shipped table; a stripped install may lack it
    return Path(graspaff.tables.__file__).resolve().parent / "grasp.msgpack"
