"""``graspaff export-c``: a compiled table as C99 for a microcontroller (``docs/embedded.md``).

The output is one header and one source file: the table's blocks as ``static const`` arrays
of the smallest unsigned type that holds their values (so they stay in flash), the schema
as enums and name arrays, the schema and table digests, typed lookups for every block kind
by extended index and by codes, the best-action rules, and ``PREFIX_handle_frame``, which
answers the CAN protocol (``runtime/PROTOCOL.md``) byte for byte as the Python responder
does (INFO in the two-frame layout of format 2's protocol).

Why generated rather than a C loader: a Cortex-M has no file system and no heap; constant
arrays sit in flash at no RAM cost, and a compiler folds the schema's strides into the code.
The generator reads the table through the runtime's own loader (``format.decode_table``,
which validated everything) and walks the networks' ``blocks`` maps generically: any block
kind becomes an array and an accessor; only the protocol's meaning (support, stability,
PDA, PEA, interval) is tied to kind names. Nothing here assumes the grasp schema.

Standard library only (plus the runtime); the text of both files and the fixed C they
embed live in the private package :mod:`._c`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from graspaff.atomic import atomic_write_text
from graspaff.compiler.emit._c.text import Namer, check_prefix, ident, schema_sha256 as _schema_sha256
from graspaff.errors import GraspaffError, describe
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import Table
from graspaff.runtime.protocol.wire import Layout
from graspaff.compiler.emit._c.header import header_text
from graspaff.compiler.emit._c.source import source_text
from graspaff.runtime.errors import TableError

__all__ = ["CExport", "ExportError", "default_prefix", "export_c", "generate", "info_frames",
           "write_export"]

# The kinds the frame handler gives a meaning to; every other kind is exported generically.
HANDLER_KINDS = ("stability", "support", "pda", "pea")
INTERVAL_KIND = "interval"
NEXT_KIND = "next"
# Sparse (sorted keys, FORMAT.md "Misfit"): never a generic block; exported with the intervals
# as one sorted key array and a binary search (the INTERVAL answer's MISFIT bit).
MISFIT_KIND = "misfit"
# names the generated API already uses (a block kind may not take them)
_RESERVED_KIND_NAMES = {"row", "object_index", "action_index", "catalog_index", "action_codes",
                        "known_action_index", "schema_matches", "best", "pea_best",
                        "handle_frame", "choice", "frame", "block"}


class ExportError(GraspaffError):
    """The table cannot be exported as asked (bad prefix, unknown network, a schema the
    protocol cannot carry, an output folder that cannot be written)."""


@dataclass(frozen=True)
class _Block:
    index: int            # in the generated array of blocks
    kind: str
    values: tuple[int, ...]
    width: int            # bytes per value: 1, 2, 4
    row_len: int
    strides: tuple[int, ...]
    users: tuple[str, ...]   # networks that read it
    has_action: bool         # varies over (object, action), not objects alone


@dataclass(frozen=True)
class _Kind:
    name: str             # as in the table
    cname: str            # lower-case C fragment
    row_len: int
    has_action: bool
    ctype: str


@dataclass
class CExport:
    """What :func:`generate` made: file texts and facts for the command's summary."""

    prefix: str
    header_name: str
    source_name: str
    header: str
    source: str
    networks: tuple[str, ...]
    default_network: str
    kinds: tuple[str, ...]
    data_bytes: int                      # the blocks' arrays, each block once (+ misfit keys)
    blocks: int
    misfit_keys: int = 0                 # flagged entries exported (with --intervals)
    schema_name: str = ""
    schema_sha256: str = ""              # hex, as in the header
    notes: list[str] = field(default_factory=list)


def default_prefix(schema_name: str) -> str:
    """A C prefix from the schema name: ``grasp`` -> ``grasp``, ``my push`` -> ``my_push``."""
    out = ident(schema_name).lower()[:24].rstrip("_")
    return out if check_prefix(out) is None else "graspaff"


def _width(values) -> int:
    top = max(values) if values else 0
    return 1 if top <= 0xFF else 2 if top <= 0xFFFF else 4


def _flat(rows) -> tuple[tuple[int, ...], int]:
    if rows and isinstance(rows[0], tuple):
        return tuple(v for r in rows for v in r), len(rows[0])
    return tuple(int(v) for v in rows), 1


def _kind_ctype(kind: str, blocks: list[_Block]) -> str:
    dtypes = fmt.BLOCK_KINDS.get(kind, (None, ()))[1]
    if "u32" in dtypes or max(b.width for b in blocks) == 4:
        return "uint32_t"
    return "uint16_t"


def _select_networks(table, names: Sequence[str] | None) -> tuple[list[int], int, list[str]]:
    """Indices of the networks to export, the default's index among them, notes."""
    notes: list[str] = []
    if not names:
        return list(range(len(table.networks))), table.default_network, notes
    picked = []
    for n in names:
        if n not in table.networks:
            raise ExportError(describe("no such network in the table", "--networks", n,
                                       ", ".join(table.networks)))
        if table.networks.index(n) in picked:
            raise ExportError(describe("network listed twice", "--networks", n))
        picked.append(table.networks.index(n))
    if table.default_network in picked:
        return picked, picked.index(table.default_network), notes
    notes.append(f"the table's default network {table.networks[table.default_network]!r} is not "
                 f"exported; the default of the C table is {table.networks[picked[0]]!r}")
    return picked, 0, notes


def _in_process_only(payload) -> bool:
    """Marked for in-process use only: built with ``--no-protocol`` (provenance
    ``protocol: false``, as :attr:`graspaff.runtime.table.lookup.Table.in_process_only` reads it)."""
    return payload.get("provenance", {}).get("protocol", True) is False


def info_frames(table, payload, nets: list[int], default: int, has_interval: bool,
                has_next: bool = False) -> list[bytes]:
    """Bytes 1..7 of the two INFO_RESP frames (byte 0 is the request's seq)."""
    built = min(max(int(table.built_at), 0), 0xFFFFFFFF)
    f0 = bytes((min(int(table.format_version), 15), min(len(nets), 255), default)) + built.to_bytes(4, "little")
    flags = ((1 if has_interval else 0) | (2 if _in_process_only(payload) else 0)
             | (4 if has_next else 0))
    f1 = bytes((flags | 1 << 4,)) + _schema_sha256(table)[:4] + bytes(table.checksum)[:2]
    return [f0, f1]


def generate(contents, prefix: str | None = None, networks: Sequence[str] | None = None,
             next_trial: bool = False, intervals: bool = False) -> CExport:
    """The C export of decoded table ``contents`` (``format.decode_table``).

    ``next_trial``: also export the stored next-trial choice and answer NEXT / NEXT_SET (an
    opt-in: it costs flash, ~8.6 kB for the shipped five-network table, which would push the
    default export past the 64 KiB budget of docs/embedded.md). Without it the C answers
    them ``UNKNOWN_MESSAGE``, as for a table built with ``--no-next-trial``.

    ``intervals``: also export the credible-interval blocks and answer INTERVAL (an opt-in
    too: the intervals average over bootstrap structures and are stored over their axes,
    ~72 kB for the shipped table, which alone would pass the 64 KiB budget). Without it the
    C answers INTERVAL ``UNKNOWN_MESSAGE`` and INFO says the export has no intervals."""

    table = Table(contents)
    payload = contents.payload
    prefix = prefix or default_prefix(table.schema.name)
    why = check_prefix(prefix)
    if why:
        raise ExportError(describe(why, "--prefix", prefix, "a C identifier such as grasp or "
                                   "gripper_table, at most 24 characters"))
    try:
        layout = Layout.from_schema(table.schema)
    except ValueError as exc:
        raise ExportError(f"the table's schema {table.schema.name!r} does not fit the CAN "
                          f"protocol: {exc}") from None
    if table.scale != fmt.SCALE:
        raise ExportError(f"fixed-point scale {table.scale}; the protocol needs {fmt.SCALE}")
    nets, default, notes = _select_networks(table, networks)
    net_meta = [payload["networks"][i] for i in nets]

    # kinds: the format's order first, then any other kind the networks use
    seen = {k for n in net_meta for k in n["blocks"]}
    seen.discard(MISFIT_KIND)
    if not next_trial:
        seen.discard(NEXT_KIND)
    if not intervals:
        seen.discard(INTERVAL_KIND)
    order = [k for k in fmt.BLOCK_KINDS if k in seen] + sorted(seen - set(fmt.BLOCK_KINDS))
    for k in HANDLER_KINDS:
        if any(k not in n["blocks"] for n in net_meta):
            raise ExportError(f"network without a {k!r} block; the frame handler needs "
                              f"{', '.join(HANDLER_KINDS)}")
    n_axes = len(layout.object_names) + len(layout.action_names)
    blocks, refs = _collect_blocks(contents, table, nets, order, n_axes)
    kinds = _describe_kinds(order, blocks, layout)
    has_interval = any(k.name == INTERVAL_KIND for k in kinds)
    # NEXT needs the choice of every exported network (as the Python runtime's has_next)
    has_next = next_trial and all(NEXT_KIND in n["blocks"] for n in net_meta)
    if next_trial and not has_next:
        raise ExportError("--next-trial: a network stores no next-trial choice (built with "
                          "--no-next-trial?); rebuild the table or export without it")
    info = info_frames(table, payload, nets, default, has_interval, has_next)
    net_blocks = [[refs[n["blocks"][k.name]] if k.name in n["blocks"] else 255 for k in kinds]
                  for n in net_meta]
    misfit = _misfit_keys(contents, net_meta) if has_interval else None
    ctx = _Context(prefix, table, layout, nets, default, kinds, blocks, net_blocks, info,
                   has_interval, notes, has_next, misfit)
    misfit_bytes = 0 if misfit is None else misfit.data_bytes
    return CExport(prefix=prefix, header_name=f"{prefix}.h", source_name=f"{prefix}.c",
                   header=_header(ctx), source=_source(ctx),
                   networks=tuple(table.networks[i] for i in nets),
                   default_network=table.networks[nets[default]],
                   kinds=tuple(k.name for k in kinds),
                   data_bytes=sum(len(b.values) * b.width for b in blocks) + misfit_bytes,
                   blocks=len(blocks), misfit_keys=0 if misfit is None else len(misfit.keys),
                   schema_name=table.schema.name, schema_sha256=_schema_sha256(table).hex(),
                   notes=notes)


def _collect_blocks(contents, table, nets, order, n_axes) -> tuple[list[_Block], dict[int, int]]:
    """The blocks the exported networks read, each once, in order of first use; and the map
    table block index -> exported block index."""
    payload = contents.payload
    refs: dict[int, int] = {}
    blocks: list[_Block] = []
    for i in nets:
        for kind in order:
            ref = payload["networks"][i]["blocks"].get(kind)
            if ref is None or ref in refs:
                continue
            values, row_len = _flat(contents.rows[ref])
            st = tuple(payload["blocks"][ref]["strides"])
            refs[ref] = len(blocks)
            users = tuple(table.networks[j] for j in nets
                          if payload["networks"][j]["blocks"].get(kind) == ref)
            blocks.append(_Block(len(blocks), kind, values, _width(values), row_len,
                                 st + (0,) * (n_axes - len(st)), users, len(st) == n_axes))
    if len(blocks) > 254:    # the network -> block map is u8, 255 = none
        raise ExportError(f"{len(blocks)} distinct blocks; the C export holds at most 254")
    return blocks, refs


@dataclass(frozen=True)
class _Misfit:
    """The exported networks' misfit keys: one sorted run per distinct key set, in ``keys``;
    network ``k`` reads ``keys[first[k] : first[k] + count[k]]``."""

    keys: tuple[int, ...]
    first: tuple[int, ...]
    count: tuple[int, ...]
    wide: bool               # keys need 64 bits (n_object_points x n_action_points > 2^32)

    @property
    def data_bytes(self) -> int:
        return max(len(self.keys), 1) * (8 if self.wide else 4) + 8 * len(self.first)


def _misfit_keys(contents, net_meta) -> _Misfit:
    """Each exported network's stored misfit keys (none without the block: a table built
    before it), networks with the same keys sharing one run. Cost: the flagged entries."""
    space = contents.payload["space"]
    wide = space["n_object_points"] * space["n_action_points"] > 0xFFFFFFFF
    keys: list[int] = []
    runs: dict[tuple[int, ...], int] = {}
    first, count = [], []
    for n in net_meta:
        ref = n["blocks"].get(MISFIT_KIND)
        ks = tuple(int(k) for k in contents.rows[ref]) if ref is not None else ()
        if ks and ks not in runs:
            runs[ks] = len(keys)
            keys.extend(ks)
        first.append(runs.get(ks, 0))
        count.append(len(ks))
    return _Misfit(tuple(keys), tuple(first), tuple(count), wide)


def _describe_kinds(order, blocks: list[_Block], layout) -> list[_Kind]:
    """One :class:`_Kind` per kind; the kinds the protocol reads must have its row shapes."""
    expect = {"stability": (len(layout.goal_states), True), "support": (1, True),
              "pda": (layout.n_actions, False), "pea": (layout.n_actions, False),
              INTERVAL_KIND: (2, True), NEXT_KIND: (12, False)}
    kinds, namer = [], Namer()
    for k in order:
        bs = [b for b in blocks if b.kind == k]
        shapes = {(b.row_len, b.has_action) for b in bs}
        if len(shapes) != 1:
            raise ExportError(f"blocks of kind {k!r} differ in row length or domain: {sorted(shapes)}")
        shape = shapes.pop()
        if k in expect and shape != expect[k]:
            raise ExportError(f"blocks of kind {k!r} have rows of {shape[0]} over "
                              f"{'object x action' if shape[1] else 'objects'}; the protocol "
                              f"reads {expect[k][0]} over "
                              f"{'object x action' if expect[k][1] else 'objects'}")
        cname = namer(ident(k).lower())
        if cname in _RESERVED_KIND_NAMES:
            raise ExportError(f"block kind {k!r} would shadow the generated function {cname!r}")
        kinds.append(_Kind(k, cname, shape[0], shape[1], _kind_ctype(k, bs)))
    return kinds


@dataclass
class _Context:
    prefix: str
    table: object
    layout: object
    nets: list[int]
    default: int
    kinds: list[_Kind]
    blocks: list[_Block]
    net_blocks: list[list[int]]
    info: list[bytes]
    has_interval: bool
    notes: list[str]
    has_next: bool = False
    misfit: _Misfit | None = None      # with the intervals only

    @property
    def P(self) -> str:
        return self.prefix.upper()


def _header(c: _Context) -> str:
    return header_text(c)


def _source(c: _Context) -> str:
    return source_text(c)


def export_c(table_path: str | os.PathLike, out_dir: str | os.PathLike, *,
             prefix: str | None = None, networks: Sequence[str] | None = None,
             next_trial: bool = False, intervals: bool = False) -> tuple[CExport, list[Path]]:
    """Load ``table_path``, generate, and write ``out_dir/PREFIX.h`` and ``.c`` atomically."""
    path = Path(table_path)
    if not path.is_file():
        raise ExportError(describe("no such table file" if not path.exists() else "not a file",
                                   "--table", str(path)))
    try:
        contents = fmt.decode_table(path.read_bytes())
    except TableError as exc:
        raise ExportError(f"--table {path}: {exc}") from None
    except OSError as exc:
        raise ExportError(f"--table {path}: cannot read: {exc.strerror or exc}") from None
    result = generate(contents, prefix, networks, next_trial=next_trial, intervals=intervals)
    return result, write_export(result, out_dir)


def write_export(result: CExport, out_dir: str | os.PathLike) -> list[Path]:
    """Write the two files (each atomically; the header last, so a build that sees the new
    header sees the new source)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ExportError(describe("not a folder", "--out", str(out), "a folder to write "
                                   f"{result.header_name} and {result.source_name} into"))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(describe(f"cannot create the folder: {exc.strerror or exc}", "--out",
                                   str(out))) from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ExportError(describe("folder is not writable", "--out", str(out)))
    paths = [out / result.source_name, out / result.header_name]
    try:
        atomic_write_text(paths[0], result.source)
        atomic_write_text(paths[1], result.header)
    except OSError as exc:
        raise ExportError(describe(f"cannot write: {exc.strerror or exc}", "--out", str(out))) from None
    return paths
