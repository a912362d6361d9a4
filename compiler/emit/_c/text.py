"""Spelling things in C for ``export-c``: identifiers, string literals, comments, arrays,
the prefix, and the extended cards and C-order strides both generated files fold in.

Private to :mod:`graspaff.compiler.emit.export_c`. Everything a table names (schema, variables,
states, networks, objects) is user text, so nothing reaches the generated C without going
through one of these: an identifier is sanitised and made unique, a string literal escapes
every byte that is not plain printable ASCII, a comment cannot be closed early. The fixed C
is written with ``gx_`` / ``GX_`` for the prefix; :func:`render` puts the prefix in.
"""

from __future__ import annotations

import re
from typing import Iterable, Sequence

__all__ = ["C_KEYWORDS", "Namer", "c_array", "c_comment", "c_string", "c_strides", "check_prefix",
           "ext_cards", "ident", "render", "schema_sha256"]

# C99 keywords (and the C11 ones, so a prefix stays valid for newer compilers too)
C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef
union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic
_Generic _Noreturn _Static_assert _Thread_local
""".split())

_PREFIX = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
MAX_PREFIX = 24   # + the longest function suffix stays within C99's 31 significant characters


def check_prefix(prefix: str) -> str | None:
    """Why ``prefix`` cannot start the generated names, or None if it can."""
    if not _PREFIX.match(prefix):
        return "not a C identifier (a letter, then letters, digits or _)"
    if prefix in C_KEYWORDS or prefix.lower() in C_KEYWORDS:
        return "a C keyword"
    if len(prefix) > MAX_PREFIX:
        return f"longer than {MAX_PREFIX} characters"
    if prefix.endswith("_"):
        return "ends with _ (the generated names add their own)"
    return None


def ident(text: str) -> str:
    """``text`` as an upper-case identifier fragment: ``long-wide`` -> ``LONG_WIDE``."""
    out = re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").upper()
    if not out:
        out = "X"
    if out[0].isdigit():
        out = "N" + out
    return out


class Namer:
    """Hands out unique identifiers (a clash after sanitising gets ``_2``, ``_3`` ...)."""

    def __init__(self, taken: Iterable[str] = ()):
        self._used = set(taken)

    def __call__(self, name: str) -> str:
        out, k = name, 2
        while out in self._used:
            out, k = f"{name}_{k}", k + 1
        self._used.add(out)
        return out


def c_string(text: str) -> str:
    """A C string literal of the UTF-8 bytes of ``text``: printable ASCII as is, everything
    else (and ``"``, ``\\``, ``?`` against trigraphs) as a 3-digit octal escape, which unlike
    ``\\x`` cannot swallow a following digit."""
    out = []
    for b in text.encode("utf-8"):
        ch = chr(b)
        if 0x20 <= b < 0x7F and ch not in '"\\?':
            out.append(ch)
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def c_comment(text: str) -> str:
    """``text`` safe inside ``/* ... */`` (no early close, no nested open, ASCII only)."""
    clean = text.encode("ascii", "replace").decode("ascii")
    return clean.replace("*/", "* /").replace("/*", "/ *").replace("\n", " ")


def c_array(values: Sequence[int], per_line: int = 16, indent: str = "    ") -> str:
    """The body of an array initialiser: comma-separated decimals, ``per_line`` a line."""
    lines = []
    for i in range(0, len(values), per_line):
        lines.append(indent + ", ".join(str(int(v)) for v in values[i:i + per_line]))
    return ",\n".join(lines)


def ext_cards(cards):
    """Extended cardinalities: one more state per variable, ``card`` = unknown."""
    return [c + 1 for c in cards]


def c_strides(cards):
    """C-order (last fastest) strides of a mixed-radix space of ``cards``."""
    out, acc = [0] * len(cards), 1
    for k in range(len(cards) - 1, -1, -1):
        out[k] = acc
        acc *= cards[k]
    return out


_TOKEN = re.compile(r"\b(?:gx|GX)_")


def render(text: str, prefix: str) -> str:
    """``text`` with the placeholder ``gx_`` / ``GX_`` replaced by ``prefix_`` / ``PREFIX_``
    (one pass, so a prefix that itself contains ``gx`` is not replaced again)."""
    lower, upper = prefix + "_", prefix.upper() + "_"
    return _TOKEN.sub(lambda m: lower if m.group(0) == "gx_" else upper, text)


def schema_sha256(table) -> bytes:
    """The 32-byte SHA-256 of ``table``'s schema: the digest recorded at build time, else
    recomputed from the stored schema (older tables). The header, the source and INFO's
    identity frame all print it."""
    hexd = table.provenance.get("schema_sha256")
    if isinstance(hexd, str) and len(hexd) == 64:
        return bytes.fromhex(hexd)
    return bytes.fromhex(table.schema.to_schema().sha256())   # older tables: recompute
