"""Coordinate tuples (private): a block's row offset per extended index, precomputed.

The row offset a block reads for extended index ``o`` is ``Σ stride_k · ((o // ext_stride_k)
% card_k)`` over the axes it keeps (``_locate.index_expr``): a ``//``, a ``%`` and a ``*``
per run of kept axes, operations CPython does not specialise. A tuple ``C`` with ``C[o]``
that offset replaces them with one tuple subscript, and bounds ``o`` from above (an
``IndexError`` past the end), so the lookup needs no ``o < n`` check either. Measured on the
shipped table: ~20 % of ``Table.stability_raw`` (``tests/bench/scale/bench_table_memory.py``).
Only expressions with a division get one: where a block keeps every axis of an index its
offset is ``o * stride``, as cheap as the subscript, and the tuple would cost memory for
nothing.

A tuple costs 8 bytes per extended point plus its distinct offsets as ints, so tuples are
made only while their summed cost stays within :data:`COORD_BUDGET` times the file's size,
first come first served (the loader asks for the stability lookups first); past the budget
the lookup keeps the arithmetic. The budget also bounds the work: a tuple longer than the
budget allows is never started, so nothing loops over an extended space the file does not
pay for (the shipped table's 960 object points, not a 16-feature table's 4·10⁹). Lookups
with the same expression share one tuple.

Standard library only.
"""

from __future__ import annotations

__all__ = ["COORD_BUDGET", "Coordinates", "coord_cost"]

#: Bytes of coordinate tuples allowed per byte of file (0: every lookup keeps the arithmetic).
COORD_BUDGET = 0.5

# CPython 3.11+, 64-bit: a tuple is 40 bytes with its GC header plus 8 per item; an int above
# the small-int cache (-5..256, shared by the interpreter) 32 bytes as pymalloc rounds it.
_TUPLE_BYTES, _ITEM_BYTES, _INT_BYTES, _SMALL_INT = 40, 8, 32, 256


def coord_cost(n: int, large_values: int) -> int:
    """Bytes of a tuple of ``n`` offsets of which ``large_values`` distinct ones are above the
    small-int cache (each kept once)."""
    return _TUPLE_BYTES + _ITEM_BYTES * n + _INT_BYTES * large_values


class Coordinates:
    """The coordinate tuples of one table, within a budget of ``budget`` bytes.

    :meth:`name` returns the name under which a lookup's source reads the tuple of an
    offset expression (bound in the lookup's namespace), or ``None`` past the budget.
    """

    def __init__(self, budget: float):
        self.left = float(budget)
        self._made: dict[tuple[str, str, int], tuple[str, tuple] | None] = {}

    def name(self, expr: str, var: str, n: int, ns: dict) -> str | None:
        """Bind the tuple ``(expr for var in range(n))`` in ``ns`` and return its name."""
        key = (expr, var, n)
        if key not in self._made:
            self._made[key] = self._make(expr, var, n)
        made = self._made[key]
        if made is None:
            return None
        ns[made[0]] = made[1]
        return made[0]

    def _make(self, expr: str, var: str, n: int) -> tuple[str, tuple] | None:
        # only where it saves a division: "o * 54" (every axis kept) is as cheap as C[o]
        if ("//" not in expr and "%" not in expr) or coord_cost(n, 0) > self.left:
            return None                                     # (and never start what cannot fit)
        # expr is generated from integers the loader validated (_locate.index_expr)
        values = eval(compile(f"[{expr} for {var} in range({n})]", "<graspaff coords>", "eval"),
                      {"__builtins__": {"range": range}})
        share: dict[int, int] = {}
        keep = share.setdefault
        coords = tuple([keep(x, x) for x in values])      # equal offsets: one int object
        cost = coord_cost(n, sum(1 for x in share if x > _SMALL_INT))
        if cost > self.left:
            return None
        self.left -= cost
        return f"C{len(self._made)}", coords
