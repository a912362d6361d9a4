"""What every protocol message shares: :class:`Message` (the sequence number) and the range
checks the message classes run once, when built.

The checks here hold whatever the schema; the layout-dependent ones are the codec's.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Message"]


def _uint(name: str, value: object, bits: int, *, allow_none: bool = False, top: int | None = None):
    hi = (1 << bits) - 1 if top is None else top
    if type(value) is int and 0 <= value <= hi:  # the common case, first
        return
    if value is None and allow_none:
        return
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{name} must be an int, got {value!r}")
    if not 0 <= value <= hi:
        raise ValueError(f"{name} = {value} outside 0..{hi}")


def _codes(name: str, codes: object, *, allow_unknown: bool = True) -> tuple:
    if isinstance(codes, (str, bytes)) or not hasattr(codes, "__iter__"):
        raise TypeError(f"{name} must be a sequence of codes, got {codes!r}")
    out = tuple(codes)
    for k, c in enumerate(out):
        if c is None and allow_unknown:
            continue
        _uint(f"{name}[{k}]", c, 4, top=14)  # 15 is the wire's "unknown"
    return out


@dataclass(frozen=True, kw_only=True)
class Message:
    """Every message carries the request's sequence number (u8)."""

    seq: int

    def __post_init__(self):
        _uint("seq", self.seq, 8)
