"""Fuzz: 100 000 random CAN frames and random TCP/UDP byte streams.

The bridge and the server must never crash or hang, must answer every malformed request in
their range with the error the specification (``proto_oracle``, written from PROTOCOL.md)
names, must ignore everything outside their range, and must keep answering valid requests.
The bulk of the frames go through the bridge's frame handler directly (the same code the
bus loop runs); a real virtual-bus portion and real sockets check the transports.
"""

from __future__ import annotations

import random
import socket
import time

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.transport.can_bridge import BridgeCore
from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.protocol.responder import Responder

import proto_oracle as O
from proto_support import synthetic_table, unique_channel

L = Layout.default()
BASE = 0x600
N_FRAMES = 100_000


@pytest.fixture(scope="module")
def table():
    return synthetic_table(seed=11)


def _oracle(off, data, table):
    return O.expected(off, data, obj_cards=L.object_cards, act_cards=L.action_cards,
                      n_catalog=len(L.catalog), n_networks=len(table.networks))


def _random_frame(rng: random.Random, table) -> tuple[int, bytes, dict]:
    """Random id around the base, random length and bytes; half of them start from a valid
    request and flip a few bits, so every check of the decoder is reached."""
    flags = {}
    r = rng.random()
    if r < 0.02:
        flags["is_extended_id"] = True
    elif r < 0.04:
        flags["is_remote_frame"] = True
    if rng.random() < 0.5:
        off = rng.randrange(0, 6)
        data = bytearray(rng.getrandbits(64).to_bytes(8, "little"))
        data[1] = rng.choice([0xFF, 0, 1, rng.randrange(256)])
        data[2] = rng.choice([0xFF, 0xFF, rng.randrange(21), rng.randrange(256)])
        for i in range(3, 7):       # mostly valid nibbles, sometimes not
            lo, hi = rng.choice([0, 1, 2, 0xF, rng.randrange(16)]), rng.choice([0, 1, 0xF, rng.randrange(16)])
            data[i] = lo | hi << 4
        if data[2] != 0xFF and rng.random() < 0.8:
            data[3], data[4], data[5] = 0xFF, 0xFF, data[5] | 0x0F
        if rng.random() < 0.1:
            data = data[:rng.randrange(0, 9)]
        return BASE + off, bytes(data), flags
    cid = BASE + rng.randrange(-8, 0x28)
    n = rng.choice([8, 8, 8, rng.randrange(0, 9)])
    return cid, bytes(rng.getrandbits(8) for _ in range(n)), flags


def _n_answers(cid, data, flags, table) -> int:
    off = cid - BASE
    if flags or not 0 <= off < 0x10:
        return 0
    return 1 if _oracle(off, data, table)[0] == "error" else _FRAMES.get(off, 1)


_FRAMES = {P.PDA: 3, P.INFO: P.INFO_FRAMES}   # answers of more than one frame


def _check_answer(cid, data, flags, out, table):
    off = cid - BASE
    if flags or not 0 <= off < 0x10:
        assert out == [], (hex(cid), data.hex(), flags)
        return "ignored"
    want = _oracle(off, data, table)
    seq = data[0] if data else 0
    if want[0] == "error":
        assert len(out) == 1 and out[0][0] == BASE + 0x1F, (hex(cid), data.hex(), out)
        err = P.decode_response(0x1F, out[0][1], L)
        assert (err.seq, int(err.code), err.field, err.value) == (seq, *want[1:]), (hex(cid), data.hex())
        return "error"
    n = _FRAMES.get(off, 1)
    assert [c for c, _ in out] == [BASE + 0x10 + off] * n, (hex(cid), data.hex(), out)
    resps = [P.decode_response(c - BASE, d, L) for c, d in out]
    assert all(r.seq == seq for r in resps)
    if off == P.STABILITY:
        req = P.decode_request(off, data, L)
        feats = L.catalog[req.object_id][1] if req.object_id is not None else req.features
        assert resps[0].probs == table.stability(list(feats), list(req.action), network=req.network).raw
    return "valid"


def test_100k_random_frames_through_the_bridge_handler(table):
    core = BridgeCore(Responder(table), BASE)
    rng = random.Random(2009)
    kinds = {"ignored": 0, "error": 0, "valid": 0}
    for _ in range(N_FRAMES):
        cid, data, flags = _random_frame(rng, table)
        out = core.handle_frame(cid, data, **flags)
        kinds[_check_answer(cid, data, flags, out, table)] += 1
    assert sum(kinds.values()) == N_FRAMES
    assert min(kinds.values()) > 5_000, kinds    # every path was exercised many times
    assert core.stats.received == N_FRAMES and core.stats.ignored == kinds["ignored"]


def test_random_frames_on_the_virtual_bus_then_valid_questions(table):
    can = pytest.importorskip("can")
    from graspaff.runtime.transport.can_bridge import BridgeThread, CanClient
    ch = unique_channel()
    server_bus = can.Bus(interface="virtual", channel=ch)
    client_bus = can.Bus(interface="virtual", channel=ch)
    serving = BridgeThread(server_bus, table, poll_interval=0.02).start()
    rng = random.Random(7)
    try:
        sent, expected = 0, []
        for _ in range(3000):
            cid, data, flags = _random_frame(rng, table)
            client_bus.send(can.Message(arbitration_id=cid, data=data, dlc=8 if flags.get("is_remote_frame") else len(data),
                                        is_extended_id=flags.get("is_extended_id", False),
                                        is_remote_frame=flags.get("is_remote_frame", False)))
            sent += 1
            expected.append((cid, data, flags))
        # a sentinel INFO request last; the bridge answers in order, so exactly this many
        # frames arrive before the sentinel's answer
        n_expected = sum(_n_answers(cid, data, flags, table) for cid, data, flags in expected)
        client_bus.send(can.Message(arbitration_id=BASE + 4, data=bytes([0xEE] + [0] * 7), is_extended_id=False))
        got, deadline = [], time.monotonic() + 30
        while len(got) < n_expected + 2 and time.monotonic() < deadline:
            m = client_bus.recv(timeout=1.0)
            if m is not None:
                got.append((m.arbitration_id, bytes(m.data)))
        assert len(got) == n_expected + 2, "the bridge did not answer everything"
        assert [(c, d[0], d[1] >> 4) for c, d in got[-2:]] == [(BASE + 0x14, 0xEE, 0), (BASE + 0x14, 0xEE, 1)]
        got = got[:-2]
        assert client_bus.recv(timeout=0.1) is None  # and nothing more
        # replay the expectation frame by frame against the received stream
        pos = 0
        for cid, data, flags in expected:
            off = cid - BASE
            if flags or not 0 <= off < 0x10:
                continue
            want = _oracle(off, data, table)
            n = 1 if want[0] == "error" else _FRAMES.get(off, 1)
            _check_answer(cid, data, flags, got[pos:pos + n], table)
            pos += n
        assert pos == len(got)
        # still answering valid questions, correctly
        cl = CanClient(client_bus, L, timeout=3.0)
        for name in ("dvd", "cube", "pump"):
            a = cl.ask(P.StabilityRequest(seq=0, object_id=L.catalog_id(name), action=(2, 1)))
            assert a.responses[0].probs == table.stability(name, (2, 1)).raw
    finally:
        assert serving.stop(5)
        server_bus.shutdown()
        client_bus.shutdown()


def _split_stream(data: bytes):
    """PROTOCOL.md's TCP framing, independently: [n][offset][n - 1 bytes]; n = 0 is empty."""
    out, pos = [], 0
    while pos < len(data):
        n = data[pos]
        if n == 0:
            out.append((None, b""))
            pos += 1
            continue
        if pos + 1 + n > len(data):
            break
        out.append((data[pos + 1], data[pos + 2:pos + 1 + n]))
        pos += 1 + n
    return out, len(data) - pos


def test_random_tcp_streams_get_the_documented_answers(table):
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    # every refusal is answered here: no flood muting (tested in test_server_attacks.py)
    srv = ServerThread(SocketServer(table, ServerConfig(tcp_port=0, udp_port=0,
                                                       udp_rate=None))).start()
    rng = random.Random(99)
    total_frames = 0
    try:
        for conn in range(16):
            n = rng.choice([50, 500, 5000, 20000])
            if conn % 2:   # pure noise
                junk = bytearray(rng.getrandbits(8) for _ in range(n))
            else:          # frame-shaped noise: mostly plausible frames, with junk between
                junk = bytearray()
                while len(junk) < n:
                    if rng.random() < 0.8:
                        cid, data, _ = _random_frame(rng, table)
                        junk += bytes((1 + len(data), (cid - BASE) & 0xFF)) + data
                    else:
                        junk += bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 12)))
            if junk[0] in (0x7B, 0xEF):
                junk[0] = 0x7A        # '{' (or a BOM's 0xEF) would select JSON mode (tested below)
            frames, partial = _split_stream(bytes(junk))
            # complete the trailing partial frame with zeros, then a sentinel INFO request
            need = (junk[len(junk) - partial] + 1 - partial) if partial else 0
            tail = bytes(need)
            frames2, rest = _split_stream(bytes(junk) + tail)
            assert rest == 0
            sentinel = P.stream_frame(P.INFO, bytes([0xEE] + [0] * 7))
            sock = socket.create_connection(srv.server.tcp_address, timeout=10)
            try:
                for k in range(0, len(junk), 997):   # odd-sized writes
                    sock.sendall(junk[k:k + 997])
                sock.sendall(tail + sentinel)
                n_expected = sum(1 if off is None or off >= 0x10 else _n_answers(BASE + off, p, {}, table)
                                 for off, p in frames2)
                buf, got = b"", []
                while len(got) < n_expected + 2:
                    chunk = sock.recv(65536)
                    assert chunk, "server closed a fuzzed connection"
                    buf += chunk
                    got, rest = _split_stream(buf)
                assert rest == 0 and len(got) == n_expected + 2
                assert [(o, d[0], d[1] >> 4) for o, d in got[-2:]] == [(0x14, 0xEE, 0), (0x14, 0xEE, 1)]
            finally:
                sock.close()
            got = got[:-2]
            pos = 0
            for off, payload in frames2:
                total_frames += 1
                if off is None:
                    err = P.decode_response(*got[pos], L)
                    assert err.code is P.ErrorCode.BAD_LENGTH and err.request == 255
                    pos += 1
                    continue
                want = _oracle(off, payload, table) if off < 0x10 else ("error", 1, 255, off)
                n_ans = 1 if want[0] == "error" else _FRAMES.get(off, 1)
                out = [(BASE + o, d) for o, d in got[pos:pos + n_ans]]
                _check_answer(BASE + off if off < 0x10 else BASE + 0x0F, payload, {}, out, table) \
                    if off < 0x10 else None
                if off >= 0x10:
                    err = P.decode_response(*got[pos], L)
                    assert (err.code, err.value) == (P.ErrorCode.UNKNOWN_MESSAGE, off)
                pos += n_ans
            assert pos == len(got)
        # JSON-mode garbage: every line answered, connection survives, then a valid line
        sock = socket.create_connection(srv.server.tcp_address, timeout=10)
        try:
            lines = [b"{" + bytes(rng.choice(b'{}[]":,0123abc \\') for _ in range(rng.randrange(80))) + b"\n"
                     for _ in range(300)]
            sock.sendall(b"".join(lines) + b'{"q":"info","id":"end"}\n')
            buf = b""
            while b'"id":"end"' not in buf:
                chunk = sock.recv(65536)
                assert chunk
                buf += chunk
            assert buf.count(b"\n") == 301
        finally:
            sock.close()
        # random UDP datagrams
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.settimeout(5)
        try:
            answered = 0
            for k in range(500):
                d = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 12)))
                u.sendto(d, srv.server.udp_address)
                if k % 20 == 19:  # drain, so the kernel's receive buffer never drops answers
                    u.settimeout(0.05)
                    try:
                        while True:
                            u.recvfrom(4096)
                            answered += 1
                    except (TimeoutError, BlockingIOError):
                        pass
            assert answered >= 500   # every datagram is answered (several frames for a PDA)
            u.settimeout(5)
            u.sendto(bytes([P.INFO, 0xEE] + [0] * 7), srv.server.udp_address)
            while True:
                data, _ = u.recvfrom(4096)
                if data[:2] == bytes([0x14, 0xEE]):
                    break
        finally:
            u.close()
        assert total_frames > 1000
        assert srv._thread.is_alive()
    finally:
        srv.stop()


def test_the_answer_cache_never_changes_an_answer(table):
    """Random frames with few distinct bodies and random seqs: cached == uncached."""
    cached, plain = Responder(table), Responder(table, cache_size=0)
    small = Responder(table, cache_size=7)   # constantly emptied
    rng = random.Random(5)
    bodies = [_random_frame(rng, table) for _ in range(300)]
    for _ in range(20_000):
        cid, data, _ = bodies[rng.randrange(len(bodies))]
        if data:
            data = bytes([rng.randrange(256)]) + data[1:]
        off = (cid - BASE) & 0xFF
        want = plain.handle(off, data)
        assert cached.handle(off, data) == want == small.handle(off, data)
    assert cached.counts["cache_hits"] > 10_000


def test_random_frames_with_no_table_loaded(table):
    """Nothing loaded: framing and field errors first, then NO_TABLE (PROTOCOL.md precedence)."""
    core = BridgeCore(Responder(None), BASE)
    rng = random.Random(31)
    seen = set()
    for _ in range(10_000):
        cid, data, flags = _random_frame(rng, table)
        out = core.handle_frame(cid, data, **flags)
        off = cid - BASE
        if flags or not 0 <= off < 0x10:
            assert out == []
            continue
        want = O.expected(off, data, obj_cards=L.object_cards, act_cards=L.action_cards,
                          n_catalog=len(L.catalog), n_networks=None)
        if want[0] == "ok":   # only a valid ANNOUNCE is answered without a table
            assert off == P.ANNOUNCE and [c for c, _ in out] == [BASE + 0x15]
            continue
        err = P.decode_response(0x1F, out[0][1], L)
        assert (int(err.code), err.field, err.value) == want[1:]
        seen.add(int(err.code))
    assert seen == {1, 2, 3, 5, 6}
