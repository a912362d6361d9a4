"""The socket server under the attacks of issue 23: blank lines, valid and spoofed UDP
floods, slow drips that complete frames, connection floods, shutdown under load.

Functional checks with real sockets on loopback (or a connection driven directly, where
one turn's budget is the behaviour); no test asserts a duration. The figures are the
benchmark's (``tests/bench/serve/bench_attacks.py``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
import time

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.transport.client import TcpClient, UdpClient
from graspaff.runtime.transport.connection import TcpConnection
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from proto_support import synthetic_table, wait_until

L = Layout.default()


@pytest.fixture(scope="module")
def table():
    return synthetic_table(seed=6)


def _serve(table, **cfg):
    return ServerThread(SocketServer(table, ServerConfig(**{"tcp_port": 0, "udp_port": 0, **cfg}))).start()


# --- one turn of a JSON-lines connection ------------------------------------------------------

class _Transport:
    def __init__(self):
        self.out: list[bytes] = []
        self.reading = True

    def write(self, data):
        self.out.append(data)

    def is_closing(self):
        return False

    def pause_reading(self):
        self.reading = False

    def resume_reading(self):
        self.reading = True

    def get_write_buffer_size(self):
        return 0

    def abort(self):
        pass


def _json_conn(table, loop, **cfg):
    srv = SocketServer(table, ServerConfig(tcp_port=None, **cfg))
    srv.loop = loop
    c = TcpConnection(srv, "127.0.0.9")
    c.transport = t = _Transport()
    c.mode = "json"
    return c, t


def test_blank_lines_count_against_the_turn_budget(table):
    loop = asyncio.new_event_loop()
    try:
        c, t = _json_conn(table, loop, blank_budget=100, blank_burst=10_000, blank_rate=1.0,
                          turn_time=60.0)   # the budgets end the turns here, not the clock
        c.lines += b'{"q":"info"}\n' + b"\n" * 1000 + b' \r\n\t\n{"q":"info"}\n'
        done, more = c._answer_lines(t)
        assert (done, more) == (1, True) and len(t.out) == 1
        assert c.lines.count(b"\n") == 1000 - 100 + 3      # the line and 100 blank lines
        turns = 1
        while more:
            done, more = c._answer_lines(t)
            turns += 1
        assert turns == 11 and len(t.out) == 2 and not c.lines  # 10 more turns of <= 100
    finally:
        loop.close()


def test_the_clock_is_read_whatever_was_answered(table):
    loop = asyncio.new_event_loop()
    try:
        c, t = _json_conn(table, loop, turn_time=0.0)
        c.lines += b"\n" * 10 + b'{"q":"info"}\n' * 3 + b"\n{}\n"
        steps = []
        more = True
        while more:
            done, more = c._answer_lines(t)
            steps.append(done)
        # every turn ends after its first unit (a run of blank lines is one), answered or not
        assert steps == [0, 1, 1, 1, 0, 1] and len(t.out) == 4
    finally:
        loop.close()


def test_a_newline_flood_is_throttled_not_read(table):
    loop = asyncio.new_event_loop()
    try:
        c, t = _json_conn(table, loop, blank_burst=50, blank_rate=10.0)
        c.lines += b"\n" * 500
        c._process()
        assert c.throttled is not None and not t.reading       # reading paused ...
        assert c.lines.count(b"\n") == 450                     # ... after its burst
        c._process()
        assert c.lines.count(b"\n") == 450                     # nothing more until it refills
        c.close()
        assert c.throttled is None
    finally:
        loop.close()


# --- UDP: a token bucket per source -----------------------------------------------------------

def _stability_datagram(k: int) -> bytes:
    off, payload = P.encode_request(P.StabilityRequest(seq=k % 256, object_id=k % 21,
                                                       action=L.action_codes(k % 8)), L)
    return bytes((off,)) + payload


def _drain(sock, wait: float = 0.3) -> int:
    """Datagrams waiting on ``sock`` (after ``wait`` seconds for the last to arrive)."""
    time.sleep(wait)
    sock.setblocking(False)
    n = 0
    try:
        while True:
            sock.recvfrom(4096)
            n += 1
    except BlockingIOError:
        return n


def test_a_valid_udp_flood_gets_its_share_and_the_others_are_answered(table):
    s = _serve(table, tcp_port=None, udp_rate=50.0, udp_burst=30.0)
    try:
        flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        flood.bind(("127.0.0.2", 0))
        t0 = time.monotonic()
        for k in range(1000):                       # valid questions, as fast as we can
            flood.sendto(_stability_datagram(k), s.server.udp_address)
        with UdpClient(*s.server.udp_address, L, timeout=5, retries=0) as good:   # 127.0.0.1
            for k in range(15):                     # + its INFO: within its own burst of 30
                assert good.ask(P.StabilityRequest(seq=0, object_id=k, action=(0, 1))).error is None
        assert wait_until(lambda: s.server.stats.datagrams >= 1000)
        got = _drain(flood)
        elapsed = time.monotonic() - t0
        assert 30 <= got <= 30 + 50 * elapsed + 2   # its burst, then its rate: no more
        assert s.server.stats.udp_dropped >= 1000 - got - 5
        flood.close()
    finally:
        s.stop()


def test_a_spoofer_on_the_victims_address_cannot_silence_it(table):
    """Refused datagrams from the victim's address on 64 other ports: the victim (in good
    standing) is answered throughout; the spoofer shares one budget for its address, and a
    client that starts during the attack still gets in."""
    s = _serve(table, tcp_port=None, udp_ip_rate=100.0, udp_ip_burst=40.0)
    addr = s.server.udp_address
    spoof = []
    try:
        with UdpClient(*addr, L, timeout=5, retries=0) as victim:
            assert victim.ask(P.InfoRequest(seq=0)).error is None      # good standing
            for u in range(64):
                x = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                x.bind(("127.0.0.1", 0))
                spoof.append(x)
            t0 = time.monotonic()
            for k in range(2000):
                spoof[k % 64].sendto(b"\x07garbage!", addr)
                if k % 100 == 0:
                    assert victim.ask(P.StabilityRequest(seq=0, object_id=k % 21, action=(1, 0))).error is None
            with UdpClient(*addr, L, timeout=5, retries=0) as late:   # a new source, mid-attack
                assert late.ask(P.StabilityRequest(seq=0, object_id=3, action=(0, 0))).error is None
                assert late.ask(P.InfoRequest(seq=0)).error is None
            assert wait_until(lambda: s.server.stats.datagrams >= 2000)
            answered = _drain(spoof[0]) + sum(_drain(x, 0) for x in spoof[1:])
            elapsed = time.monotonic() - t0
            # refusals cost 4 tokens from the one address bucket of the non-good sources
            assert answered <= (40 + 100 * elapsed) / 4 + 1
            assert victim.ask(P.InfoRequest(seq=0)).error is None
    finally:
        for x in spoof:
            x.close()
        s.stop()


# --- TCP slots: eviction by usefulness, the accept queue, the connect rate -------------------

def _frame(k: int) -> bytes:
    off, payload = P.encode_request(P.StabilityRequest(seq=k % 256, object_id=k % 21, action=(0, 0)), L)
    return P.stream_frame(off, payload)


def test_smart_drips_that_complete_frames_lose_their_slots_first(table):
    s = _serve(table, max_connections=12, max_per_peer=12, connect_rate=None)
    addr = s.server.tcp_address
    drips = []
    try:
        with TcpClient(*addr, L, check_schema=False) as busy:
            for k in range(11):                          # every other slot: one frame each
                d = socket.socket()
                d.bind((f"127.0.0.{20 + k}", 0))
                d.connect(addr)
                d.sendall(_frame(k))
                assert len(d.recv(64)) == 10
                drips.append(d)
            for k in range(30):
                assert busy.ask(P.StabilityRequest(seq=0, object_id=k % 21, action=(0, 0))).error is None
            time.sleep(0.05)
            news = []
            for k in range(11):                  # newcomers, kept open: each needs a slot
                new = TcpClient(*addr, L, timeout=5, check_schema=False)
                news.append(new)
                assert new.ask(P.InfoRequest(seq=0)).error is None
                assert busy.ask(P.InfoRequest(seq=0)).error is None   # never the busy one
            assert s.server.stats.rejected == 0 and s.server.stats.evicted == 11
            for d in drips:                      # the drips made the room, not the newcomers
                d.settimeout(5)
                try:
                    assert d.recv(64) == b""
                except ConnectionResetError:
                    pass
            for new in news:
                assert new.ask(P.InfoRequest(seq=0)).error is None
                new.close()
    finally:
        for d in drips:
            d.close()
        s.stop()


def test_usefulness_is_answers_per_second_per_byte_held(table):
    srv = SocketServer(table, ServerConfig(tcp_port=None))
    a, b, idle = (TcpConnection(srv, "x") for _ in range(3))
    now = time.monotonic()
    for c in (a, b):
        c.opened = c.score_at = now - 5
        c.score = 10.0
    b.decoder.push(b"\xff" + bytes(4095))            # the same rate, holding 4 KiB more
    assert b.held() == 4096 and a.held() == 0
    assert idle.usefulness(now) == 0.0
    assert a.usefulness(now) == pytest.approx(2 * b.usefulness(now), rel=1e-9)
    assert a.usefulness(now) == pytest.approx(10 * math.exp(-0.5) / (10 * -math.expm1(-0.5)) / 4096, rel=1e-9)
    old = TcpConnection(srv, "x")
    old.opened, old.score_at, old.score = now - 1000, now - 100, 10.0
    assert old.usefulness(now) < a.usefulness(now) / 1000   # answers long ago count little


def test_the_accept_queue_is_drained_in_one_go(table):
    async def main():
        srv = SocketServer(table, ServerConfig(tcp_port=0, udp_port=None, connect_rate=None,
                                               max_per_peer=256,    # all from 127.0.0.1
                                               accept_time=60.0))   # the count is tested, not the clock
        await srv.start()
        srv.loop.remove_reader(srv._listener)        # we call the handler ourselves
        socks = []
        try:
            for _ in range(100):                     # the kernel completes these handshakes
                c = socket.socket()
                c.settimeout(5)
                c.connect(srv.tcp_address)       # returns once the handshake is done
                socks.append(c)
            srv._accept_ready()
            return srv.stats.accepted
        finally:
            for c in socks:
                c.close()
            await srv.stop()
    assert asyncio.run(main()) == 100                # not 32 per loop iteration


def test_the_connect_rate_applies_per_address_under_pressure(table):
    s = _serve(table, connect_rate=0.001, connect_burst=3, connect_pressure=0.0)
    addr = s.server.tcp_address
    try:
        for k in range(6):
            c = socket.socket()
            c.bind(("127.0.0.2", 0))
            try:
                c.connect(addr)
            except ConnectionResetError:
                pass
            c.close()
        assert wait_until(lambda: s.server.stats.accepted + s.server.stats.rejected == 6)
        assert (s.server.stats.accepted, s.server.stats.rejected) == (3, 3)
        with TcpClient(*addr, L, check_schema=False) as other:   # another address: served
            assert other.ask(P.InfoRequest(seq=0)).error is None
    finally:
        s.stop()
    calm = _serve(table, connect_rate=0.001, connect_burst=3)   # no pressure: all admitted
    try:
        for k in range(6):
            with TcpClient(*calm.server.tcp_address, L, check_schema=False) as c:
                assert c.ask(P.InfoRequest(seq=0)).error is None
        assert calm.server.stats.rejected == 0
    finally:
        calm.stop()


# --- shutdown under a flood -------------------------------------------------------------------

def test_shutdown_under_a_blank_line_flood(table, caplog):
    caplog.set_level(logging.DEBUG)
    s = _serve(table)
    stop = threading.Event()
    socks = []

    def flood(sock):
        try:
            sock.sendall(b'{"q":"info"}\n')
            while not stop.is_set():
                sock.sendall(b"\n" * 65536)
        except OSError:
            pass
    threads = []
    for _ in range(20):
        c = socket.create_connection(s.server.tcp_address)
        c.settimeout(5)
        socks.append(c)
        threads.append(threading.Thread(target=flood, args=(c,), daemon=True))
        threads[-1].start()
    try:
        assert wait_until(lambda: s.server.stats.json_lines >= 20)
        s.stop(timeout=10)
        assert not s._thread.is_alive()
    finally:
        stop.set()
        for c in socks:
            c.close()
        for t in threads:
            t.join(5)
    assert "Traceback" not in caplog.text and "Task was destroyed" not in caplog.text
