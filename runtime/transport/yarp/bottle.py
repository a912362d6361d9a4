"""YARP Bottles: the binary form (tcp carrier) and the text form (text carrier, ``yarp rpc``).

Pure: bytes in, values out, and back; no I/O. As YARP's ``BottleImpl``/``Storable`` write
them (YARP 3.5): a bottle is ``int32 tag`` (``BOTTLE_TAG_LIST`` + a sub-code when every item
has the same primitive type), ``int32 count``, then the items, each ``int32 tag`` + payload
(no per-item tag in a specialised list). A nested list is its tag (with its own sub-code),
its count and its items. Little-endian throughout.

Python values: ``int`` (int32, int64 beyond it; int8/int16 read as int), ``float``
(float64; float32 read as float), ``str`` (string), :class:`Vocab` (a vocab32: up to 4
characters, ``[ok]``), ``bool`` (YARP's own: vocab ``'1'`` / 0, written ``true``/``false``),
``bytes`` (blob), ``list`` (a nested bottle). Strings are written without a terminating NUL,
as YARP 3 does; one trailing NUL (older writers) is dropped on reading.

Why limits here: a port answers whoever connects, so a bottle is decoded against
:class:`Limits` (bytes, items, nesting) before anything is built from it, and every
failure is one :class:`BottleError` naming what was wrong and where — never an exception
from ``struct`` or a recursion error.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

__all__ = ["BottleError", "Limits", "Vocab", "decode", "encode", "parse_text", "to_text",
           "vocab_code"]

INT8, INT16, INT32, INT64 = 32, 64, 1, 1 + 16
VOCAB, FLOAT32, FLOAT64, STRING, BLOB = 1 + 8, 128, 2 + 8, 4, 4 + 8
LIST, DICT = 256, 512
_UNIT = INT8 | INT16 | INT32 | INT64 | FLOAT32 | FLOAT64 | VOCAB | STRING | BLOB
_FIXED = {INT8: struct.Struct("<b"), INT16: struct.Struct("<h"), INT32: struct.Struct("<i"),
          INT64: struct.Struct("<q"), VOCAB: struct.Struct("<i"), FLOAT32: struct.Struct("<f"),
          FLOAT64: struct.Struct("<d")}
_I32 = struct.Struct("<i")
_HEAD = struct.Struct("<ii")
TRUE_CODE = ord("1")


class BottleError(ValueError):
    """A bottle that cannot be decoded (or a value that cannot be encoded)."""


@dataclass(frozen=True)
class Limits:
    """What one decoded bottle may hold: ``max_bytes`` of input, ``max_items`` values in
    all (nested lists included), ``max_depth`` levels of nesting."""

    max_bytes: int = 64 * 1024
    max_items: int = 4096
    max_depth: int = 8


class Vocab(str):
    """A YARP vocab (vocab32): a short word travelling as one int32, ``[ok]`` in text."""

    def __new__(cls, text: str):
        if len(text) > 4 or not text.isascii():
            raise BottleError(f"vocab {text!r}: at most 4 ASCII characters")
        return super().__new__(cls, text)

    @property
    def code(self) -> int:
        return vocab_code(self)

    def __repr__(self) -> str:
        return f"Vocab({str(self)!r})"


def vocab_code(text: str) -> int:
    """The int32 of a vocab, as ``yarp::os::createVocab32``: first character lowest."""
    code = 0
    for i, ch in enumerate(text[:4]):
        code |= ord(ch) << (8 * i)
    return code - (1 << 32) if code >= 1 << 31 else code


def _vocab_of(code: int):
    if code == 0:
        return False
    if code == TRUE_CODE:
        return True
    raw = (code & 0xFFFFFFFF).to_bytes(4, "little").split(b"\0", 1)[0]
    try:
        return Vocab(raw.decode("ascii"))
    except (UnicodeDecodeError, BottleError):
        return Vocab("?")


# --- binary ---------------------------------------------------------------------------
def _code_of(value) -> int:
    if isinstance(value, (bool, Vocab)):
        return VOCAB
    if isinstance(value, int):
        return INT32 if -(1 << 31) <= value < (1 << 31) else INT64
    if isinstance(value, float):
        return FLOAT64
    if isinstance(value, str):
        return STRING
    if isinstance(value, (bytes, bytearray)):
        return BLOB
    if isinstance(value, (list, tuple)):
        return LIST
    raise BottleError(f"cannot put {type(value).__name__} {value!r} in a bottle")


def _put(out: bytearray, value, code: int) -> None:
    if code == VOCAB:
        out += _I32.pack(TRUE_CODE if value is True else 0 if value is False else vocab_code(value))
    elif code in (INT32, INT64, FLOAT64):
        if code == INT64 and not -(1 << 63) <= value < (1 << 63):
            raise BottleError(f"integer {value} beyond int64")
        out += _FIXED[code].pack(value)
    elif code == STRING:
        raw = value.encode("utf-8", "surrogateescape")
        out += _I32.pack(len(raw)) + raw
    elif code == BLOB:
        out += _I32.pack(len(value)) + bytes(value)
    else:
        _put_list(out, value, nested=True)


_TAG_INT = struct.Struct("<ii")        # tag + int32 (also a vocab's tag + code)
_TAG_FLOAT = struct.Struct("<id")      # tag + float64
_TAG_LIST = _I32.pack(LIST)


def _put_list(out: bytearray, items, *, nested: bool) -> None:
    # never specialised when writing: every reader accepts per-item tags (sub-code 0).
    # The common types first, by exact type (a reply is encoded per answer: this is the
    # transport's hot path); everything else through _code_of/_put.
    if not nested:
        out += _TAG_LIST
    out += _I32.pack(len(items))
    for v in items:
        t = type(v)
        if t is str:
            raw = v.encode("utf-8", "surrogateescape")
            out += _TAG_INT.pack(STRING, len(raw))
            out += raw
        elif t is list:
            out += _TAG_LIST
            _put_list(out, v, nested=True)
        elif t is float:
            out += _TAG_FLOAT.pack(FLOAT64, v)
        elif t is int and -(1 << 31) <= v < (1 << 31):
            out += _TAG_INT.pack(INT32, v)
        elif t is bool:
            out += _TAG_INT.pack(VOCAB, TRUE_CODE if v else 0)
        else:
            code = _code_of(v)
            out += _I32.pack(code)
            _put(out, v, code)


def encode(items) -> bytes:
    """The binary bottle of ``items`` (a list of values, see the module docstring)."""
    out = bytearray()
    _put_list(out, list(items), nested=False)
    return bytes(out)


class _Reader:
    __slots__ = ("data", "pos", "limits", "items")

    def __init__(self, data: bytes, limits: Limits):
        self.data, self.pos, self.limits, self.items = data, 0, limits, 0

    def take(self, n: int, what: str) -> bytes:
        end = self.pos + n
        if n < 0 or end > len(self.data):
            raise BottleError(f"bottle cut short: {what} at byte {self.pos} needs {n} bytes, "
                              f"{len(self.data) - self.pos} left")
        chunk = self.data[self.pos:end]
        self.pos = end
        return chunk

    def i32(self, what: str) -> int:
        return _I32.unpack(self.take(4, what))[0]

    def value(self, code: int, depth: int):
        self.items += 1
        if self.items > self.limits.max_items:
            raise BottleError(f"bottle holds more than {self.limits.max_items} values")
        fixed = _FIXED.get(code)
        if fixed is not None:
            v = fixed.unpack(self.take(fixed.size, "a number"))[0]
            return _vocab_of(v) if code == VOCAB else v
        if code in (STRING, BLOB):
            n = self.i32("a length")
            raw = self.take(n, "a string" if code == STRING else "a blob")
            if code == BLOB:
                return raw
            if raw.endswith(b"\0"):
                raw = raw[:-1]
            return raw.decode("utf-8", "surrogateescape")
        if code & LIST and not code & DICT and not code & ~(LIST | _UNIT):
            return self.list(code & _UNIT, depth + 1)
        raise BottleError(f"unknown value tag {code} at byte {self.pos - 4}"
                          + (" (dictionaries are not accepted)" if code & DICT else ""))

    def list(self, sub: int, depth: int) -> list:
        if depth > self.limits.max_depth:
            raise BottleError(f"bottle nested deeper than {self.limits.max_depth} levels")
        count = self.i32("a count")
        if count < 0 or count > self.limits.max_items - self.items:
            raise BottleError(f"list of {count} values after {self.items}; at most "
                              f"{self.limits.max_items} values in all")
        if sub and sub not in _FIXED and sub not in (STRING, BLOB):
            raise BottleError(f"unknown list sub-code {sub}")
        out = []
        for _ in range(count):
            out.append(self.value(sub if sub else self.i32("a tag"), depth))
        return out


def decode(data: bytes, limits: Limits = Limits()) -> list:
    """The values of one binary bottle that fills ``data`` exactly (:class:`BottleError`
    if it does not: cut short, trailing bytes, bad tags, past ``limits``)."""
    if len(data) > limits.max_bytes:
        raise BottleError(f"bottle of {len(data)} bytes; at most {limits.max_bytes}")
    r = _Reader(bytes(data), limits)
    tag = r.i32("the bottle tag")
    if not tag & LIST or tag & ~(LIST | _UNIT):
        raise BottleError(f"not a bottle: tag {tag} (a bottle starts with {LIST} + a sub-code)")
    items = r.list(tag & _UNIT, 1)
    if r.pos != len(data):
        raise BottleError(f"{len(data) - r.pos} bytes after the bottle")
    return items


# --- text -----------------------------------------------------------------------------
_INT = re.compile(r"[+-]?(?:0[xX][0-9a-fA-F]{1,8}|[0-9]+)\Z")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z|[+-]?inf\Z|nan\Z")
_BARE = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")


def _atom(token: str, quoted: bool):
    if quoted:
        return token
    if token == "true":
        return True
    if token == "false":
        return False
    if token.startswith("[") and token.endswith("]"):
        return Vocab(token[1:-1][:4])
    if _INT.match(token):
        v = int(token, 0) if "x" in token.lower() else int(token)
        if not -(1 << 63) <= v < (1 << 63):
            raise BottleError(f"integer {token} beyond int64")
        return v
    if _FLOAT.match(token):
        return float(token)
    return token


def parse_text(line: str, limits: Limits = Limits()) -> list:
    """A bottle's text form (``stability dvd large-power rotate (network 1)``): words,
    numbers, ``"quoted strings"`` with backslash escapes, ``(nested lists)``, ``[vocab]``,
    ``true``/``false``. :class:`BottleError` on unbalanced input or past ``limits``."""
    if len(line) > limits.max_bytes:
        raise BottleError(f"line of {len(line)} characters; at most {limits.max_bytes}")
    stack: list[list] = [[]]
    items = 0
    i, n = 0, len(line)
    while i < n:
        ch = line[i]
        if ch in " \t\r\n,":
            i += 1
            continue
        if ch == "(":
            if len(stack) > limits.max_depth:
                raise BottleError(f"bottle nested deeper than {limits.max_depth} levels")
            stack.append([])
            i += 1
            continue
        if ch == ")":
            if len(stack) == 1:
                raise BottleError(f"')' at character {i} closes nothing")
            done = stack.pop()
            stack[-1].append(done)
            i += 1
            continue
        if ch == "{":
            end = line.find("}", i)
            if end < 0:
                raise BottleError("a '{' (blob) is not closed")
            try:
                value = bytes(int(x) for x in line[i + 1:end].split())
            except ValueError:
                raise BottleError("a blob holds byte values 0..255") from None
            i = end + 1
            items += 1
            stack[-1].append(value)
            continue
        if ch == '"':
            buf, i = [], i + 1
            while True:
                if i >= n:
                    raise BottleError("a quoted string is not closed")
                c = line[i]
                if c == "\\" and i + 1 < n:
                    nxt = line[i + 1]
                    buf.append({"n": "\n", "r": "\r", "0": "\0"}.get(nxt, nxt))
                    i += 2
                    continue
                if c == '"':
                    i += 1
                    break
                buf.append(c)
                i += 1
            value = _atom("".join(buf), True)
        else:
            j = i
            while j < n and line[j] not in " \t\r\n,()\"{":
                j += 1
            value = _atom(line[i:j], False)
            i = j
        items += 1
        if items > limits.max_items:
            raise BottleError(f"bottle holds more than {limits.max_items} values")
        stack[-1].append(value)
    if len(stack) != 1:
        raise BottleError("a '(' is not closed")
    return stack[0]


def _quoted(text: str) -> str:
    if _BARE.match(text) and text not in ("true", "false"):
        return text
    body = (text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
            .replace("\r", "\\r").replace("\0", "\\0"))
    return f'"{body}"'


def _number(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = repr(x)
    return text


def to_text(items) -> str:
    """The text form of a bottle, as YARP writes it (``[ok] (p 0.5) "two words"``)."""
    out = []
    for v in items:
        if v is True:
            out.append("true")
        elif v is False:
            out.append("false")
        elif isinstance(v, Vocab):
            out.append(f"[{v}]")
        elif isinstance(v, int):
            out.append(str(v))
        elif isinstance(v, float):
            out.append(_number(v))
        elif isinstance(v, str):
            out.append(_quoted(v))
        elif isinstance(v, (bytes, bytearray)):
            out.append("{" + " ".join(str(b) for b in v) + "}")
        elif isinstance(v, (list, tuple)):
            out.append("(" + to_text(v) + ")")
        else:
            raise BottleError(f"cannot put {type(v).__name__} {v!r} in a bottle")
    return " ".join(out)
