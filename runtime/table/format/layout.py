"""The vocabulary of the compiled-table format: version, fixed point, roles, block kinds,
loader limits, strides and the row codec (FORMAT.md).

Private: import these through :mod:`graspaff.runtime.table.format`, the one public module of the
format; this module and :mod:`graspaff.runtime.table.format.payload` are its implementation,
split so that the payload's validation reads apart from the container.

Standard library only.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from graspaff.runtime.errors import CorruptTableError

__all__ = ["BLOCK_KINDS", "DEFAULT_LIMITS", "FORMAT_NAME", "FORMAT_VERSION", "Limits",
    "NETWORK_BLOCKS", "NEXT_MODES", "NEXT_REASONS", "NEXT_ROW", "NEXT_TIE", "OPTIONAL_BLOCKS",
    "PACK_OPTIONS", "PROB_DTYPE", "ROLES", "SCALE", "SPARSE_DOMAIN", "c_strides", "decode_keys",
    "decode_rows", "encode_rows", "misfit_dtype"]

FORMAT_NAME = "graspaff-table"
# 2: optional per-network `interval` blocks (credible intervals), support over the axes the
# answer depends on, provenance `protocol`, `unknown` and `pea_prior` settings. The optional
# `next` and `misfit` blocks came later without a bump: every table without them loads as
# before (FORMAT.md "Blocks").
FORMAT_VERSION = 2
# Fixed point: unsigned 16-bit, every probability row sums to exactly SCALE, so one unit is
# 1/65535 and every stored probability is within one unit of the exact value.
PROB_DTYPE = "u16"
SCALE = 65535
ROLES = ("object", "action", "effect")
# The domain of a sparse block: a list of extended (object, action) keys, not rows per point.
SPARSE_DOMAIN = "keys"
# kind -> (domain, dtype(s)); a block's domain is the extended axes it is defined over.
BLOCK_KINDS = {
    "stability": ("object+action", ("u16",)),   # P(goal | o, a): rows of r_goal
    "support": ("object+action", ("u16", "u32")),  # trials behind the answer: rows of 1
    "pda": ("object", ("u16",)),                 # PDA over the known actions (eq. 4)
    "pea": ("object", ("u16",)),                 # P(a | o, goal state) (eq. 5)
    "interval": ("object+action", ("u16",)),     # (lo, hi) of P(goal state | o, a): rows of 2
    "next": ("object", ("u16",)),                # next-trial choice: NEXT_ROW values a row
    # sparse: the sorted keys obj_ext * n_action_points + action_ext of the flagged entries
    "misfit": (SPARSE_DOMAIN, ("u32", "u64")),
}
NETWORK_BLOCKS = ("stability", "support", "pda", "pea")   # every network has these
OPTIONAL_BLOCKS = ("interval", "next", "misfit")          # and may have these (misfit: with interval)
# The `next` block (what to try next): per mode exploit, explore, mix the values
# (action, score, gain, reason); FORMAT.md "Blocks".
NEXT_MODES = ("exploit", "explore", "mix")
NEXT_ROW = 4 * len(NEXT_MODES)
NEXT_REASONS = {1: "never_tried", 2: "best_known", 3: "uncertain", 4: "learned"}
NEXT_TIE = 0x100                                           # bit of a reason value
_DTYPES = {"u16": ("H", 2, 0xFFFF), "u32": ("I", 4, 0xFFFFFFFF),
           "u64": ("Q", 8, 0xFFFFFFFFFFFFFFFF)}

# Options for packing; the container and payload are packed with the same ones.
PACK_OPTIONS = {"use_bin_type": True, "use_single_float": False, "strict_types": False}


@dataclass(frozen=True)
class Limits:
    """Upper bounds the loader enforces on untrusted input (defaults are generous: the grasp
    table with five networks is ~100 KB)."""

    max_file_bytes: int = 16 << 20
    max_str_len: int = 1 << 16
    max_bin_len: int = 16 << 20
    max_array_len: int = 1 << 17
    max_map_len: int = 1 << 12
    max_variables: int = 32
    max_states: int = 255
    max_networks: int = 64
    max_blocks: int = 1024
    max_block_rows: int = 1 << 22


DEFAULT_LIMITS = Limits()


def c_strides(cards: list[int] | tuple[int, ...]) -> list[int]:
    """Mixed-radix strides in C order (last position fastest)."""
    out, acc = [0] * len(cards), 1
    for k in range(len(cards) - 1, -1, -1):
        out[k] = acc
        acc *= cards[k]
    return out


class PackedRows:
    """A block's rows kept as the file's own little-endian bytes: memory that follows the file.

    ``rows[i]`` is row ``i`` as a tuple of ints (an int when rows have one value), as the
    tuple of tuples it replaces gave; ``len`` and iteration work alike. The lookups read the
    bytes directly (``unpack_from`` / ``view``, see ``_locate``); a tuple of Python ints
    would cost ~25-45 bytes of RSS per byte of file, these cost the file's bytes."""

    __slots__ = ("data", "code", "width", "size", "n", "unpack_from", "view")

    def __init__(self, data: bytes, code: str, width: int, n: int):
        self.data, self.code, self.width, self.n = data, code, width, n
        st = struct.Struct(f"<{width}{code}")
        self.size, self.unpack_from = st.size, st.unpack_from
        # one value a row: the view indexes straight to an int (native order is little
        # endian on every host this runs on; checked by the loader below)
        self.view = memoryview(data).cast(code) if width == 1 else None

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self[k] for k in range(*i.indices(self.n)))
        if not -self.n <= i < self.n:
            raise IndexError("row index out of range")
        if i < 0:
            i += self.n
        if self.view is not None:
            return self.view[i]
        return self.unpack_from(self.data, i * self.size)

    def __iter__(self):
        if self.view is not None:
            return iter(self.view)
        return struct.iter_unpack(f"<{self.width}{self.code}", self.data)

    def __eq__(self, other) -> bool:
        try:
            return len(other) == self.n and all(a == b for a, b in zip(self, other))
        except TypeError:
            return NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return f"PackedRows({self.n} rows of {self.width} {self.code})"


_LITTLE = struct.pack("=H", 1) == struct.pack("<H", 1)


def decode_rows(block: dict, n_rows: int, row: int, scale: int | None, where: str):
    """The rows of one block's little-endian ``data`` (:class:`PackedRows`, no copy);
    probability rows must sum to ``scale``."""
    code, size, _ = _DTYPES[block["dtype"]]
    data = block["data"]
    n = n_rows * row
    if len(data) != n * size:
        raise CorruptTableError(f"{where}: data has {len(data)} bytes, expected {n * size} "
                                f"({n_rows} rows of {row} {block['dtype']})")
    if not isinstance(data, bytes):
        data = bytes(data)
    if row == 1 and not _LITTLE:      # a big-endian host: a native view would misread
        return tuple(struct.unpack(f"<{n}{code}", data))
    rows = PackedRows(data, code, row, n_rows)
    if scale is not None and row > 1:
        for k, r in enumerate(struct.iter_unpack(f"<{row}{code}", data)):
            if sum(r) != scale:
                raise CorruptTableError(f"{where}: row {k} sums to {sum(r)}, expected the "
                                        f"fixed-point scale {scale}")
    return rows


def encode_rows(values: list[int] | tuple[int, ...], dtype: str) -> bytes:
    """Little-endian bytes of a flat sequence of unsigned integers."""
    code, _, top = _DTYPES[dtype]
    if values and (min(values) < 0 or max(values) > top):
        raise ValueError(f"values out of range for {dtype}")
    return struct.pack(f"<{len(values)}{code}", *values)


def misfit_dtype(n_object_points: int, n_action_points: int) -> str:
    """The dtype of a ``misfit`` block's keys: u32 when every extended key fits, else u64
    (a function of the schema alone, so equal content packs to equal bytes)."""
    return "u32" if n_object_points * n_action_points <= 0xFFFFFFFF else "u64"


def decode_keys(block: dict, where: str):
    """The keys of a sparse block as a sequence of ints without copying the bytes (a typed
    view on a little-endian host), so memory follows the file."""
    code, size, _ = _DTYPES[block["dtype"]]
    data = block["data"]
    if not isinstance(data, bytes):
        data = bytes(data)
    if len(data) % size:
        raise CorruptTableError(f"{where}: data has {len(data)} bytes, not a whole number of "
                                f"{block['dtype']} keys")
    if not _LITTLE:
        return struct.unpack(f"<{len(data) // size}{code}", data)
    return memoryview(data).cast(code)
