"""The C99 export's private parts (the public face is :mod:`graspaff.compiler.emit.export_c`).

Two halves. What is written per table: :mod:`.header` (the firmware's view: constants, the
schema as enums and name arrays, types, prototypes) and :mod:`.source` (the blocks as
``static const`` arrays, the schema arrays, the row functions, then the fixed C). The fixed
C, written once with ``gx_`` / ``GX_`` standing for the prefix: :mod:`.lookups` (blocks →
values, codes → extended indices), :mod:`.answers` (one typed accessor per block kind, the
misfit flag, best actions), :mod:`.frames` (the protocol's ids and flags, answer-frame
writers, NEXT / NEXT_SET) and :mod:`.handler` (``gx_handle_frame``). User text reaches C only
through :mod:`.text`.

Why the C is built this way: the Python runtime answers from per-point tuples built at load
time; a microcontroller has neither the RAM nor the heap for that. So the C answers straight
from the stored blocks: one row index per lookup (``Σ stride_k · code_k`` over the extended
codes, the strides as the table stores them, 0 for a dropped axis) and one read per value.
The code is generic over block kinds: a network's blocks are a table ``kind -> block`` and
every kind gets the same typed accessor, so a new kind (``interval`` in format 2) needs no
new C. Only the protocol's meaning is spelled out per kind: support 0 is NOVEL, PDA and PEA
rows are argmax'ed (lowest index on ties; TIE when another action is within one unit of the
best, as ``fastpath.tied``), stability rows go on the wire.

No I/O, no heap, no floating point, no recursion: every function is a bounded loop over
constant arrays, so the worst-case stack is fixed at compile time (``docs/embedded.md``).
The fixed fragments are plain strings and import nothing; ``header`` and ``source`` join
them in one order, so the generated C is the same byte for byte whatever module holds them.
"""
