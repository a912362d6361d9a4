"""The Bottle codec and the carriers' state machine (pure; no sockets, no YARP needed).

Byte fixtures are written out by hand from YARP 3.5's BottleImpl/Storable (a specialised
list has one tag for all its items, as ``yarp rpc`` sends a line of words)."""

from __future__ import annotations

import struct

import pytest

from graspaff.runtime.transport.yarp import bottle as B
from graspaff.runtime.transport.yarp.carriers import (
    Admin, Close, Data, Hello, PortCommand, Receiver, reply_bytes, tcp_header, yarp_number)

i32 = struct.Struct("<i").pack


def test_a_specialised_string_list_as_yarp_rpc_sends_it():
    data = i32(256 + 4) + i32(2) + i32(3) + b"pda" + i32(5) + b"cube\0"
    assert B.decode(data) == ["pda", "cube"]      # one trailing NUL (older writers) dropped


def test_mixed_values_nested_lists_and_vocabs():
    data = (i32(256) + i32(4) + i32(9) + i32(B.vocab_code("ok")) + i32(1) + i32(-7)
            + i32(10) + struct.pack("<d", 0.25)
            + i32(256 + 1) + i32(2) + i32(3) + i32(4))           # a nested int32 list
    assert B.decode(data) == [B.Vocab("ok"), -7, 0.25, [3, 4]]
    assert B.vocab_code("ok") == ord("o") | ord("k") << 8


def test_encode_decode_and_text_round_trip():
    items = [B.Vocab("ok"), ["p", [["stable", 0.1], ["lost", 0.9]]], True, False, 2**40,
             "two words", "", "a\"b\\c\nd", b"\x00\xff", -3]
    assert B.decode(B.encode(items)) == items
    assert B.parse_text(B.to_text(items)) == items
    assert B.to_text([B.Vocab("ok"), "x", ["y", 1]]) == "[ok] x (y 1)"


@pytest.mark.parametrize("data, what", [
    (i32(256) + i32(1) + i32(1), "cut short"),
    (i32(256) + i32(0) + b"x", "after the bottle"),
    (i32(5) + i32(0), "not a bottle"),
    (i32(256) + i32(10**9), "at most"),
    (i32(256) + i32(1) + i32(512) + i32(0), "dictionaries"),
    (i32(256 + 4) + i32(1) + i32(-5), "cut short"),
])
def test_bad_bottles_are_one_error_each(data, what):
    with pytest.raises(B.BottleError, match=what):
        B.decode(data)


def test_limits_bound_depth_items_and_bytes():
    deep = [[[[[[[[[[1]]]]]]]]]]
    with pytest.raises(B.BottleError, match="nested deeper"):
        B.decode(B.encode(deep))
    with pytest.raises(B.BottleError, match="at most 4096 values in all"):
        B.decode(B.encode(list(range(5000))))
    with pytest.raises(B.BottleError, match="list of 1000 values after 4005; at most 4096"):
        B.decode(B.encode([list(range(1000))] * 5))
    with pytest.raises(B.BottleError, match="bytes; at most"):
        B.decode(B.encode(["x" * 70000]))
    with pytest.raises(B.BottleError, match="nested deeper"):
        B.parse_text("(" * 50 + ")" * 50)
    with pytest.raises(B.BottleError, match="not closed"):
        B.parse_text('stability "dvd')


def test_text_numbers_words_and_unknowns_as_yarp_reads_them():
    assert B.parse_text("stability 8 0 ? (network en) 0x1f 1.5 -2e3 [ok] true") == [
        "stability", 8, 0, "?", ["network", "en"], 31, 1.5, -2000.0, B.Vocab("ok"), True]


def test_the_tcp_carrier_handshake_message_and_reply():
    r = Receiver(local_port=4242)
    buf = bytearray(tcp_header(True) + i32(9) + b"anon_rpc\0")
    hello = r.next_event(buf)
    assert isinstance(hello, Hello) and hello.carrier == "tcp" and hello.sender == "anon_rpc"
    assert hello.ack and hello.reply == yarp_number(4242) and not buf
    body = i32(0) + b"~d\x00\x01" + B.encode(["info"])
    msg = yarp_number(10) + bytes((1, 1)) + b"\xff" * 8 + i32(len(body)) + i32(0) + body
    buf += msg[:20]
    assert r.next_event(buf) is None              # incomplete: nothing taken
    buf += msg[20:]
    data = r.next_event(buf)
    assert isinstance(data, Data) and data.items == ["info"] and data.wants_reply
    assert reply_bytes([B.Vocab("ok")], "tcp", True) == B.encode([B.Vocab("ok")]) + yarp_number(0)
    # the envelope form of the command ("d " in the text), an admin message, a port command
    body = i32(3) + b"~\x00\x00\x01" + b"d \0" + B.encode(["pda", 5])
    buf += yarp_number(10) + bytes((1, 1)) + b"\xff" * 8 + i32(len(body)) + i32(0) + body
    assert r.next_event(buf).items == ["pda", 5]
    for key, cls in ((b"a", Admin), (b"*", PortCommand)):
        body = i32(0) + b"~" + key + b"\x00\x01" + B.encode([B.Vocab("list")])
        buf += yarp_number(10) + bytes((1, 1)) + b"\xff" * 8 + i32(len(body)) + i32(0) + body
        assert isinstance(r.next_event(buf), cls)


def test_the_text_carrier_and_what_is_not_yarp():
    r = Receiver()
    buf = bytearray(b"CONNACK me\r\nd\r\npea 5\r\n?\r\nq\r\n")
    assert r.next_event(buf).reply == b"Welcome me\r\n"
    assert r.next_event(buf).items == ["pea", 5]
    assert isinstance(r.next_event(buf), PortCommand)
    assert isinstance(r.next_event(buf), Close) and r.closed
    for junk in (b"GET / HTTP/1.1\r\n", b"YA" + i32(7777 + 1) + b"RP"):   # udp's specifier
        assert isinstance(Receiver().next_event(bytearray(junk)), Close)
    big = Receiver()
    buf = bytearray(tcp_header() + i32(9) + b"anon_rpc\0" + yarp_number(10) + bytes((1, 1))
                    + b"\xff" * 8 + i32(10 * 2**20) + i32(0))
    big.next_event(buf)
    refusal = big.next_event(buf)
    assert isinstance(refusal, Close) and b"bad_bottle" in refusal.reply


def test_info_of_a_followed_table_is_asked_afresh_each_time_and_a_plain_tables_is_reused():
    """INFO's reply is cached per table, except while the table is followed (serve --follow):
    then it carries the follower's state, which changes while the table does not."""
    from graspaff.runtime.protocol.responder import Responder
    from graspaff.runtime.table.location import table_for_reading
    from graspaff.runtime.table.reload import TableHolder
    from graspaff.runtime.transport.yarp.commands import answer_bottle

    holder = TableHolder(str(table_for_reading(None).path))
    responder = Responder(holder)
    plain = [answer_bottle(["info"], responder) for _ in range(2)]
    assert plain[0] is plain[1]                     # the unfollowed table's reply reused
    restarts = iter(range(1, 10))
    holder.follow_status = lambda: {"state": "running", "restarts": next(restarts)}
    first, second = (answer_bottle(["info"], responder) for _ in range(2))
    assert first is not second
    text = [B.to_text(b) for b in (first, second)]
    assert "restarts" in text[0] and text[0] != text[1]
