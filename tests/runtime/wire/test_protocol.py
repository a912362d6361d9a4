"""The codec: round trips, every invalid request -> its error code, framing, the layout."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.codec import ErrorCode, Layout, ProtocolError

import proto_oracle as O

L = Layout.default()
OBJ_CARDS, ACT_CARDS = L.object_cards, L.action_cards


# --- strategies ------------------------------------------------------------------------------

def _codes(cards, unknown=True):
    return st.tuples(*[st.one_of(st.none(), st.integers(0, c - 1)) if unknown else st.integers(0, c - 1)
                       for c in cards])


_seq = st.integers(0, 255)
_net = st.one_of(st.none(), st.integers(0, 254))
_objref = st.one_of(st.builds(lambda k: {"object_id": k}, st.integers(0, len(L.catalog) - 1)),
                    st.builds(lambda f: {"features": f}, _codes(OBJ_CARDS)))
requests = st.one_of(
    st.builds(lambda s, n, o, a: P.StabilityRequest(seq=s, network=n, action=a, **o), _seq, _net, _objref, _codes(ACT_CARDS)),
    st.builds(lambda s, n, o: P.PdaRequest(seq=s, network=n, **o), _seq, _net, _objref),
    st.builds(lambda s, n, o: P.PeaRequest(seq=s, network=n, **o), _seq, _net, _objref),
    st.builds(lambda s, n, o: P.BestActionRequest(seq=s, network=n, **o), _seq, _net, _objref),
    st.builds(lambda s: P.InfoRequest(seq=s), _seq),
    st.builds(lambda s, o, a: P.Announce(seq=s, action=a, **o), _seq, _objref, _codes(ACT_CARDS, False)),
)
_u16 = st.integers(0, 0xFFFF)
_pda_frame = st.integers(0, L.pda_frames - 1).flatmap(lambda i: st.builds(
    lambda s, f, v: P.PdaFrame(seq=s, index=i, flags=f, values=v), _seq, st.integers(0, 15),
    st.tuples(*[_u16] * min(3, L.n_actions - 3 * i))))
responses = st.one_of(
    st.builds(lambda s, stt, p: P.StabilityResponse(seq=s, status=stt, probs=p), _seq, st.integers(0, 255),
              st.tuples(*[_u16] * len(L.goal_states))),
    _pda_frame,
    st.builds(lambda s, stt, a, p: P.PeaResponse(seq=s, status=stt, action=a, probability=p), _seq,
              st.integers(0, 255), st.integers(0, L.n_actions - 1), _u16),
    st.builds(lambda s, stt, a, p: P.BestActionResponse(seq=s, status=stt, action=a, probability=p),
              _seq, st.integers(0, 255), st.integers(0, L.n_actions - 1), _u16),
    st.builds(lambda s, v, n, d, b: P.InfoResponse(seq=s, format_version=v, n_networks=n,
                                                   default_network=d, built_at=b), _seq,
              st.integers(0, 15), st.integers(0, 255), st.integers(0, 255), st.integers(0, 2**32 - 1)),
    st.builds(lambda s, f, sd, td: P.InfoIdentity(seq=s, flags=f, schema_digest=sd, table_digest=td),
              _seq, st.integers(0, 15), st.binary(min_size=4, max_size=4), st.binary(min_size=2, max_size=2)),
    st.builds(lambda s, stt: P.AnnounceAck(seq=s, status=stt), _seq, st.integers(0, 255)),
    st.builds(lambda s, c, r, f, v: P.ErrorResponse(seq=s, code=c, request=r, field=f, value=v), _seq,
              st.sampled_from(list(ErrorCode)), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
)


# --- round trips -------------------------------------------------------------------------------

# kind -> (strategy, encoder, decoder, the offsets its frames use)
_ROUND_TRIPS = {"request": (requests, P.encode_request, P.decode_request, range(0x00, 0x06)),
                "response": (responses, P.encode_response, P.decode_response, range(0x10, 0x20))}


@pytest.mark.parametrize("kind", sorted(_ROUND_TRIPS))
@settings(max_examples=600, deadline=None)
@given(data=st.data())
def test_every_valid_message_round_trips(kind, data):
    strategy, encode, decode, offsets = _ROUND_TRIPS[kind]
    msg = data.draw(strategy, label=kind)
    off, payload = encode(msg, L)
    assert len(payload) == 8 and off in offsets
    assert decode(off, payload, L) == msg
    # byte 0 is the seq in every frame: a request's own, echoed by each of its answer frames
    assert P.request_seq(payload) == msg.seq


# --- invalid requests map to their error code --------------------------------------------------

def _check_against_oracle(off, data):
    want = O.expected(off, data, obj_cards=OBJ_CARDS, act_cards=ACT_CARDS,
                      n_catalog=len(L.catalog), n_networks=10**6)  # network is not the codec's job
    try:
        req = P.decode_request(off, data, L)
    except ProtocolError as exc:
        assert want[0] == "error", (off, data.hex(), exc)
        assert (int(exc.code), exc.field_index, exc.value) == want[1:], (off, data.hex(), str(exc))
        assert exc.seq == (data[0] if data else 0)
    else:
        assert want == ("ok",), (off, data.hex(), req)
        # canonical re-encoding keeps every defined bit
        assert P.decode_request(*P.encode_request(req, L), L) == req


@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 0x1F), st.binary(min_size=0, max_size=10))
def test_random_frames_decode_or_refuse_with_the_documented_code(off, data):
    _check_against_oracle(off, data)


@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 5), st.binary(min_size=8, max_size=8))
def test_random_full_frames_of_known_requests(off, data):
    _check_against_oracle(off, data)


@pytest.mark.parametrize("off,data,code,field,value", [
    (0x06, bytes(8), ErrorCode.UNKNOWN_MESSAGE, 255, 6),
    (0x10, bytes(8), ErrorCode.UNKNOWN_MESSAGE, 255, 0x10),   # a response id is not a request
    (0x00, bytes(7), ErrorCode.BAD_LENGTH, 255, 7),
    (0x04, b"", ErrorCode.BAD_LENGTH, 255, 0),
    (0x00, bytes.fromhex("01ffff0400000000"), ErrorCode.VALUE_OUT_OF_RANGE, 3, 4),   # shape = 4
    (0x00, bytes.fromhex("01ffff0101020200"), ErrorCode.VALUE_OUT_OF_RANGE, 9, 2),   # probe = 2
    (0x01, bytes.fromhex("01ff15ffff0f0000"), ErrorCode.UNKNOWN_OBJECT, 2, 21),
    (0x02, bytes.fromhex("01ff00f1ff0f0000"), ErrorCode.VALUE_OUT_OF_RANGE, 3, 1),   # id + feature
    (0x05, bytes.fromhex("0700ffffffff0000"), ErrorCode.VALUE_OUT_OF_RANGE, 7, 0xF),  # announce: grasp unknown
])
def test_hand_picked_refusals(off, data, code, field, value):
    want = O.expected(off, data, obj_cards=OBJ_CARDS, act_cards=ACT_CARDS, n_catalog=len(L.catalog),
                      n_networks=10**6)
    with pytest.raises(ProtocolError) as ei:
        P.decode_request(off, data, L)
    got = (ei.value.code, ei.value.field_index, ei.value.value)
    assert got == (code, field, value) == tuple(want[1:])


def test_unknown_nibbles_decode_to_none_and_catalog_ids_to_the_object():
    req = P.decode_request(0x00, bytes.fromhex("2aff08ffff0f0f00"), L)
    assert req == P.StabilityRequest(seq=0x2A, network=None, object_id=8, action=(0, None))
    assert L.catalog[8][0] == "dvd"
    req = P.decode_request(0x01, bytes.fromhex("0102fff1fff00000"), L)
    assert req.features == (1, None, None, None, 0)  # shape 1, height to texture unknown, color 0
    assert req.network == 2


# --- messages check themselves --------------------------------------------------------------------

@pytest.mark.parametrize("make", [
    lambda: P.InfoRequest(seq=256),
    lambda: P.InfoRequest(seq=-1),
    lambda: P.InfoRequest(seq=True),
    lambda: P.PdaRequest(seq=0),                                   # neither id nor features
    lambda: P.PdaRequest(seq=0, object_id=1, features=(0, 0, 0, 0, 0)),
    lambda: P.PdaRequest(seq=0, network=255, object_id=1),         # 255 is "default" on the wire
    lambda: P.StabilityRequest(seq=0, object_id=1),                # no action
    lambda: P.StabilityRequest(seq=0, object_id=1, action=(15, 0)),
    lambda: P.Announce(seq=0, object_id=1, action=(None, 0)),      # announce: action known
    lambda: P.PdaFrame(seq=0, index=0, values=()),
    lambda: P.StabilityResponse(seq=0, probs=(70000, 0, 0)),
    lambda: P.InfoResponse(seq=0, format_version=16),
    lambda: P.InfoResponse(seq=0, n_networks=256),
    lambda: P.InfoIdentity(seq=0, schema_digest=b"abc"),
    lambda: P.InfoIdentity(seq=0, table_digest=b"abc"),
    lambda: P.InfoIdentity(seq=0, flags=16),
    lambda: P.ErrorResponse(seq=0, code=99),
])
def test_messages_refuse_bad_values_on_construction(make):
    with pytest.raises((ValueError, TypeError)):
        make()


def test_messages_are_frozen_and_keyword_only():
    r = P.InfoRequest(seq=1)
    with pytest.raises(Exception):
        r.seq = 2
    with pytest.raises(TypeError):
        P.InfoRequest(1)


def test_encode_request_checks_the_layout():
    with pytest.raises(ProtocolError) as ei:
        P.encode_request(P.PdaRequest(seq=0, features=(0, 0, 0)), L)        # 3 codes, schema has 5
    assert ei.value.code is ErrorCode.VALUE_OUT_OF_RANGE
    with pytest.raises(ProtocolError):
        P.encode_request(P.PdaRequest(seq=0, features=(4, 0, 0, 0, 0)), L)  # shape has 4 states
    with pytest.raises(ProtocolError) as ei:
        P.encode_request(P.PdaRequest(seq=0, object_id=21), L)
    assert ei.value.code is ErrorCode.UNKNOWN_OBJECT


def _refusal(fn, *args):
    with pytest.raises(ProtocolError) as ei:
        fn(*args)
    e = ei.value
    return e.code, e.seq, e.request, e.field_index, e.value


def test_decode_response_refuses_malformed_frames():
    pda, pea = P.message_specs(L)[0x11], P.message_specs(L)[0x12]
    VOR = ErrorCode.VALUE_OUT_OF_RANGE
    # PDA frame index 3 of 3: the refusal names the frame_index field and its value
    assert _refusal(P.decode_response, 0x11, bytes.fromhex("0130000000000000"), L) == (
        VOR, 1, 0x11, pda.field_index("frame_index"), 3)
    assert _refusal(P.decode_response, 0x12, bytes.fromhex("0200080000000000"), L) == (
        VOR, 2, 0x12, pea.field_index("action"), 8)                    # action 8 of 8
    assert _refusal(P.decode_response, 0x12, bytes.fromhex("0300030000001000"), L)[:3] == (
        VOR, 3, 0x12)                                                  # codes disagree with index
    assert _refusal(P.decode_response, 0x1F, bytes.fromhex("0463000000000000"), L)[:2] == (VOR, 4)
    assert _refusal(P.decode_response, 0x14, bytes.fromhex("0520000000000000"), L) == (
        VOR, 5, 0x14, P.message_specs(L)[0x14].field_index("frame_index"), 2)   # INFO frame 2
    # a request id, or an undefined one, is an unknown message; the ERROR frame's request and
    # value bytes are the offset
    assert _refusal(P.decode_response, 0x00, bytes(8), L)[:3] == (ErrorCode.UNKNOWN_MESSAGE, 0, 0x00)
    assert _refusal(P.decode_request, 0x07, bytes([9] + [0] * 7), L) == (
        ErrorCode.UNKNOWN_MESSAGE, 9, 0x07, 255, 0x07)
    assert _refusal(P.decode_request, P.INTERVAL, bytes([8] + [0] * 7), L)[:3] == (
        ErrorCode.UNKNOWN_MESSAGE, 8, 0x06)                            # reserved, not defined yet


def test_encode_response_refuses_an_action_beyond_the_schema():
    last = L.n_actions - 1
    off, data = P.encode_response(P.PeaResponse(seq=0, action=last, probability=1), L)
    assert P.decode_response(off, data, L).action == last
    with pytest.raises(ValueError, match=f"action {L.n_actions} beyond the {L.n_actions} actions"):
        P.encode_response(P.PeaResponse(seq=0, action=L.n_actions, probability=1), L)


# --- the layout ------------------------------------------------------------------------------------

def test_layout_of_the_grasp_schema():
    assert L.object_names == ("shape", "height", "rigidity", "texture", "color")
    assert L.action_names == ("grasp", "probe")
    assert (L.n_actions, L.pda_frames, L.prob_bits) == (8, 3, 16)
    assert len(L.catalog) == 21
    # mixed radix, last variable fastest: grasp * 2 + probe (the runtime's convention)
    assert [L.action_codes(i) for i in range(8)] == [(g, p) for g in range(4) for p in range(2)]
    assert all(L.action_index(L.action_codes(i)) == i for i in range(8))
    assert L.action_name(3) == "small-power/up-down"


def test_layout_matches_the_runtime_table_conventions():
    from proto_support import synthetic_table
    t = synthetic_table()
    lt = Layout.from_schema(t.schema)
    assert lt == L
    assert all(lt.action_codes(i) == t.action_codes(i) for i in range(t.n_actions))
    assert [n for n, _ in lt.catalog] == list(t.schema.catalog)


def test_layouts_that_do_not_fit_a_frame_are_refused():
    base = dict(schema_name="x", object_names=("a",), object_states=(("p", "q"),),
                action_names=("g",), action_states=(("1", "2"),), goal_name="s", goal_states=("ok", "no"))
    Layout(**base)
    with pytest.raises(ValueError):
        Layout(**{**base, "object_names": tuple("abcdefghij"), "object_states": (("p", "q"),) * 10})
    with pytest.raises(ValueError):
        Layout(**{**base, "object_states": (tuple(str(i) for i in range(16)),)})
    with pytest.raises(ValueError):
        Layout(**{**base, "goal_states": tuple("abcdefg")})


def test_a_goal_with_more_than_three_states_travels_as_u8():
    lay = Layout(schema_name="x", object_names=("a",), object_states=(("p", "q"),), action_names=("g",),
                 action_states=(("1", "2", "3"),), goal_name="s", goal_states=("a", "b", "c", "d", "e"))
    assert lay.prob_bits == 8
    resp = P.StabilityResponse(seq=3, status=0, probs=(1, 2, 3, 4, 245))
    assert P.decode_response(*P.encode_response(resp, lay), lay) == resp
    with pytest.raises(ValueError):
        P.encode_response(P.StabilityResponse(seq=3, probs=(300, 0, 0, 0, 0)), lay)


# --- TCP stream framing ----------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 255), st.binary(max_size=20)), max_size=30),
       st.lists(st.integers(1, 40), min_size=1, max_size=20))
def test_stream_decoder_reassembles_any_chunking(frames, cuts):
    stream = b"".join(P.stream_frame(o, p) for o, p in frames)
    dec, got, pos, k = P.StreamDecoder(), [], 0, 0
    while pos < len(stream):
        step = cuts[k % len(cuts)]
        got += dec.feed(stream[pos:pos + step])
        pos, k = pos + step, k + 1
    assert got == frames and dec.pending() == 0


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_stream_decoder_parses_any_bytes_with_bounded_state(data):
    dec = P.StreamDecoder()
    frames = dec.feed(data)
    assert dec.pending() < 256
    consumed = sum(1 + (len(p) + 1 if o is not None else 0) for o, p in frames)
    assert consumed + dec.pending() == len(data)


# --- the worked examples of PROTOCOL.md are real frames ----------------------------------------

_ACTIONS_FIRST = "### Codes of a schema that declares its actions first"


def test_protocol_md_examples_decode():
    text = (Path(P.__file__).parents[1] / "PROTOCOL.md").read_text()
    text = text.split(_ACTIONS_FIRST)[0]     # the grasp schema's frames (stir's: below)
    frames = re.findall(r"^\s*(0x6[0-9A-F]{2})\s+((?:[0-9A-F]{2} ){7}[0-9A-F]{2})", text, re.M)
    assert len(frames) >= 12
    import dataclasses
    # the shipped table stores intervals and the next-trial choice
    Li = dataclasses.replace(L, intervals=True, next_trial=True)
    seen = set()
    for cid, hexbytes in frames:
        off, data = int(cid, 16) - 0x600, bytes.fromhex(hexbytes)
        seen.add(off)
        if off < 0x10:  # every request example is valid (the refused ones are in tables)
            req = P.decode_request(off, data, Li)
            assert P.encode_request(req, Li) == (off, data)
        else:
            assert P.encode_response(P.decode_response(off, data, Li), Li) == (off, data)
    assert {0, 1, 2, 3, 4, 5, 6, 7, 8, 0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17, 0x18,
            0x1F} <= seen
    info = [P.decode_response(int(c, 16) - 0x600, bytes.fromhex(h), L) for c, h in frames if c == "0x614"]
    assert [type(i) for i in info] == [P.InfoResponse, P.InfoIdentity]
    assert info[1].schema_hex == L.schema_sha256[:8]   # the example names the bundled schema


def test_protocol_md_actions_first_frames_are_the_codecs():
    """PROTOCOL.md's worked frames for a schema that declares its actions before its
    objects: the codec sends the object features first, then the actions."""
    from next_support import stir_schema
    text = (Path(P.__file__).parents[1] / "PROTOCOL.md").read_text().split(_ACTIONS_FIRST)[1]
    frames = re.findall(r"^\s*(0x6[0-9A-F]{2})\s+((?:[0-9A-F]{2} ){7}[0-9A-F]{2})", text, re.M)
    stir = P.Layout.from_schema(stir_schema())
    assert stir.action_names == ("tool", "speed", "hand") and stir.object_names == ("liquid", "volume")
    whisk_fast_right = (1, 1, 1)
    want = [P.StabilityRequest(seq=0x2A, features=(0, 1), action=whisk_fast_right),
            P.StabilityRequest(seq=0x2B, object_id=stir.catalog_id("jug"), action=whisk_fast_right)]
    assert [(int(c, 16) - 0x600, bytes.fromhex(h)) for c, h in frames[:2]] == \
        [P.encode_request(r, stir) for r in want]
    assert stir.action_index(whisk_fast_right) == 7 and stir.action_name(7) == "whisk/fast/right"


def test_protocol_modules_export_sorted_complete_all():
    import importlib
    for name in ("protocol.wire", "protocol.messages", "protocol.codec", "protocol.responder",
                 "protocol.dbc", "transport.client", "protocol.jsonlines", "transport.server",
                 "transport.announce", "transport.can_bridge"):
        mod = importlib.import_module(f"graspaff.runtime.{name}")
        assert mod.__all__ == sorted(mod.__all__), name
        for x in mod.__all__:
            assert hasattr(mod, x), (name, x)
    # the public face re-exports the wire layer and the messages
    from graspaff.runtime.protocol import messages, wire
    assert set(messages.__all__) - {"Message", "ObjectQuery", "Request", "Response"} <= set(P.__all__)
    assert set(wire.__all__) - {"pack", "unpack"} <= set(P.__all__) | {"FRAME_LEN"}
    assert issubclass(ProtocolError, __import__("graspaff.errors").errors.GraspaffError)


def test_layout_allows_255_catalog_objects_and_no_more():
    import dataclasses
    obj = L.catalog[0][1]
    ok = dataclasses.replace(L, catalog=tuple((f"o{k}", obj) for k in range(255)))
    assert P.decode_request(*P.encode_request(P.PdaRequest(seq=0, object_id=254), ok), ok).object_id == 254
    with pytest.raises(ValueError, match="at most 255 catalog objects"):
        dataclasses.replace(L, catalog=tuple((f"o{k}", obj) for k in range(256)))


def test_layout_carries_the_schema_digest_without_changing_equality():
    import dataclasses
    from graspaff.schema import default_schema
    assert L.schema_sha256 == default_schema().sha256()
    assert dataclasses.replace(L, schema_sha256="") == L   # the codec's layout is the same
