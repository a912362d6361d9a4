"""The compiled-table file format: the one public module that knows it (see FORMAT.md).

Its vocabulary (constants, :class:`Limits`, strides, the row codec) lives in
:mod:`graspaff.runtime.table.format.layout` and the payload's validation in
:mod:`graspaff.runtime.table.format.payload`; both are private and re-exported here, so the
writer and the loader import the format from this module alone.

The compiler's writer (:mod:`graspaff.compiler.emit.tables`) and the runtime's loader
(:mod:`graspaff.runtime.table.lookup`) both go through :func:`encode_table` and
:func:`decode_table`, so a table the writer emits is by construction one the loader
accepts: the encoder runs the decoder's full validation on its own output.

Layout. A file is one msgpack map, the *container*::

    {"format": "graspaff-table", "version": 1, "sha256": <32 bytes>, "payload": <bytes>}

and ``payload`` is itself msgpack (a map: schema, space, fixed point, provenance, networks,
blocks). The checksum covers the payload bytes exactly as stored, and it is verified before
the payload is parsed, so a flipped bit in the payload is reported as a checksum error, not
as whatever the corrupted msgpack happens to look like. The version is read before the
checksum because a future version may change everything after it.

Untrusted input. A table may arrive over the network or from a half-copied USB stick;
every msgpack length is bounded (:class:`Limits`), and so are the counts that drive the
loader's loops (variables, states, networks, block rows).

Standard library and msgpack only.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from typing import Any

import msgpack

# The format's vocabulary and the payload's validation live in two private modules; this
# one is the public face that the writer and the loader import (FORMAT.md, "Modules").
from graspaff.runtime.table.format.layout import (BLOCK_KINDS, DEFAULT_LIMITS, FORMAT_NAME,
                                             FORMAT_VERSION, NETWORK_BLOCKS, NEXT_MODES,
                                             NEXT_REASONS, NEXT_ROW, NEXT_TIE, OPTIONAL_BLOCKS,
                                             PACK_OPTIONS,
                                             PROB_DTYPE, ROLES, SCALE, SPARSE_DOMAIN, Limits,
                                             c_strides, decode_keys, decode_rows, encode_rows,
                                             misfit_dtype)
from graspaff.runtime.table.format.payload import validate_payload
from graspaff.runtime.errors import (ChecksumError, CorruptTableError, MissingBlockError,
                                     NotATableError, TableLimitError, TableVersionError,
                                     TruncatedTableError)

__all__ = ["BLOCK_KINDS", "DEFAULT_LIMITS", "FORMAT_NAME", "FORMAT_VERSION", "Limits",
    "NETWORK_BLOCKS", "NEXT_MODES", "NEXT_REASONS", "NEXT_ROW", "NEXT_TIE", "OPTIONAL_BLOCKS",
    "PACK_OPTIONS", "PROB_DTYPE", "ROLES", "SCALE", "SPARSE_DOMAIN", "TableContents",
    "c_strides", "canonical", "decode_keys", "decode_rows", "decode_table", "encode_rows",
    "encode_table", "misfit_dtype", "payload_digest", "validate_payload"]


@dataclass(frozen=True, eq=False)
class TableContents:
    """A decoded, validated table: the payload map plus every block's rows as tuples.

    ``rows[b]`` is a tuple of row tuples (probability blocks) or of ints (support).
    """

    version: int
    sha256: bytes
    payload: dict
    rows: tuple[tuple, ...]
    size: int


def canonical(obj: Any, where: str = "payload") -> Any:
    """``obj`` as plain msgpack data with map keys sorted: the same content always packs to
    the same bytes (numpy scalars become Python numbers, tuples become lists)."""
    if obj is None or isinstance(obj, (bool, str, bytes)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError(f"{where}: non-finite float {obj!r} cannot be stored")
        return float(obj)
    if isinstance(obj, (bytearray, memoryview)):
        return bytes(obj)
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise ValueError(f"{where}: map keys must be strings")
        return {k: canonical(obj[k], f"{where}.{k}") for k in sorted(obj)}
    if isinstance(obj, (list, tuple)):
        return [canonical(x, f"{where}[{i}]") for i, x in enumerate(obj)]
    if hasattr(obj, "dtype") and hasattr(obj, "item"):  # numpy scalar, without importing numpy
        return canonical(obj.item(), where)
    raise ValueError(f"{where}: cannot store a {type(obj).__name__}")


def payload_digest(payload: bytes) -> bytes:
    """SHA-256 of the payload bytes (what the container's ``sha256`` holds)."""
    return hashlib.sha256(payload).digest()


def encode_table(payload: dict) -> bytes:
    """The file bytes of a table whose payload map is ``payload``.

    Deterministic: equal payload content gives identical bytes. The result is decoded and
    validated before it is returned, so the writer cannot produce a table the loader refuses.
    """
    body = msgpack.packb(canonical(payload), **PACK_OPTIONS)
    data = msgpack.packb({"format": FORMAT_NAME, "version": FORMAT_VERSION,
                          "sha256": payload_digest(body), "payload": body}, **PACK_OPTIONS)
    decode_table(data)
    return data


# --- decoding --------------------------------------------------------------------------------

_LIMIT = re.compile(r"exceeds max_(\w+)_len")


def _unpack(data: bytes, *, str_len: int, bin_len: int, array_len: int, map_len: int,
            what: str) -> Any:
    # unpackb reads ``data`` in place; an Unpacker would first copy it into its own buffer,
    # and that copy (the file's size, twice: container and payload) stays in the heap's RSS.
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_str_len=str_len,
                              max_bin_len=bin_len, max_array_len=array_len,
                              max_map_len=map_len, max_ext_len=0)
        end = len(data)
    except msgpack.ExtraData as exc:  # a complete object, then more bytes
        obj, end = exc.unpacked, len(data) - len(exc.extra)
    except ValueError as exc:  # FormatError and StackError are ValueErrors too
        if "incomplete input" in str(exc):
            raise TruncatedTableError(f"the {what} ends after {len(data)} bytes, before its last "
                                      f"field is complete (partial copy or interrupted write?)") from None
        m = _LIMIT.search(str(exc))
        if m:
            raise TableLimitError(f"the {what} has a field longer than the loader accepts "
                                  f"({exc})") from None
        raise CorruptTableError(f"the {what} is not valid msgpack ({exc or type(exc).__name__})") from None
    except Exception as exc:  # unhashable keys, bad ext types, ...
        raise CorruptTableError(f"the {what} is not valid msgpack ({type(exc).__name__}: {exc})") from None
    if end != len(data):
        if what == "table" and not isinstance(obj, dict):  # e.g. a text file: say so plainly
            raise NotATableError(f"not a graspaff table (it does not start with a msgpack map; "
                                 f"a {FORMAT_NAME!r} file does): give the file 'graspaff "
                                 f"build' wrote")
        raise CorruptTableError(f"{len(data) - end} unexpected bytes after the end of "
                                f"the {what} (offset {end})")
    return obj


def _check_header(box: Any) -> None:
    """The container's ``format`` and ``version``. A key of the wrong *type* is damage (a
    writer never stores one), not a table of another kind or version, and is reported so."""
    if not isinstance(box, dict):
        raise NotATableError(f"not a graspaff table (format field {type(box).__name__!r}, "
                             f"expected {FORMAT_NAME!r})")
    name = box.get("format")
    if name is not None and not isinstance(name, str):
        raise CorruptTableError(f"container field 'format' is {type(name).__name__} {name!r:.40}, "
                                f"not a string (the file is damaged)")
    if name != FORMAT_NAME:
        raise NotATableError(f"not a graspaff table (format field {name!r}, expected {FORMAT_NAME!r})")
    version = box.get("version")
    if version is None:
        raise MissingBlockError("the container has no 'version' field (the file is damaged)")
    if type(version) is not int:
        raise CorruptTableError(f"container field 'version' is {type(version).__name__} "
                                f"{version!r:.40}, not an integer (the file is damaged)")
    if version != FORMAT_VERSION:
        hint = ("rebuild it with 'graspaff build'" if version < FORMAT_VERSION else
                "it was written by a newer graspaff: upgrade this runtime, or rebuild the table")
        raise TableVersionError(f"table format version {version}; this runtime reads version "
                                f"{FORMAT_VERSION} only ({hint})")


def decode_table(data: bytes, limits: Limits = DEFAULT_LIMITS) -> TableContents:
    """Decode and validate table bytes; raise the :class:`~graspaff.runtime.errors.TableError`
    subclass that says what is wrong. Nothing is returned unless all of it is valid."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"table data must be bytes, not {type(data).__name__}")
    data = bytes(data)
    if not data:
        raise TruncatedTableError("the table is empty (0 bytes)")
    if len(data) > limits.max_file_bytes:
        raise TableLimitError(f"the table is {len(data)} bytes; the loader accepts at most "
                              f"{limits.max_file_bytes}")
    box = _unpack(data, str_len=64, bin_len=limits.max_file_bytes, array_len=16, map_len=16,
                  what="table")
    _check_header(box)
    version = box["version"]
    digest, body = box.get("sha256"), box.get("payload")
    for key, val in (("sha256", digest), ("payload", body)):
        if val is None:
            raise MissingBlockError(f"the container has no {key!r} field")
        if not isinstance(val, bytes):
            raise CorruptTableError(f"container field {key!r} must be binary, got {type(val).__name__}")
    if len(digest) != 32:
        raise CorruptTableError(f"container field 'sha256' has {len(digest)} bytes, expected 32")
    actual = payload_digest(body)
    if actual != digest:
        raise ChecksumError(f"payload checksum mismatch: recorded sha256 {digest.hex()[:16]}…, "
                            f"actual {actual.hex()[:16]}… (the file is damaged)")
    payload = _unpack(body, str_len=limits.max_str_len, bin_len=limits.max_bin_len,
                      array_len=limits.max_array_len, map_len=limits.max_map_len, what="payload")
    rows = validate_payload(payload, limits)
    return TableContents(version=version, sha256=digest, payload=payload, rows=rows,
                         size=len(data))
