"""Generated lookups: extended index → stored row, specialised per block (private).

Why generated code: a block keeps a few axes of the extended space, and the row of a point
is ``Σ stride_k · code_k`` over them (FORMAT.md), with ``code_k = (ext // ext_stride_k) %
ext_card_k``. Written as a generic loop that is ~1 µs per lookup in CPython; written out for
the block's own constants it is a handful of integer operations. Consecutive kept axes fold
into one term — their block strides are their extended strides divided by the last one's —
so the bundled DP block (height, rigidity, texture) costs one ``//`` and one ``%``.

Where the table can afford it, the whole offset is one subscript of a precomputed tuple per
extended index instead (``_coords``), which also bounds the index from above. A packed block's
row size (bytes) is folded into the offsets, so ``unpack_from`` gets its byte offset directly.

The raw lookups check their arguments in as few operations as they can: ``o >= 0`` (and
``a >= 0``), then ``N[net]`` (a tuple of one entry per network: refuses what is not an int
index and ``net >= n``), then a binary tree on ``net`` whose leftmost leaf alone checks
``net >= 0``; an upper bound on ``o`` or ``a`` is compared only in a leaf whose offset is
not a coordinate tuple's subscript. Networks with the same block share one leaf.

Only integers validated by the loader are formatted into the source, and the names the code
reads (the block's rows, coordinate tuples) are bound in its own namespace.

Standard library only.
"""

from __future__ import annotations

import struct
from typing import Callable, Sequence

from graspaff.runtime.table._coords import Coordinates

__all__ = ["Axes", "Scaled", "fetch", "floats", "index_expr", "locator", "offset", "plus",
           "raw_lookup", "row_bytes", "stability_answer"]

#: What a block keeps of one extended index: ``(ext_cards, ext_strides, block_strides)``,
#: the extended cardinalities and C-order strides of its axes and the block's strides on them.
Axes = tuple[Sequence[int], Sequence[int], Sequence[int]]


def index_expr(var: str, ext_cards: Sequence[int], ext_strides: Sequence[int],
               block_strides: Sequence[int], mult: int = 1) -> str:
    """Python expression of the block row contributed by extended index ``var``, times
    ``mult`` ("0" if the block keeps none of these axes). ``ext_strides`` are C-order over
    ``ext_cards``."""
    kept = [k for k, b in enumerate(block_strides) if b]
    runs: list[list[int]] = []
    for k in kept:
        if runs and runs[-1][-1] == k - 1:
            runs[-1].append(k)
        else:
            runs.append([k])
    parts = []
    for run in runs:
        first, last = run[0], run[-1]
        es_last = int(ext_strides[last])
        span = 1
        for k in run:
            span *= int(ext_cards[k])
        code = var if es_last == 1 else f"({var} // {es_last})"
        if first != 0:                     # the slowest axis needs no %: the index is in range
            code = f"({code} % {span})"
        bs = int(block_strides[last]) * int(mult)
        parts.append(code if bs == 1 else f"{code} * {bs}")
    return " + ".join(parts) or "0"


def offset(var: str, axes: Axes, mult: int, n: int, coords: Coordinates | None,
           ns: dict) -> tuple[str, bool]:
    """Source of the row offset (times ``mult``) that extended index ``var`` (``0 <= var``)
    contributes, and whether that source bounds ``var < n`` itself (a coordinate tuple's
    subscript raises ``IndexError`` past it)."""
    expr = index_expr(var, *axes, mult)
    name = coords.name(expr, var, n, ns) if coords is not None else None
    return (f"{name}[{var}]", True) if name else (expr, False)


def _compile(src: str, namespace: dict) -> Callable:
    exec(compile(src, "<graspaff table lookup>", "exec"), namespace)
    return namespace["f"]


class Scaled:
    """Rows read as probabilities: each value divided by the fixed-point ``scale`` (made per
    lookup from the stored integers, never kept: memory stays the file's)."""

    __slots__ = ("rows", "scale", "width")

    def __init__(self, rows, scale: int):
        self.rows, self.scale = rows, int(scale)
        self.width = getattr(rows, "width", None) or (len(rows[0]) if len(rows) else 0)


# Rows up to this width are divided in one tuple display (a comprehension is a call: ~2x slower)
_UNROLL = 16


def floats(row: str, width: int, scale: int, var: str) -> str:
    """Source of the tuple ``row / scale``, value by value (``row`` evaluated once, as ``var``)."""
    if not 0 < width <= _UNROLL:
        return f"tuple([x / {scale} for x in {row}])"
    if row.isidentifier():
        var, first = row, f"{row}[0] / {scale}"
    else:
        first = f"({var} := {row})[0] / {scale}"
    return "(" + ", ".join([first] + [f"{var}[{k}] / {scale}" for k in range(1, width)]) + ",)"


def plus(*terms: str) -> str:
    """``a + b`` of index expressions, leaving out the terms that are ``"0"``."""
    return " + ".join(t for t in terms if t != "0") or "0"


def row_bytes(rows) -> int:
    """What a row index is multiplied by to read ``rows``: the row's size in bytes where the
    rows are unpacked from the file's bytes (the offsets then count bytes), else 1."""
    if isinstance(rows, Scaled):
        return row_bytes(rows.rows)
    return rows.size if getattr(rows, "unpack_from", None) and rows.view is None else 1


def fetch(rows, at: str, ns: dict, tag: str) -> str:
    """Source of the row of ``rows`` at ``at`` (times :func:`row_bytes`), binding what it
    reads in ``ns``.

    Packed rows of several values are unpacked straight from the file's bytes (one
    ``unpack_from`` at byte offset ``at``); one value a row is a subscript of a typed view;
    anything else (tuples, arrays) a subscript."""
    if isinstance(rows, Scaled):
        return floats(fetch(rows.rows, at, ns, tag), rows.width, rows.scale, f"v{tag}")
    unpack = getattr(rows, "unpack_from", None)
    if unpack is not None and rows.view is None:
        ns[f"U{tag}"], ns[f"B{tag}"] = unpack, rows.data
        return f"U{tag}(B{tag}, {at})"
    ns[f"R{tag}"] = rows.view if unpack is not None else rows
    return f"R{tag}[{at}]"


def locator(rows, o_axes: Axes, a_axes: Axes | None) -> Callable:
    """``f(o[, a]) -> rows[row of the point]`` for one block (no range check, no tuples)."""
    ns: dict = {}
    m = row_bytes(rows)
    at = index_expr("o", *o_axes, m)
    if a_axes is None:
        return _compile(f"def f(o):\n    return {fetch(rows, at, ns, '')}\n", ns)
    at = plus(at, index_expr("a", *a_axes, m))
    return _compile(f"def f(o, a):\n    return {fetch(rows, at, ns, '')}\n", ns)


def stability_answer(stab: tuple, support: tuple, make: Callable, scale: int, n_object: int,
                     n_action: int, coords: Coordinates | None = None) -> Callable:
    """``f(o, a) -> make(float row, raw row, support, novel)`` for one network: both block
    rows located in one call (the query API's :meth:`Table.stability`; ``o`` and ``a`` are
    valid indices). ``stab`` is ``(raw rows, o_axes, a_axes)``, ``support`` likewise; the
    floats are made from the raw row per lookup."""
    ns: dict = {"M": make}
    src = []
    for var, (rows, o_axes, a_axes) in (("r", stab), ("s", support)):
        m = row_bytes(rows)
        at = plus(offset("o", o_axes, m, n_object, coords, ns)[0],
                  offset("a", a_axes, m, n_action, coords, ns)[0])
        src.append(f"    {var} = {fetch(rows, at, ns, var)}\n")
    raw = stab[0]
    width = getattr(raw, "width", None) or (len(raw[0]) if len(raw) else 0)
    return _compile("def f(o, a):\n" + "".join(src)
                    + f"    return M({floats('r', width, int(scale), 'r')}, r, s, s == 0)\n", ns)


def _dispatch(leaves: Sequence[tuple[tuple[str, ...], str]], lo: int, hi: int,
              indent: str) -> list[str]:
    """A binary if-tree on ``net`` over networks ``lo..hi-1`` (``net < hi`` is known): a run
    of consecutive equal leaves is one leaf, and the tree is balanced over the runs, so a
    lookup costs log2(runs) comparisons (the shipped table's five networks are four runs:
    two each). Only the leftmost leaf checks ``net >= 0``."""
    starts = [lo] + [k for k in range(lo + 1, hi) if leaves[k] != leaves[k - 1]]
    if len(starts) == 1:
        guards, ret = leaves[lo]
        guards = (("net >= 0",) if lo == 0 else ()) + guards
        if not guards:
            return [f"{indent}return {ret}\n"]
        return [f"{indent}if {' and '.join(guards)}:\n", f"{indent}    return {ret}\n"]
    mid = starts[len(starts) // 2]
    return ([f"{indent}if net < {mid}:\n"] + _dispatch(leaves, lo, mid, indent + "    ")
            + [f"{indent}else:\n"] + _dispatch(leaves, mid, hi, indent + "    "))


def _bound(var: str, at: str, bounded: bool, n: int) -> tuple[str, ...]:
    """The leaf's check of ``var < n`` unless its offset source ``at`` bounds it already. An
    offset that reads nothing of ``var`` ("0": the block keeps none of its axes) would also
    take 1.0 for 1; ``| 0`` refuses what is not an int, as reading it would."""
    if bounded:
        return ()
    return (f"({var} | 0) < {n}",) if at == "0" else (f"{var} < {n}",)


def raw_lookup(per_network: Sequence[tuple[Sequence, Axes, Axes | None]], n_object: int,
               n_action: int | None, error: Callable,
               coords: Coordinates | None = None) -> Callable:
    """One checked lookup over every network: ``f(o, a, net)`` (or ``f(o, net)`` when
    ``n_action`` is None) returns the stored row; any bad argument raises ``error(o, a,
    net)``. The networks are a binary if-tree on constants, so a lookup is one call;
    offsets come from ``coords`` where it has room."""
    # N[net] refuses what is not an int index (1.0, "1": TypeError) and net >= n (IndexError)
    # for the cost of one tuple subscript; the if-tree below alone would answer network 1
    # for net=1.0. A negative net passes N and is refused by the leftmost leaf.
    ns: dict = {"E": error, "N": (True,) * len(per_network), "StructError": struct.error}
    two = n_action is not None
    tags: dict[int, str] = {}              # one name per rows object: equal blocks, equal leaves
    leaves = []
    for rows, o_axes, a_axes in per_network:
        tag = tags.setdefault(id(rows), str(len(tags)))
        m = row_bytes(rows)
        at, bounded = offset("o", o_axes, m, n_object, coords, ns)
        guards = _bound("o", at, bounded, n_object)
        if two:
            a_at, bounded = offset("a", a_axes, m, n_action, coords, ns)
            guards += _bound("a", a_at, bounded, n_action)
            at = plus(at, a_at)
        leaves.append((guards, fetch(rows, at, ns, tag)))
    args = "o, a, net" if two else "o, net"
    cond = "o >= 0 and a >= 0" if two else "o >= 0"
    lines = [f"def f({args}):\n", "    try:\n", f"        if {cond} and N[net]:\n"]
    lines += _dispatch(leaves, 0, len(leaves), "            ")
    lines.append("    except (TypeError, IndexError, StructError):\n        pass\n")
    lines.append("    raise E(o, a, net)\n" if two else "    raise E(o, 0, net)\n")
    return _compile("".join(lines), ns)
