"""The bit fields of a message: :class:`Field`, :class:`MessageSpec`, and packing.

Generic over messages: a spec is a list of little-endian bit fields (``start`` = bit of the
LSB, as in DBC); :func:`pack` and :func:`unpack` convert between 8-byte payloads and field
values, :func:`signal_values` splits flag fields into the DBC's one-signal-per-flag view.
Which messages exist and where their fields sit is :mod:`graspaff.runtime.protocol.wire.table`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from graspaff.runtime.protocol.wire.constants import FRAME_LEN

__all__ = ["Field", "MessageSpec", "pack", "signal_values", "unpack"]


@dataclass(frozen=True)
class Field:
    """One bit field of a payload (little-endian, ``start`` = bit of the LSB, as in DBC)."""

    name: str
    start: int
    bits: int
    kind: str = "uint"            # uint | code | prob | enum | mux
    scale: int = 1                # prob: value / scale
    choices: tuple[tuple[int, str], ...] = ()
    mux: int | None = None        # multiplexed signal: present when the multiplexer == mux
    comment: str = ""
    # (name, first bit within the field, bits): a field of flags that the DBC shows as one
    # signal per flag (the codec packs the field whole)
    parts: tuple[tuple[str, int, int], ...] = ()


@dataclass(frozen=True)
class MessageSpec:
    """One message: id offset, name, who sends it, its fields and its answer."""

    offset: int
    name: str
    sender: str                   # CONTROLLER | GRASPAFF
    fields: tuple[Field, ...]
    comment: str
    response: int | None = None   # offset of the answer (requests only)

    def __post_init__(self):
        # (name, shift, mask) per field: what pack/unpack loop over for every frame
        object.__setattr__(self, "_layout", tuple((f.name, f.start, (1 << f.bits) - 1) for f in self.fields))

    def field_index(self, name: str) -> int:
        for i, f in enumerate(self.fields):
            if f.name == name:
                return i
        raise KeyError(name)


def signal_values(spec: "MessageSpec", values: Mapping[str, int]) -> dict[str, int]:
    """The DBC's signals from the codec's field values: a field with ``parts`` becomes one
    value per part (what cantools decodes from the same frame)."""
    out: dict[str, int] = {}
    by_name = {f.name: f for f in spec.fields}
    for name, v in values.items():
        f = by_name.get(name)
        if f is not None and f.parts:
            out.update({p: (v >> lo) & ((1 << bits) - 1) for p, lo, bits in f.parts})
        else:
            out[name] = v
    return out


def unpack(spec: MessageSpec, data: bytes) -> dict[str, int]:
    """Every field of ``spec`` from an 8-byte payload (multiplexed ones included)."""
    word = int.from_bytes(data, "little")
    return {name: (word >> shift) & mask for name, shift, mask in spec._layout}


def pack(spec: MessageSpec, values: Mapping[str, int]) -> bytes:
    """An 8-byte payload from field values (absent fields and reserved bits are 0)."""
    word = 0
    for name, shift, mask in spec._layout:
        v = values.get(name)
        if v is not None:
            if not 0 <= v <= mask:
                raise ValueError(f"{spec.name}.{name} = {v} does not fit {mask.bit_length()} bits")
            word |= v << shift
    return word.to_bytes(FRAME_LEN, "little")
