"""Measured features in the C export: the table's cut points as ``static const`` arrays and
``gx_bin``, the runtime's binning rule (:mod:`graspaff.runtime.table.bins`) in integer C.

Why integers: the export uses no floating point (a Cortex-M4 has no double-precision unit,
and a soft-float helper is a library call). An IEEE-754 binary64 value's bit pattern maps to
an unsigned key that orders exactly as the doubles do (flip every bit of a negative, set the
sign bit of a positive; −0.0 taken as +0.0), so ``c <= x`` on doubles is ``key(c) <=
key(x)`` on ``uint64_t`` — the same answer as Python's float comparison, bit for bit, with
NaN recognised by its exponent and mantissa. The firmware passes the measurement's bits
(``memcpy(&bits, &x, 8)`` from its own double). Emitted only for a table with measured
features: every other export is unchanged.
"""

from __future__ import annotations

import struct

__all__ = ["measured_arrays", "measured_prototypes", "order_key"]

_SIGN = 1 << 63


def order_key(x: float) -> int:
    """The ordered key of the double ``x`` (what the generated arrays hold)."""
    bits = struct.unpack("<Q", struct.pack("<d", x))[0]
    if bits == _SIGN:          # -0.0 compares equal to +0.0
        bits = 0
    return (~bits) & (2**64 - 1) if bits & _SIGN else bits | _SIGN


BIN_CODE = r"""
/* ---- measured features: a number -> its state code (runtime/table/bins.py) ------------- */

static uint64_t gx_order_key(uint64_t bits)
{
    if (bits == UINT64_C(0x8000000000000000)) {
        bits = 0u;                                   /* -0.0 == +0.0 */
    }
    return (bits & UINT64_C(0x8000000000000000)) ? ~bits : (bits | UINT64_C(0x8000000000000000));
}

int gx_bin(unsigned var, uint64_t bits, uint8_t *code)
{
    const uint64_t *e;
    uint64_t k;
    unsigned lo, hi, mid, n;
    if (var >= GX_N_OBJECT_VARS || code == 0 || gx_bin_n_cuts[var] == 255u) {
        return GX_E_ARGUMENT;
    }
    n = gx_bin_n_cuts[var];
    e = &gx_bin_keys[gx_bin_start[var]];            /* key(lo), key(c_1) .. key(c_n), key(hi) */
    if ((bits & UINT64_C(0x7FF0000000000000)) == UINT64_C(0x7FF0000000000000)
        && (bits & UINT64_C(0x000FFFFFFFFFFFFF)) != 0u) {
        *code = GX_UNKNOWN;                           /* NaN */
        return 0;
    }
    k = gx_order_key(bits);
    if (k < e[0] || k > e[n + 1u]) {
        *code = GX_UNKNOWN;                           /* outside the range, or +-inf */
        return 0;
    }
    lo = 0u;                                          /* bisect_right over the cut points */
    hi = n;
    while (lo < hi) {
        mid = (lo + hi) / 2u;
        if (e[1u + mid] <= k) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    *code = (uint8_t)lo;
    return 0;
}
"""


def measured_prototypes(c) -> str:
    """The header's part: the count and ``gx_bin``'s prototype (``gx_`` = the prefix)."""
    names = [c.table.schema.names[i] for i in c.table.schema.object_vars]
    listed = ", ".join(f"{k} = {n} ({b.unit})" for k, (n, b) in enumerate(
        (n, c.table.measured[n]) for n in names if n in c.table.measured))
    return (f"/* measured object features (position in the object features: name): {listed}.\n"
            "   gx_bin: the IEEE-754 binary64 bits of a measurement of object feature var ->\n"
            "   *code: its state, or GX_UNKNOWN for NaN, +-inf or a value outside the declared\n"
            "   range; a value on a cut point is the state above it. GX_E_ARGUMENT when var is\n"
            "   not measured. Integer only; the same answer as the Python runtime. */\n"
            "int gx_bin(unsigned var, uint64_t bits, uint8_t *code);\n")


def measured_arrays(c) -> str:
    """The source's data: per object feature the ordered keys of lo, the cut points and hi
    (the decimal values in comments), where they start, and how many cuts (255: not measured)."""
    s = c.table.schema
    keys, start, count, notes = [], [], [], []
    for i in s.object_vars:
        b = c.table.measured.get(s.names[i])
        start.append(len(keys))
        if b is None:
            count.append(255)
            continue
        edges = (b.lo, *b.cuts, b.hi)
        notes.append(f"   {s.names[i]} ({b.unit}, {b.origin}): range {b.lo!r}..{b.hi!r}, "
                     f"cuts {', '.join(repr(x) for x in b.cuts) or 'none'}")
        keys += [order_key(x) for x in edges]
        count.append(len(b.cuts))
    body = ",\n    ".join(f"UINT64_C(0x{k:016x})" for k in keys)
    return ("/* the measured features' edges as ordered binary64 keys (gx_order_key):\n"
            + "\n".join(notes) + " */\n"
            f"static const uint64_t gx_bin_keys[{len(keys)}] = {{\n    {body}\n}};\n"
            f"static const uint16_t gx_bin_start[GX_N_OBJECT_VARS] = {{{', '.join(f'{x}u' for x in start)}}};\n"
            f"static const uint8_t gx_bin_n_cuts[GX_N_OBJECT_VARS] = {{{', '.join(f'{x}u' for x in count)}}};\n")
