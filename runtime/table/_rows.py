"""How a loaded table keeps each block's rows in memory (private): memory that follows the file.

Every block stays the file's own little-endian bytes (:class:`PackedRows`; the generated
lookups unpack one row per call), except the *stability* blocks — the protocol's hot path,
``Table.stability_raw`` — that fit, smallest first, in a budget of :data:`TUPLE_BUDGET` times
the file's size when kept as Python tuples: a lookup there is one subscript instead of an
unpack (~3x a bare ``list[i]`` against ~5x on the shipped table, both with
coordinate tuples: ``_coords``).

Why a budget and not "small tables as tuples": a tuple row of Python ints costs ~25-45 bytes
of RSS per byte of file even with every row and int shared (measured on the shipped table:
3.2 bytes per file byte for its stability blocks alone, 18 for all of them), so tuples for
whole tables cannot keep memory within a few times the file. The budget is charged at the
cost of unshared rows (:func:`tuple_cost`), so the bound holds whatever the sharing.

Standard library only.
"""

from __future__ import annotations

import struct
from typing import Sequence

from graspaff.runtime.table.format.layout import PackedRows

__all__ = ["TUPLE_BUDGET", "as_tuples", "packed_best", "tuple_blocks", "tuple_cost"]

#: Bytes of tuple rows allowed per byte of file (0: every block stays packed).
TUPLE_BUDGET = 0.5

# CPython 3.11+, 64-bit: a tuple is 40 bytes with its GC header plus 8 per item, and an int
# above the small-int cache 32 bytes as pymalloc rounds it; the outer tuple holds 8 per row.
_TUPLE_BYTES, _ITEM_BYTES, _INT_BYTES, _SLOT_BYTES = 40, 8, 32, 8


def tuple_cost(n_rows: int, width: int) -> int:
    """Upper bound of the bytes ``n_rows`` rows of ``width`` ints take as tuples, no sharing."""
    return n_rows * (_SLOT_BYTES + _TUPLE_BYTES + width * (_ITEM_BYTES + _INT_BYTES))


def tuple_blocks(blocks: Sequence[dict], rows: Sequence, file_size: int,
                 budget: float = TUPLE_BUDGET) -> frozenset[int]:
    """Indices of the stability blocks kept as tuples: smallest first (lowest index on a tie)
    while their summed :func:`tuple_cost` stays within ``budget × file_size``."""
    left = budget * file_size
    chosen = []
    for cost, ref in sorted((tuple_cost(len(rows[ref]), getattr(rows[ref], "width", 1)), ref)
                            for ref, b in enumerate(blocks) if b["kind"] == "stability"):
        if cost > left:
            break
        left -= cost
        chosen.append(ref)
    return frozenset(chosen)


def as_tuples(rows) -> tuple:
    """``rows`` as a tuple of row tuples, equal rows and equal values sharing one object."""
    memo: dict = {}
    share = memo.setdefault
    return tuple(share(r, tuple([share(x, x) for x in r])) for r in rows)


def packed_best(rows) -> PackedRows:
    """``(best action, its value)`` of every row (lowest index on ties), packed as pairs of
    u16 when the actions and values fit (values are fixed point, at most 65535), else u32."""
    flat: list[int] = []
    for r in rows:
        flat += _argmax(r)
    code = "H" if len(rows) == 0 or max(flat) <= 0xFFFF else "I"
    return PackedRows(struct.pack(f"<{len(flat)}{code}", *flat), code, 2, len(rows))


def _argmax(row: Sequence[int]) -> tuple[int, int]:
    best = 0
    for i in range(1, len(row)):
        if row[i] > row[best]:
            best = i
    return best, row[best]
