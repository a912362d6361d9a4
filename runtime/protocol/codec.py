"""The graspaff query protocol codec: bytes in, messages out; a message in, bytes out. No I/O.

Why it is built this way (after h11): the CAN bridge, the socket server, the clients and the
TUI's announcement listener all speak one protocol, so it is specified once — the message
table in ``wire/`` (offsets, names, bit fields; the DBC file is rendered from it) and the
message classes in ``messages/`` — and this module only converts between the two. It holds
no state and touches no socket or bus; transports hand it ``(offset, payload)`` pairs.

Server side: :func:`decode_request` (raises :class:`ProtocolError` carrying the ERROR frame's
code) and :func:`encode_response`. Client side: :func:`encode_request` and
:func:`decode_response`. :class:`StreamDecoder` and :func:`stream_frame` add the one-byte
length prefix that carries the same frames over TCP.
"""

from __future__ import annotations

from graspaff.runtime.protocol.messages import (
    Announce, AnnounceAck, BestActionRequest, BestActionResponse, ErrorResponse, InfoIdentity,
    InfoRequest, InfoResponse, IntervalRequest, IntervalResponse, Message, NextRequest,
    NextResponse, NextSetRequest, NextSetResponse, ObjectQuery, PdaFrame,
    PdaRequest, PeaRequest, PeaResponse, Request, Response, StabilityRequest, StabilityResponse)
from graspaff.runtime.protocol.wire import (
    ANNOUNCE, BEST, DEFAULT_BASE_ID, ERROR, FRAME_LEN, GAIN_SCALE, INFO, INFO_FRAMES, INTERVAL, CHOSEN_BY_NEXT,
    MISFIT, NEXT, NEXT_MODES, NEXT_REASONS, NEXT_SET, NEXT_SET_BITS, NONE_U8, PDA,
    PEA, PROB_MAX, RESPONSE_OFFSET, STABILITY, UNKNOWN, ErrorCode, Field, InfoFlag, Layout,
    MessageSpec, ProtocolError, Status, message_specs, pack, signal_values, unpack)

__all__ = ["ANNOUNCE", "Announce", "AnnounceAck", "BEST", "BestActionRequest",
    "BestActionResponse", "CHOSEN_BY_NEXT", "DEFAULT_BASE_ID", "ERROR", "ErrorCode",
    "ErrorResponse", "FRAME_LEN", "Field", "GAIN_SCALE", "INFO", "INFO_FRAMES", "INTERVAL",
    "InfoFlag", "InfoIdentity", "InfoRequest", "InfoResponse", "IntervalRequest",
    "IntervalResponse", "Layout", "MAX_STREAM_PAYLOAD", "MISFIT", "Message", "MessageSpec", "NEXT",
    "NEXT_MODES", "NEXT_REASONS", "NEXT_SET", "NEXT_SET_BITS", "NONE_U8", "NextRequest",
    "NextResponse", "NextSetRequest", "NextSetResponse", "ObjectQuery", "PDA", "PEA",
    "PROB_MAX", "PdaFrame", "PdaRequest", "PeaRequest", "PeaResponse", "ProtocolError",
    "REQUEST_TYPES", "RESPONSE_OFFSET", "RESPONSE_TYPES", "Request", "Response", "STABILITY",
    "StabilityRequest", "StabilityResponse", "Status", "StreamDecoder", "UNKNOWN",
    "decode_request", "decode_response", "encode_request", "encode_response", "message_specs",
    "offset_of", "request_seq", "signal_values", "stream_frame"]

# offset -> message class, both directions (the inverse is looked up by type)
REQUEST_TYPES: dict[int, type] = {STABILITY: StabilityRequest, PDA: PdaRequest, PEA: PeaRequest,
                                  BEST: BestActionRequest, INFO: InfoRequest, ANNOUNCE: Announce,
                                  INTERVAL: IntervalRequest, NEXT: NextRequest,
                                  NEXT_SET: NextSetRequest}
RESPONSE_TYPES: dict[int, type] = {
    STABILITY + RESPONSE_OFFSET: StabilityResponse, PDA + RESPONSE_OFFSET: PdaFrame,
    PEA + RESPONSE_OFFSET: PeaResponse, BEST + RESPONSE_OFFSET: BestActionResponse,
    INFO + RESPONSE_OFFSET: InfoResponse, ANNOUNCE + RESPONSE_OFFSET: AnnounceAck,
    INTERVAL + RESPONSE_OFFSET: IntervalResponse, NEXT + RESPONSE_OFFSET: NextResponse,
    NEXT_SET + RESPONSE_OFFSET: NextSetResponse, ERROR: ErrorResponse}
_OFFSET_OF = {cls: off for off, cls in (REQUEST_TYPES | RESPONSE_TYPES).items()}
_OFFSET_OF[InfoIdentity] = INFO + RESPONSE_OFFSET  # frame 1 of the INFO answer


def offset_of(message: Message) -> int:
    """The id offset a message travels on."""
    return _OFFSET_OF[type(message)]


def request_seq(payload: bytes) -> int:
    """The sequence number an answer to ``payload`` echoes: its first byte, 0 if empty."""
    return payload[0] if payload else 0


def _frame_checks(offset: int, data: bytes, types: dict[int, type], layout: Layout) -> MessageSpec:
    seq = request_seq(data)
    spec = message_specs(layout).get(offset)
    if (offset not in types or spec is None
            or (offset == INTERVAL and types is REQUEST_TYPES and not layout.intervals)
            or (offset in (NEXT, NEXT_SET) and types is REQUEST_TYPES and not layout.next_trial)):
        raise ProtocolError(ErrorCode.UNKNOWN_MESSAGE, f"unknown message id offset 0x{offset:02x}",
                            seq=seq, request=offset & 0xFF, value=offset & 0xFF)
    if len(data) != FRAME_LEN:
        raise ProtocolError(ErrorCode.BAD_LENGTH,
                            f"{spec.name} has {len(data)} payload bytes; exactly {FRAME_LEN} allowed",
                            seq=seq, request=offset, value=min(len(data), 255))
    return spec


def _bad(spec: MessageSpec, name: str, value: int, seq: int, what: str,
         code: ErrorCode = ErrorCode.VALUE_OUT_OF_RANGE) -> ProtocolError:
    return ProtocolError(code, f"{spec.name}.{name} = {value}: {what}", seq=seq,
                         request=spec.offset, field_index=spec.field_index(name), value=value & 0xFF)


def _codes_from(spec, v, names, cards, seq, *, unknown_ok: bool) -> tuple:
    out = []
    for name, card in zip(names, cards):
        c = v[name]
        if c == UNKNOWN and unknown_ok:
            out.append(None)
        elif c >= card:
            allowed = f"0..{card - 1}" + (" or 15 (unknown)" if unknown_ok else "")
            raise _bad(spec, name, c, seq, f"allowed {allowed}")
        else:
            out.append(c)
    return tuple(out)


def _object_from(spec, v, layout: Layout, seq: int) -> dict:
    oid = v["object"]
    if oid != NONE_U8:
        if oid >= len(layout.catalog):
            raise _bad(spec, "object", oid, seq, f"catalog ids are 0..{len(layout.catalog) - 1}, "
                       "255 = by features", ErrorCode.UNKNOWN_OBJECT)
        for name in layout.object_names:
            if v[name] != UNKNOWN:
                raise _bad(spec, name, v[name], seq, "must be 15 when a catalog id is given")
        return {"object_id": oid}
    return {"features": _codes_from(spec, v, layout.object_names, layout.object_cards, seq,
                                    unknown_ok=True)}


def decode_request(offset: int, data: bytes, layout: Layout) -> Request:
    """Decode one request frame. Raises :class:`ProtocolError` with the error code to answer.

    Checks in this order, the first failure wins: the offset is a request (UNKNOWN_MESSAGE),
    the payload is 8 bytes (BAD_LENGTH), then the fields in frame order: a catalog id within
    the catalog (UNKNOWN_OBJECT), codes within their variable (VALUE_OUT_OF_RANGE). The
    network id is the responder's to check (it depends on the table).
    """
    spec = _frame_checks(offset, bytes(data), REQUEST_TYPES, layout)
    v = unpack(spec, data)
    seq = v["seq"]
    if offset == INFO:
        return InfoRequest(seq=seq)
    net = None if v.get("network", NONE_U8) == NONE_U8 else v["network"]
    if offset == NEXT_SET:
        _mode_from(spec, v, seq)
        cands = [v["first"] + k for k in range(32) if v["mask"] >> k & 1]
        if not cands:
            raise _bad(spec, "mask", 0, seq, "at least one candidate bit must be set")
        if cands[-1] >= len(layout.catalog):
            bad = next(c for c in cands if c >= len(layout.catalog))
            raise _bad(spec, "mask", bad, seq, f"candidate catalog id {bad}: the catalog has "
                       f"ids 0..{len(layout.catalog) - 1}", ErrorCode.UNKNOWN_OBJECT)
        return NextSetRequest(seq=seq, network=net, mode=v["mode"], first=v["first"],
                              mask=v["mask"])
    obj = _object_from(spec, v, layout, seq)
    if offset == ANNOUNCE:
        act = _codes_from(spec, v, layout.action_names, layout.action_cards, seq, unknown_ok=False)
        return Announce(seq=seq, action=act, chosen=v["chosen"], **obj)
    if offset in (STABILITY, INTERVAL):
        act = _codes_from(spec, v, layout.action_names, layout.action_cards, seq, unknown_ok=True)
        return REQUEST_TYPES[offset](seq=seq, network=net, action=act, **obj)
    if offset == NEXT:
        return NextRequest(seq=seq, network=net, mode=_mode_from(spec, v, seq), **obj)
    return REQUEST_TYPES[offset](seq=seq, network=net, **obj)


def _mode_from(spec, v, seq: int) -> int:
    if v["mode"] >= len(NEXT_MODES):
        raise _bad(spec, "mode", v["mode"], seq,
                   "allowed " + ", ".join(f"{k} {m}" for k, m in enumerate(NEXT_MODES)))
    return v["mode"]


def _check_codes(what: str, codes, names, cards, seq: int, offset: int, *, unknown_ok=True):
    if len(codes) != len(names):
        raise ProtocolError(ErrorCode.VALUE_OUT_OF_RANGE,
                            f"{what}: {len(codes)} codes given, the schema has {len(names)} "
                            f"({', '.join(names)})", seq=seq, request=offset)
    for name, c, card in zip(names, codes, cards):
        if (c is None and not unknown_ok) or (c is not None and c >= card):
            raise ProtocolError(ErrorCode.VALUE_OUT_OF_RANGE,
                                f"{what} {name} = {c}; allowed 0..{card - 1}", seq=seq,
                                request=offset, value=15 if c is None else c)


def encode_request(req: Request, layout: Layout) -> tuple[int, bytes]:
    """Client side: ``(offset, 8-byte payload)`` of a request; ProtocolError if it does not fit
    ``layout`` (wrong number of codes, a code beyond its variable, a catalog id too large)."""
    offset = _OFFSET_OF[type(req)]
    spec = message_specs(layout)[offset]
    v = {"seq": req.seq}
    if isinstance(req, (ObjectQuery, Announce)):
        if req.object_id is not None:
            if req.object_id >= len(layout.catalog):
                raise ProtocolError(ErrorCode.UNKNOWN_OBJECT, f"catalog id {req.object_id} beyond "
                                    f"the catalog's {len(layout.catalog)} objects", seq=req.seq,
                                    request=offset)
            v["object"] = req.object_id
            v.update({n: UNKNOWN for n in layout.object_names})
        else:
            _check_codes("object feature", req.features, layout.object_names, layout.object_cards,
                         req.seq, offset)
            v["object"] = NONE_U8
            v.update({n: UNKNOWN if c is None else c for n, c in zip(layout.object_names, req.features)})
    if isinstance(req, (ObjectQuery, NextSetRequest)):
        v["network"] = NONE_U8 if req.network is None else req.network
    if isinstance(req, (NextRequest, NextSetRequest)):
        v["mode"] = req.mode
    if isinstance(req, NextSetRequest):
        bad = [c for c in req.candidates if c >= len(layout.catalog)]
        if bad:
            raise ProtocolError(ErrorCode.UNKNOWN_OBJECT, f"candidate catalog id {bad[0]} beyond "
                                f"the catalog's {len(layout.catalog)} objects", seq=req.seq,
                                request=offset)
        v.update(first=req.first, mask=req.mask)
    if isinstance(req, Announce):
        v["chosen"] = req.chosen
    if isinstance(req, (StabilityRequest, Announce)):
        _check_codes("action", req.action, layout.action_names, layout.action_cards, req.seq,
                     offset, unknown_ok=isinstance(req, StabilityRequest))
        v.update({n: UNKNOWN if c is None else c for n, c in zip(layout.action_names, req.action)})
    return offset, pack(spec, v)


def encode_response(resp: Response, layout: Layout) -> tuple[int, bytes]:
    """Server side: ``(offset, 8-byte payload)`` of a response. ValueError if it does not fit
    ``layout`` (a programming error of the responder, never the client's)."""
    offset = _OFFSET_OF[type(resp)]
    spec = message_specs(layout)[offset]
    v: dict[str, int] = {"seq": resp.seq}
    if isinstance(resp, StabilityResponse):
        probs = [f for f in spec.fields if f.kind == "prob"]
        if len(resp.probs) != len(probs):
            raise ValueError(f"{len(resp.probs)} probabilities for a {len(probs)}-state goal")
        v["status"] = resp.status
        v.update({f.name: p for f, p in zip(probs, resp.probs)})
    elif isinstance(resp, IntervalResponse):
        v.update(status=resp.status, lo=resp.lo, hi=resp.hi, support=resp.support)
    elif isinstance(resp, PdaFrame):
        slots = [f for f in spec.fields if f.mux == resp.index]
        if len(slots) != len(resp.values):
            raise ValueError(f"PDA frame {resp.index} carries {len(slots)} values, got {len(resp.values)}")
        v["flags"], v["frame_index"] = resp.flags, resp.index
        v.update({f.name: p for f, p in zip(slots, resp.values)})
    elif isinstance(resp, (PeaResponse, BestActionResponse)):
        if resp.action >= layout.n_actions:
            raise ValueError(f"action {resp.action} beyond the {layout.n_actions} actions")
        v.update(status=resp.status, action=resp.action, probability=resp.probability)
        v.update(zip(layout.action_names, layout.action_codes(resp.action)))
    elif isinstance(resp, InfoResponse):
        v.update(format_version=resp.format_version, frame_index=0, n_networks=resp.n_networks,
                 default_network=resp.default_network, built_at=resp.built_at)
    elif isinstance(resp, InfoIdentity):
        v.update(info_flags=resp.flags, frame_index=1,
                 schema_digest=int.from_bytes(resp.schema_digest, "little"),
                 table_digest=int.from_bytes(resp.table_digest, "little"))
    elif isinstance(resp, AnnounceAck):
        v["status"] = resp.status
    elif isinstance(resp, NextResponse):
        if resp.action >= layout.n_actions:
            raise ValueError(f"action {resp.action} beyond the {layout.n_actions} actions")
        v.update(status=resp.status, action=resp.action, reason=resp.reason, mode=resp.mode,
                 object=NONE_U8 if resp.object_id is None else resp.object_id,
                 gain=resp.gain, score=resp.score)
    elif isinstance(resp, ErrorResponse):
        v.update(code=int(resp.code), request=resp.request, field=resp.field, value=resp.value)
    return offset, pack(spec, v)


def decode_response(offset: int, data: bytes, layout: Layout) -> Response:
    """Client side: decode one response frame; ProtocolError if it is malformed."""
    spec = _frame_checks(offset, bytes(data), RESPONSE_TYPES, layout)
    v = unpack(spec, data)
    seq = v["seq"]
    try:
        if offset == STABILITY + RESPONSE_OFFSET:
            return StabilityResponse(seq=seq, status=v["status"],
                                     probs=tuple(v[f.name] for f in spec.fields if f.kind == "prob"))
        if offset == INTERVAL + RESPONSE_OFFSET:
            return IntervalResponse(seq=seq, status=v["status"], lo=v["lo"], hi=v["hi"],
                                    support=v["support"])
        if offset == PDA + RESPONSE_OFFSET:
            index = v["frame_index"]
            if index >= layout.pda_frames:
                raise _bad(spec, "frame_index", index, seq, f"allowed 0..{layout.pda_frames - 1}")
            return PdaFrame(seq=seq, index=index, flags=v["flags"],
                            values=tuple(v[f.name] for f in spec.fields if f.mux == index))
        if offset in (PEA + RESPONSE_OFFSET, BEST + RESPONSE_OFFSET):
            a = v["action"]
            if a >= layout.n_actions:
                raise _bad(spec, "action", a, seq, f"allowed 0..{layout.n_actions - 1}")
            codes = tuple(v[n] for n in layout.action_names)
            if codes != layout.action_codes(a):
                raise _bad(spec, layout.action_names[0], codes[0], seq, "codes disagree with the index")
            return RESPONSE_TYPES[offset](seq=seq, status=v["status"], action=a,
                                          probability=v["probability"])
        if offset == INFO + RESPONSE_OFFSET:
            index = v["frame_index"]
            if index == 0:
                return InfoResponse(seq=seq, format_version=v["format_version"],
                                    n_networks=v["n_networks"],
                                    default_network=v["default_network"], built_at=v["built_at"])
            if index == 1:
                return InfoIdentity(seq=seq, flags=v["info_flags"],
                                    schema_digest=v["schema_digest"].to_bytes(4, "little"),
                                    table_digest=v["table_digest"].to_bytes(2, "little"))
            raise _bad(spec, "frame_index", index, seq, f"allowed 0..{INFO_FRAMES - 1}")
        if offset == ANNOUNCE + RESPONSE_OFFSET:
            return AnnounceAck(seq=seq, status=v["status"])
        if offset in (NEXT + RESPONSE_OFFSET, NEXT_SET + RESPONSE_OFFSET):
            if v["action"] >= layout.n_actions:
                raise _bad(spec, "action", v["action"], seq, f"allowed 0..{layout.n_actions - 1}")
            if v["reason"] not in dict(NEXT_REASONS):
                raise _bad(spec, "reason", v["reason"], seq, f"known reasons {dict(NEXT_REASONS)}")
            return RESPONSE_TYPES[offset](
                seq=seq, status=v["status"], action=v["action"], reason=v["reason"],
                object_id=None if v["object"] == NONE_U8 else v["object"], mode=v["mode"],
                gain=v["gain"], score=v["score"])
        code = v["code"]
        if code not in ErrorCode._value2member_map_:
            raise _bad(spec, "code", code, seq, f"known codes {[int(c) for c in ErrorCode]}")
        return ErrorResponse(seq=seq, code=ErrorCode(code), request=v["request"],
                             field=v["field"], value=v["value"])
    except ValueError as exc:  # a message invariant the frame broke
        raise ProtocolError(ErrorCode.VALUE_OUT_OF_RANGE, f"{spec.name}: {exc}", seq=seq,
                            request=offset) from None


# --- stream framing (TCP) --------------------------------------------------------------------

MAX_STREAM_PAYLOAD = 255  # a frame is [u8 n][u8 offset][n - 1 payload bytes], n <= 255


def stream_frame(offset: int, payload: bytes) -> bytes:
    """One TCP frame: a length byte n = 1 + len(payload), the id offset, the payload."""
    n = 1 + len(payload)
    if not 0 <= offset <= 0xFF or n > MAX_STREAM_PAYLOAD:
        raise ValueError(f"offset {offset} / payload of {len(payload)} bytes does not fit a frame")
    return bytes((n, offset)) + bytes(payload)


class StreamDecoder:
    """Splits a TCP byte stream into ``(offset, payload)`` frames, one at a time.

    Any byte stream parses: a frame is at most 256 bytes, so at most one partial frame is held
    beyond what the caller chose to buffer. A zero length byte is an empty frame,
    ``(None, b"")``, which the server answers as BAD_LENGTH.
    """

    def __init__(self):
        self._buf = bytearray()
        self._pos = 0

    def push(self, data: bytes) -> None:
        """Append received bytes (nothing is parsed yet)."""
        if self._pos and self._pos >= len(self._buf) // 2:
            del self._buf[:self._pos]  # compact lazily: amortised O(1) per byte
            self._pos = 0
        self._buf += data

    def next(self) -> tuple[int | None, bytes] | None:
        """The next complete frame, or ``None`` if only a partial frame (or nothing) is left."""
        buf, pos = self._buf, self._pos
        if pos >= len(buf):
            return None
        n = buf[pos]
        if n == 0:
            self._pos = pos + 1
            return None, b""
        if pos + 1 + n > len(buf):
            return None
        self._pos = pos + 1 + n
        return buf[pos + 1], bytes(buf[pos + 2:pos + 1 + n])

    def feed(self, data: bytes) -> list[tuple[int | None, bytes]]:
        """Append bytes and return every frame now complete, in order."""
        self.push(data)
        out = []
        while (frame := self.next()) is not None:
            out.append(frame)
        return out

    def pending(self) -> int:
        """Bytes received but not yet returned as frames."""
        return len(self._buf) - self._pos

    def ready(self) -> bool:
        """Whether a complete frame is waiting (:meth:`next` would return one)."""
        buf, pos = self._buf, self._pos
        return pos < len(buf) and (buf[pos] == 0 or pos + 1 + buf[pos] <= len(buf))
