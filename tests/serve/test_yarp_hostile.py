"""Hostile input on the YARP ports (issue 34): garbage, a Bottle cut mid-way, a 10 MB Bottle,
unknown commands, deep nesting, malicious counts, a peer that resets. Each gets an error
Bottle or a closed connection; the port keeps answering its other clients, and the socket
server's TCP frames beside it are unaffected. No YARP installation needed: the clients here
speak the tcp and text carriers themselves (graspaff's own :class:`YarpRpcClient` and raw
sockets). Durations are the benchmark's (tests/bench/serve/bench_yarp.py); each test checks what
happened, with timeouts only as a safety net.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.table.location import table_for_reading
from graspaff.runtime.table.reload import TableHolder
from graspaff.runtime.transport.client import TcpClient
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
from graspaff.runtime.transport.yarp import bottle as B
from graspaff.runtime.transport.yarp.carriers import tcp_header, yarp_number
from graspaff.runtime.transport.yarp.client import YarpRpcClient
from graspaff.runtime.transport.yarp.commands import answer_bottle
from graspaff.runtime.transport.yarp.ports import YarpPort, yarp_config

from proto_support import drain_in_background

I32 = struct.Struct("<i")


@pytest.fixture(scope="module")
def ports():
    """A YARP RPC port and the socket server's TCP frames on one table, on loopback."""
    holder = TableHolder(str(table_for_reading(None).path))
    responder = Responder(holder)
    cfg = yarp_config(ServerConfig(frame_timeout=0.3), "127.0.0.1")
    port = YarpPort("/hostile/rpc", cfg, responder=responder,
                    on_data=lambda items, error, reply: answer_bottle(items, responder, error))
    yarp = ServerThread(port).start()
    tcp = ServerThread(SocketServer(holder, ServerConfig(tcp_port=0))).start()
    yield port, tcp.server
    yarp.stop()
    tcp.stop()


def _fine(port, tcp) -> None:
    """The port and the TCP frames beside it still answer a well-behaved client."""
    with YarpRpcClient(*port.tcp_address, timeout=5) as c:
        assert c.ask(B.parse_text("pea 5"))[0] == B.Vocab("ok")
    with TcpClient(*tcp.tcp_address, P.Layout.default(), check_schema=False) as good:
        a = good.ask(P.StabilityRequest(seq=1, object_id=8, action=(0, 0)))
        assert not isinstance(a.responses[0], P.ErrorResponse)


def _hello(sock) -> None:
    name = b"/attacker\0"
    sock.sendall(tcp_header(True) + I32.pack(len(name)) + name)
    assert sock.recv(8)[:2] == b"YA"


def _message(payload: bytes, key: bytes = b"d") -> bytes:
    body = I32.pack(0) + b"~" + key + b"\x00\x01" + payload
    return yarp_number(10) + bytes((1, 1)) + b"\xff" * 8 + I32.pack(len(body)) + I32.pack(0) + body


def _read_all(sock, timeout: float = 5.0) -> bytes:
    sock.settimeout(timeout)
    out = b""
    try:
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return out
            out += chunk
    except (socket.timeout, ConnectionResetError):
        return out


def test_garbage_bytes_get_yarps_own_notice_and_a_closed_connection(ports):
    port, tcp = ports
    with socket.create_connection(port.tcp_address) as s:
        s.sendall(b"GET / HTTP/1.1\r\n\r\n" + bytes(range(256)))
        out = _read_all(s)
    assert out.startswith(b"* Error. Protocol not found.") and out.endswith(b"Goodbye.\r\n")
    _fine(port, tcp)


def test_a_bottle_cut_midway_is_closed_at_the_deadline_while_others_are_answered(ports):
    port, tcp = ports
    bottle = B.encode(B.parse_text("stability dvd large-power rotate"))
    msg = _message(bottle)
    with socket.create_connection(port.tcp_address) as s:
        _hello(s)
        s.sendall(msg[:len(msg) - 7])              # the last bytes never come
        _fine(port, tcp)                           # answered meanwhile
        assert _read_all(s, timeout=10) == b""     # closed by the frame deadline (0.3 s)
    assert port.stats.deadline_closed >= 1
    _fine(port, tcp)


def test_a_10_mb_bottle_gets_an_error_bottle_and_is_not_read(ports):
    port, tcp = ports
    huge = B.encode(["stability", "x" * (10 * 1024 * 1024)])
    with socket.create_connection(port.tcp_address) as s:
        _hello(s)
        s.sendall(_message(huge)[:200])            # the index says 10 MB; the rest never sent
        out = _read_all(s)
    reply = B.decode(out[:-8] if out.endswith(yarp_number(0)) else out)
    assert reply[0] == B.Vocab("fail") and ["error", "bad_bottle"] in reply
    _fine(port, tcp)


def test_unknown_commands_and_bad_values_get_error_bottles_on_a_live_connection(ports):
    port, tcp = ports
    with YarpRpcClient(*port.tcp_address) as c:
        for items, code in ([["frobnicate"], 1], [[], 1], [[42, "x"], 1],
                            [["stability", "dvd", 7, 0], 3], [["pda", 99], 6],
                            [["stability", "dvd", 0, 0, ["network", 9]], 4]):
            reply = c.ask(items)
            assert reply[0] == B.Vocab("fail") and ["code", code] in reply, (items, reply)
        assert c.ask(["best", "cube"])[0] == B.Vocab("ok")   # the same connection
    _fine(port, tcp)


def test_deep_nesting_and_malicious_counts_are_refused_without_building_them(ports):
    port, tcp = ports
    deep = I32.pack(B.LIST) + I32.pack(1)
    for _ in range(200):
        deep += I32.pack(B.LIST) + I32.pack(1)
    deep += I32.pack(B.INT32) + I32.pack(0)
    huge_count = I32.pack(B.LIST) + I32.pack(2**31 - 1) + I32.pack(B.INT32)
    bad_tag = I32.pack(B.LIST) + I32.pack(1) + I32.pack(0x7777)
    long_string = I32.pack(B.LIST | B.STRING) + I32.pack(1) + I32.pack(2**30) + b"abc"
    with socket.create_connection(port.tcp_address) as s:
        _hello(s)
        for body in (deep, huge_count, bad_tag, long_string):
            s.sendall(_message(body))
            got = b""
            while not got.endswith(yarp_number(0)):
                chunk = s.recv(65536)
                assert chunk, "closed instead of an error bottle"
                got += chunk
            reply = B.decode(got[:-8])
            assert reply[0] == B.Vocab("fail") and ["error", "bad_bottle"] in reply
    with socket.create_connection(port.tcp_address) as s:   # the text carrier's nesting
        s.sendall(b"CONNECT deep\n" + b"d\n" + b"(" * 5000 + b"\n")
        out = _read_all(s, timeout=2).decode()
    assert "bad_bottle" in out and "nested deeper" in out
    _fine(port, tcp)


def test_a_peer_that_resets_mid_message_leaves_the_port_serving(ports):
    port, tcp = ports
    for _ in range(50):
        s = socket.create_connection(port.tcp_address)
        _hello(s)
        s.sendall(_message(B.encode(["pda", "cube"]))[:30])
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()                                  # RST
    _fine(port, tcp)


def test_a_sender_name_of_a_gigabyte_is_refused_at_once(ports):
    port, tcp = ports
    with socket.create_connection(port.tcp_address) as s:
        s.sendall(tcp_header(True) + I32.pack(10**9) + b"/x")
        assert _read_all(s) == b""
    _fine(port, tcp)


def test_pipelined_questions_from_two_clients_are_answered_in_order(ports):
    """A client that pipelines 2 000 questions does not keep another waiting for all of
    them (the per-turn budget): the other's answer comes before the burst is done."""
    port, tcp = ports
    s = socket.create_connection(port.tcp_address)
    _hello(s)
    n = 2000
    burst = _message(B.encode(["pda", "cube"])) * n
    drain_in_background(s)
    threading.Thread(target=lambda: s.sendall(burst), daemon=True).start()
    try:
        deadline = time.monotonic() + 10
        while port.stats.frames < 50 and time.monotonic() < deadline:
            time.sleep(0.001)
        before = port.stats.frames
        _fine(port, tcp)
        assert port.stats.frames - before < n       # answered before the burst was done
    finally:
        s.close()
