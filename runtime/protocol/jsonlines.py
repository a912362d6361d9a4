"""JSON-lines flavour of the protocol, for scripts: one JSON object per line each way.

The same requests and answers as the binary protocol, by name instead of by code::

    {"q": "stability", "object": "dvd", "grasp": "large-power", "probe": "rotate", "id": 1}
    {"id": 1, "q": "stability", "ok": true, "p": {"stable": 0.01, ...}, "raw": [...], ...}

``q`` is one of stability, pda, pea, best, info, announce, interval, next (an interval
answer carries ``lo``, ``hi``, ``support`` and ``misfit``: the entry's own trials contradict
the interval; status bit 2, so its ``tie`` is always false). ``next`` takes
``"mode"`` (exploit, explore or mix; default exploit) and an ``object`` that may also be a
list of catalog names (the candidates, within 32 consecutive catalog ids: NEXT_SET). ``object`` is a catalog name or
a map feature -> state name (a missing or null feature is unknown); action variables are
top-level keys (or an ``"action"`` map), state names or null (unknown). ``network`` is a
network name, a number **from 1** (1 = the first, as on the command line and in ``graspaff
query --info``; only the binary frame's byte counts from 0), null or absent for the default;
the info answer's ``default_network`` counts from 1 too. ``id`` (any JSON scalar) is echoed.
``schema`` (optional, any request): the schema the client speaks, by name or by a prefix of
its sha256 (8+ hex digits); a request for another schema than the table's is refused
(``schema_mismatch``) — the JSON form of the schema check (PROTOCOL.md).
Refusals are ``{"ok": false, "error": "<code name>", "message": "..."}`` with the binary
protocol's error codes in lower case, plus two of JSON's own: ``bad_encoding`` (the line is
not UTF-8: invalid bytes, NUL bytes as in UTF-16/32, or a byte order mark) and ``bad_json``
(not one strict JSON object: syntax, a duplicate key, NaN/Infinity, a number beyond a
double, a string with a lone surrogate such as ``"\ud800"``). A ``q`` that is not one of the
names (a list, a number, ...) is ``unknown_message``.

Names — ``q``, object and feature names, action variables, states, networks — follow one
rule (:func:`match_name`): the exact name, else the one name equal to it ignoring case;
nothing else (no stripped spaces, no prefixes). Pure: no I/O (the socket server moves the
lines).
"""

from __future__ import annotations

import json
import math
import re

from graspaff.runtime.protocol.answer import Answer
from graspaff.runtime.protocol.identity import describe_schema, table_schema_sha256
from graspaff.runtime.protocol.codec import (
    PROB_MAX, Announce, AnnounceAck, BestActionRequest, BestActionResponse, ErrorCode,
    ErrorResponse, InfoFlag, InfoIdentity, InfoRequest, InfoResponse, Layout, PdaFrame, PdaRequest, PeaRequest,
    PeaResponse, ProtocolError, Request, StabilityRequest, StabilityResponse, Status,
    IntervalRequest, IntervalResponse, NEXT_MODES, NEXT_REASONS, NextRequest, NextResponse,
    NextSetRequest)
from graspaff.runtime.table.bins import states_for_numbers

__all__ = ["MAX_LINE", "answer_object", "answer_to_json", "handle_json_line", "match_name", "request_from_json"]

MAX_LINE = 4096
_QUERIES = {"stability": StabilityRequest, "pda": PdaRequest, "pea": PeaRequest,
            "best": BestActionRequest, "info": InfoRequest, "announce": Announce,
            "interval": IntervalRequest, "next": NextRequest}


def _refuse(message: str, code: ErrorCode = ErrorCode.VALUE_OUT_OF_RANGE) -> ProtocolError:
    return ProtocolError(code, message)


def match_name(names, token) -> int | None:
    """Index of ``token`` in ``names`` under the one case rule of every JSON name: the exact
    name, else the only name equal to it ignoring case (``str.casefold``); None if there is
    none or the case-insensitive match is ambiguous (a schema with ``A`` and ``a``)."""
    if not isinstance(token, str):
        return None
    names = list(names)
    if token in names:
        return names.index(token)
    low = token.casefold()
    hits = [i for i, n in enumerate(names) if n.casefold() == low]
    return hits[0] if len(hits) == 1 else None


def _state(layout_states, var: str, token) -> int | None:
    if token is None:
        return None
    i = match_name(layout_states, token)
    if i is None:
        raise _refuse(f"{var} = {token!r}; allowed: {', '.join(layout_states)} or null (unknown)")
    return i


def _keyed(spec: dict, names, what: str) -> dict:
    """``spec``'s values by the index of the name their key matches (keys that match no
    name are left out); two keys naming one variable ("grasp", "Grasp") are refused."""
    out: dict[int, object] = {}
    seen: dict[int, str] = {}
    for key, value in spec.items():
        i = match_name(names, key)
        if i is None:
            continue
        if i in out:
            raise _refuse(f"{what} {names[i]!r} given twice ({seen[i]!r} and {key!r})")
        out[i], seen[i] = value, key
    return out


def _object(spec, layout: Layout) -> dict:
    if isinstance(spec, str):
        i = match_name([n for n, _ in layout.catalog], spec)
        if i is None:
            raise _refuse(f"unknown object {spec!r}; catalog: "
                          f"{', '.join(n for n, _ in layout.catalog)}", ErrorCode.UNKNOWN_OBJECT)
        return {"object_id": i}
    if isinstance(spec, dict):
        extra = [k for k in spec if match_name(layout.object_names, k) is None]
        if extra:
            raise _refuse(f"unknown object feature {sorted(extra)[0]!r}; features: "
                          f"{', '.join(layout.object_names)}")
        given = _keyed(spec, layout.object_names, "object feature")
        return {"features": tuple(_state(st, n, given.get(i))
                                  for i, (n, st) in enumerate(zip(layout.object_names, layout.object_states)))}
    raise _refuse("'object' must be a catalog name or a map feature -> state")


def _network(obj: dict, networks: tuple[str, ...]) -> int | None:
    """The request's network as the frame's 0-based byte: ``"network"`` is a name, a
    number **from 1** (as on the command line and in ``graspaff query --info``), or null."""
    net = obj.get("network")
    if isinstance(net, str):
        i = match_name(networks, net)
        if i is None:
            raise _refuse(f"unknown network {net!r}; networks: {', '.join(networks)}",
                          ErrorCode.UNKNOWN_NETWORK)
        return i
    if net is None:
        return None
    top = len(networks) if networks else 255
    if not isinstance(net, int) or isinstance(net, bool) or not 1 <= net <= top:
        listed = (f"1..{len(networks)}: " + ", ".join(f"{k + 1} {n}" for k, n in enumerate(networks))
                  if networks else "1..255")
        raise _refuse(f"network = {net!r}; allowed: a name, a number from 1 as on the command "
                      f"line ({listed}), or null for the default", ErrorCode.UNKNOWN_NETWORK)
    return net - 1


def _next_set(obj: dict, layout: Layout, networks: tuple[str, ...], mode: int) -> NextSetRequest:
    names = obj["object"]
    if not names or len(names) > 32:
        raise _refuse(f"'object' lists {len(names)} candidates; allowed 1..32 catalog names")
    ids = []
    for name in names:
        if not isinstance(name, str):
            raise _refuse("a candidate list holds catalog names")
        ids.append(_object(name, layout)["object_id"])
    first = min(ids)
    if max(ids) - first >= 32:
        raise _refuse("the candidates must lie within 32 consecutive catalog ids (one NEXT_SET "
                      "frame); ask in several requests and compare the scores")
    mask = 0
    for i in ids:
        mask |= 1 << (i - first)
    return NextSetRequest(seq=0, network=_network(obj, networks), mode=mode, first=first,
                          mask=mask)


def request_from_json(obj: dict, layout: Layout, networks: tuple[str, ...] = ()) -> Request:
    """Build a request from a parsed JSON object (ProtocolError when it is wrong)."""
    if not isinstance(obj, dict):
        raise _refuse("a request is a JSON object")
    q = obj.get("q")
    k = match_name(_QUERIES, q)   # not a string (a list, a number): unknown_message too
    if k is None:
        raise _refuse(f"'q' = {_short(q)}; allowed: {', '.join(_QUERIES)}", ErrorCode.UNKNOWN_MESSAGE)
    cls = _QUERIES[list(_QUERIES)[k]]
    if cls is InfoRequest:
        return InfoRequest(seq=0)
    if cls is NextRequest:
        mode = obj.get("mode", NEXT_MODES[0])
        if mode not in NEXT_MODES:
            raise _refuse(f"mode = {mode!r}; allowed: {', '.join(NEXT_MODES)}")
        if isinstance(obj.get("object"), list):
            return _next_set(obj, layout, networks, NEXT_MODES.index(mode))
    kw = _object(obj.get("object"), layout)
    if cls is not Announce:
        kw["network"] = _network(obj, networks)
    if cls is NextRequest:
        kw["mode"] = NEXT_MODES.index(obj.get("mode", NEXT_MODES[0]))
    if cls in (StabilityRequest, IntervalRequest, Announce):
        act = obj.get("action", obj)
        if not isinstance(act, dict):
            raise _refuse("'action' must be a map action variable -> state")
        given = _keyed(act, layout.action_names, "action variable")
        kw["action"] = tuple(_state(st, n, given.get(i))
                             for i, (n, st) in enumerate(zip(layout.action_names, layout.action_states)))
        if cls is Announce and None in kw["action"]:
            raise _refuse("an announcement names every action variable: "
                          + ", ".join(layout.action_names))
    return cls(seq=0, **kw)


def answer_to_json(answer: Answer, layout: Layout, table=None) -> dict:
    """JSON-safe dict of an answer (``table``, if given, adds network names and the full
    checksum to an info answer)."""
    q = {v: k for k, v in _QUERIES.items()}.get(type(answer.request), "next")
    first = answer.responses[0]
    out: dict = {"q": q}
    if isinstance(first, ErrorResponse):
        out.update(ok=False, error=first.code.name.lower(),
                   message=f"{first.code.name.lower().replace('_', ' ')}"
                           + (f" (field {first.field}, value {first.value})" if first.field != 255 else ""))
        return out
    out["ok"] = True
    if isinstance(first, (StabilityResponse, IntervalResponse, PeaResponse, BestActionResponse,
                          AnnounceAck, NextResponse)):
        out.update(_flags(first.status & 0x0F), generation=first.status >> 4)
    if isinstance(first, NextResponse):
        out.update(action=layout.action_name(first.action), index=first.action,
                   object=None if first.object_id is None else layout.catalog[first.object_id][0],
                   reason=dict(NEXT_REASONS)[first.reason], mode=NEXT_MODES[first.mode],
                   gain_bits=first.gain_bits, score=first.score)
    if isinstance(first, IntervalResponse):
        # bit 2 is MISFIT on an interval answer, never TIE
        out.update(lo=first.lo / PROB_MAX, hi=first.hi / PROB_MAX, support=first.support,
                   raw=[first.lo, first.hi], tie=False, misfit=first.misfit)
    if isinstance(first, StabilityResponse):
        scale = (1 << layout.prob_bits) - 1
        out["p"] = {s: v / scale for s, v in zip(layout.goal_states, first.probs)}
        out["raw"] = list(first.probs)
    elif isinstance(first, PdaFrame):
        vals = answer.pda_values
        out.update(_flags(first.flags))
        out["pda"] = {layout.action_name(a): v / PROB_MAX for a, v in enumerate(vals)}
        out["raw"] = list(vals)
    elif isinstance(first, (PeaResponse, BestActionResponse)):
        out.update(action=layout.action_name(first.action), index=first.action,
                   p=first.probability / PROB_MAX, raw=first.probability)
    elif isinstance(first, (InfoResponse, InfoIdentity)):
        info, ident = answer.info, answer.identity
        if info is not None:
            # numbered from 1, as every other surface (the frame's byte counts from 0)
            out.update(format_version=info.format_version, n_networks=info.n_networks,
                       default_network=info.default_network + 1, built_at=info.built_at)
        if ident is not None:
            out.update(checksum=ident.table_hex, schema_digest=ident.schema_hex,
                       intervals=bool(ident.flags & InfoFlag.INTERVALS),
                       in_process_only=bool(ident.flags & InfoFlag.IN_PROCESS_ONLY))
        if table is not None:
            out.update(networks=list(table.networks), sha256=bytes(table.checksum).hex(),
                       schema=layout.schema_name, schema_sha256=table_schema_sha256(table, layout))
            if table.measured:   # the cut points a sender bins its numbers with (FORMAT.md)
                out["measured"] = {n: b.to_dict() for n, b in table.measured.items()}
    return out


def _flags(bits: int) -> dict:
    return {"novel": bool(bits & Status.NOVEL), "marginal": bool(bits & Status.MARGINAL),
            "tie": bool(bits & Status.TIE), "default_network": bool(bits & Status.DEFAULT_NETWORK)}


def _schema_mismatch(obj, table, layout: Layout) -> str | None:
    """The refusal if the request names a ``schema`` (a name, or a hex digest prefix of at
    least 8 characters) that is not the served table's; None if it matches or is absent."""
    if not isinstance(obj, dict) or "schema" not in obj or table is None:
        return None
    want = obj["schema"]
    if not isinstance(want, str) or not want:
        raise _refuse("'schema' must be the schema's name or a prefix of its sha256 (8+ hex digits)")
    digest = table_schema_sha256(table, layout)
    w = want.strip().lower()
    is_digest = len(w) >= 8 and all(c in "0123456789abcdef" for c in w)
    if want == layout.schema_name or (is_digest and digest.startswith(w)):
        return None
    asked = describe_schema(None, w) if is_digest else repr(want)
    return (f"schema mismatch: this server's table is for schema "
            f"{describe_schema(layout.schema_name, digest)}, the request is for {asked}")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_SURROGATE = re.compile("[\ud800-\udfff]")   # what is left after json pairs the escapes
_BOM = b"\xef\xbb\xbf"


class _BadEncoding(ValueError):
    """The line is not UTF-8 text (answered ``bad_encoding``)."""


def _text(line: bytes) -> str:
    """The line as text, refusing what RFC 8259 (section 8.1) does not allow on a network:
    anything but UTF-8, and a byte order mark. (``json.loads`` on bytes would guess UTF-16
    or UTF-32 and skip a BOM.) NUL bytes are how UTF-16/32 text looks as UTF-8."""
    if line.startswith(_BOM):
        raise _BadEncoding("the line starts with a byte order mark (EF BB BF); send UTF-8 without one")
    nul = line.find(0)
    if nul >= 0:
        raise _BadEncoding(f"NUL byte at offset {nul}: not UTF-8 (UTF-16 or UTF-32?); send UTF-8")
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _BadEncoding(f"not UTF-8: byte {line[exc.start]:#04x} at offset {exc.start}") from None


def _pairs(pairs: list) -> dict:
    """A JSON object, refusing duplicate keys (``json`` would keep the last) and strings
    that are not valid Unicode (a lone surrogate escape)."""
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {_short(key)}")
        if _SURROGATE.search(key) or (isinstance(value, str) and _SURROGATE.search(value)):
            bad = key if _SURROGATE.search(key) else value
            raise ValueError(f"{_short(key)}: string {ascii(bad)[:60]} is not valid Unicode "
                             "(a lone surrogate)")
        out[key] = value
    return out


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON (RFC 8259 has no NaN or Infinity)")


def _finite_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):  # 1e400 parses as inf
        raise ValueError(f"number {text[:40]} is out of the range of a double")
    return x


def _follow_source(responder):
    """The holder's ``follow_status`` callable (set by ``serve --follow``), or ``None``."""
    return getattr(getattr(responder, "_source", None), "follow_status", None)


def is_followed(responder) -> bool:
    """Whether the responder's table is followed (its INFO then changes without the table)."""
    return _follow_source(responder) is not None


def _follow_status(responder) -> dict | None:
    """A followed table's staleness (``serve --follow``: the holder's ``follow_status``),
    or ``None`` for a table that is not followed."""
    status = _follow_source(responder)
    if status is None:
        return None
    try:
        return status()
    except Exception:  # noqa: BLE001 — advice for INFO: never fail the answer for it
        return None


def _bin_measured(obj: dict, table) -> dict:
    """A request whose object gives a number for a measured feature, with that number binned
    by the table's cut points (a state name, or null = unknown for a value outside the
    declared range): the rest of the codec then reads it as any other object."""
    spec = obj.get("object")
    if not isinstance(spec, dict):
        return obj
    return {**obj, "object": states_for_numbers(spec, table.schema, match_name)}


def answer_object(obj, responder) -> dict:
    """The answer to one parsed request object (what a JSON line holds; the YARP port builds
    the same objects from Bottles), as :func:`answer_to_json` gives it, or a refusal
    ``{"ok": false, "error": ..., "message": ...}``. Never raises."""
    table, layout, _ = responder.current()
    try:
        # the schema first: a request for another schema fails in confusing ways otherwise
        mismatch = _schema_mismatch(obj, table, layout)
        if table is not None and table.measured and isinstance(obj, dict):
            obj = _bin_measured(obj, table)
        req = None if mismatch else request_from_json(
            obj, layout, tuple(table.networks) if table is not None else ())
    except (ProtocolError, ValueError, TypeError, RecursionError) as exc:
        code = exc.code.name.lower() if isinstance(exc, ProtocolError) else "bad_json"
        return {"ok": False, "error": code, "message": str(exc)[:300]}
    if req is None:
        return {"ok": False, "error": "schema_mismatch", "message": mismatch}
    out = answer_to_json(Answer(req, tuple(responder.answer(req))), layout, table)
    if out.get("q") == "info" and out.get("ok"):
        follow = _follow_status(responder)
        if follow is not None:
            out["follow"] = follow
    return out


def handle_json_line(line: bytes, responder) -> bytes:
    """Answer one JSON request line with one JSON answer line (never raises).

    Strict JSON both ways: ``NaN``, ``Infinity`` and numbers beyond a double are refused
    (``bad_json``), so an answer line never contains them either."""
    ident = None
    try:
        obj = json.loads(_text(line), parse_constant=_no_constant, parse_float=_finite_float,
                         object_pairs_hook=_pairs)
        if isinstance(obj, dict):
            ident = obj.get("id")
            if not (ident is None or isinstance(ident, (str, int, float, bool))):
                ident = None
    except (ValueError, TypeError, RecursionError) as exc:  # bad JSON
        code = "bad_encoding" if isinstance(exc, _BadEncoding) else "bad_json"
        out = {"ok": False, "error": code, "message": str(exc)[:300]}
    else:
        out = answer_object(obj, responder)
    if ident is not None:
        out = {"id": ident, **out}
    try:
        text = json.dumps(out, separators=(",", ":"), allow_nan=False)
    except ValueError:  # cannot happen for parsed input; never emit invalid JSON if it does
        text = '{"ok":false,"error":"internal","message":"answer not representable as JSON"}'
    return (text + "\n").encode()
