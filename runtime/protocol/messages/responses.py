"""The responses (graspaff → controller): one frozen class per response frame.

Probabilities are fixed point (value / 65535, or / 255 for a goal of more than 3 states);
the status byte's low nibble is :class:`~graspaff.runtime.protocol.wire.Status` flags, its
high nibble the table generation. :data:`Response` is the union the codec encodes from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from graspaff.runtime.protocol.messages.base import Message, _uint
from graspaff.runtime.protocol.wire import GAIN_SCALE, NONE_U8, PROB_MAX, ErrorCode, Status

__all__ = ["AnnounceAck", "BestActionResponse", "ErrorResponse", "InfoIdentity", "InfoResponse",
    "IntervalResponse", "NextResponse", "NextSetResponse", "PdaFrame", "PeaResponse", "Response",
    "StabilityResponse"]


@dataclass(frozen=True, kw_only=True)
class _WithStatus(Message):
    status: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("status", self.status, 8)

    @property
    def flags(self) -> Status:
        return Status(self.status & 0x0F)

    @property
    def generation(self) -> int:
        return self.status >> 4


@dataclass(frozen=True, kw_only=True)
class StabilityResponse(_WithStatus):
    """``probs`` in fixed point: P(goal state k) = probs[k] / scale (65535, or 255 when the
    goal has more than 3 states)."""

    probs: tuple[int, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "probs", tuple(self.probs))
        if not self.probs:
            raise ValueError("probs must not be empty")
        for k, p in enumerate(self.probs):
            _uint(f"probs[{k}]", p, 16)


@dataclass(frozen=True, kw_only=True)
class IntervalResponse(_WithStatus):
    """``lo``/``hi``: the credible interval in u16 fixed point (value / 65535); ``support``:
    the trials behind the answer, saturating at 65535. Status bit 2 is ``MISFIT`` here
    (:attr:`misfit`), not TIE: the entry's own trials contradict the interval."""

    lo: int = 0
    hi: int = 0
    support: int = 0

    @property
    def misfit(self) -> bool:
        """The entry is flagged misfit (status bit 2 of INTERVAL_RESP)."""
        return bool(self.status & 0x04)

    def __post_init__(self):
        super().__post_init__()
        for name in ("lo", "hi", "support"):
            _uint(name, getattr(self, name), 16)
        if self.lo > self.hi:
            raise ValueError(f"lo {self.lo} > hi {self.hi}")


@dataclass(frozen=True, kw_only=True)
class PdaFrame(Message):
    """Frame ``index`` of a PDA answer: up to 3 u16 values for actions 3·index.. ."""

    index: int = 0
    flags: int = 0
    values: tuple[int, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        _uint("index", self.index, 4)
        _uint("flags", self.flags, 4)
        object.__setattr__(self, "values", tuple(self.values))
        if not 1 <= len(self.values) <= 3:
            raise ValueError(f"a PDA frame carries 1..3 values, got {len(self.values)}")
        for k, p in enumerate(self.values):
            _uint(f"values[{k}]", p, 16)


@dataclass(frozen=True, kw_only=True)
class _ActionAnswer(_WithStatus):
    action: int = 0
    probability: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("action", self.action, 8, top=253)
        _uint("probability", self.probability, 16)

    @property
    def p(self) -> float:
        return self.probability / PROB_MAX


@dataclass(frozen=True, kw_only=True)
class PeaResponse(_ActionAnswer):
    """PEA's action and P(action | object, goal state) in u16 fixed point."""


@dataclass(frozen=True, kw_only=True)
class BestActionResponse(_ActionAnswer):
    """The best action by PDA and its PDA probability in u16 fixed point."""


@dataclass(frozen=True, kw_only=True)
class NextResponse(_WithStatus):
    """The trial to run: ``action`` index, ``object_id`` (a catalog id; ``None`` = the object
    asked by features), ``reason`` code, the ``mode`` asked, ``gain`` in 1/10000 bits and the
    mode's ``score`` (high 8 bits of its u16 value)."""

    action: int = 0
    object_id: int | None = None
    reason: int = 1
    mode: int = 0
    gain: int = 0
    score: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("action", self.action, 8, top=253)
        _uint("object_id", self.object_id, 8, allow_none=True, top=254)
        _uint("reason", self.reason, 4)
        _uint("mode", self.mode, 4)
        _uint("gain", self.gain, 16)
        _uint("score", self.score, 8)

    @property
    def gain_bits(self) -> float:
        return self.gain / GAIN_SCALE


@dataclass(frozen=True, kw_only=True)
class NextSetResponse(NextResponse):
    """The answer to :class:`NextSetRequest` (laid out as :class:`NextResponse`)."""


@dataclass(frozen=True, kw_only=True)
class InfoResponse(Message):
    """Frame 0 of an INFO answer: the table's format version (saturating at 15), its number
    of networks (saturating at 255), the default network's index and the build time in unix
    seconds. Frame 1 is :class:`InfoIdentity`."""

    index: ClassVar[int] = 0
    format_version: int = 0
    n_networks: int = 0
    default_network: int = 0
    built_at: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("format_version", self.format_version, 4)
        _uint("n_networks", self.n_networks, 8)
        _uint("default_network", self.default_network, 8)
        _uint("built_at", self.built_at, 32)


@dataclass(frozen=True, kw_only=True)
class InfoIdentity(Message):
    """Frame 1 of an INFO answer: which table, for which schema. ``flags`` are
    :class:`~graspaff.runtime.protocol.wire.InfoFlag` bits; ``schema_digest`` is the first 4 bytes of
    the schema's SHA-256 and ``table_digest`` the first 2 of the table payload's, both in
    digest order (so ``schema_hex`` compares with the hex digest's first 8 characters)."""

    index: ClassVar[int] = 1
    flags: int = 0
    schema_digest: bytes = bytes(4)
    table_digest: bytes = bytes(2)

    def __post_init__(self):
        super().__post_init__()
        _uint("flags", self.flags, 4)
        for name, n in (("schema_digest", 4), ("table_digest", 2)):
            v = getattr(self, name)
            if not isinstance(v, (bytes, bytearray)) or len(v) != n:
                raise ValueError(f"{name} must be {n} bytes, got {v!r}")
            object.__setattr__(self, name, bytes(v))

    @property
    def schema_hex(self) -> str:
        return self.schema_digest.hex()

    @property
    def table_hex(self) -> str:
        return self.table_digest.hex()

    @property
    def checksum_hex(self) -> str:
        """The table digest prefix as hex (the name the one-frame INFO used)."""
        return self.table_digest.hex()


@dataclass(frozen=True, kw_only=True)
class AnnounceAck(_WithStatus):
    """The bridge or server received an ANNOUNCE."""


@dataclass(frozen=True, kw_only=True)
class ErrorResponse(Message):
    """A refused request: ``code``, the request's id offset, the offending field's index in the
    request's field list and its value (255 / 0 when not applicable)."""

    code: ErrorCode = ErrorCode.INTERNAL
    request: int = NONE_U8
    field: int = NONE_U8
    value: int = 0

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "code", ErrorCode(self.code))
        _uint("request", self.request, 8)
        _uint("field", self.field, 8)
        _uint("value", self.value, 8)


Response = (StabilityResponse | IntervalResponse | PdaFrame | PeaResponse | BestActionResponse | InfoResponse
            | InfoIdentity | AnnounceAck | ErrorResponse | NextResponse | NextSetResponse)
