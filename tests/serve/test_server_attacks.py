"""The socket server under hostile clients (issue 12): fairness, slots, log floods, shutdown.

Functional checks on loopback with real sockets; the figures (latency percentiles under
each attack) are the benchmark's, ``tests/bench/serve/bench_attacks.py``. No test here asserts a
duration: each checks *what* happened (who was answered first, which connection was closed,
how many lines were logged), with generous timeouts only as a safety net.
"""

from __future__ import annotations

import json
import logging
import socket
import struct
import threading
import time

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.transport.client import TcpClient
from graspaff.runtime.transport.clientlog import ClientLog
from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from proto_support import drain_in_background, synthetic_table, wait_until

L = Layout.default()


@pytest.fixture(scope="module")
def table():
    return synthetic_table(seed=8)


def _serve(table, **cfg):
    return ServerThread(SocketServer(table, ServerConfig(**{"tcp_port": 0, "udp_port": 0, **cfg}))).start()


def _frames(n: int) -> bytes:
    one = b"".join(P.stream_frame(*P.encode_request(
        P.StabilityRequest(seq=k, object_id=k % 21, action=L.action_codes(k % 8)), L)) for k in range(256))
    return (one * (n // 256 + 1))[:10 * n]


def _connect_from(addr, source: str, timeout=5.0) -> socket.socket:
    s = socket.socket()
    s.settimeout(timeout)
    s.bind((source, 0))
    s.connect(addr)
    return s


def _closed_by_server(sock: socket.socket, timeout=10.0) -> bool:
    sock.settimeout(timeout)
    try:
        while True:
            if not sock.recv(65536):
                return True
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


def test_a_burst_on_one_connection_does_not_delay_another(table):
    """While one connection's 200 000 pipelined questions are being answered, another
    client's question is answered — long before the burst is done."""
    s = _serve(table, tcp_port=0)
    n = 200_000
    burst = _frames(n)
    hog = socket.create_connection(s.server.tcp_address)
    reader, got = drain_in_background(hog, limit=10 * n)
    try:
        hog.sendall(burst[:1 << 20])               # the server is busy with these now
        assert wait_until(lambda: s.server.stats.frames > 1000)
        threading.Thread(target=lambda: hog.sendall(burst[1 << 20:]), daemon=True).start()
        with TcpClient(*s.server.tcp_address, L, check_schema=False) as good:
            a = good.ask(P.StabilityRequest(seq=0, object_id=8, action=(0, 0)))
            answered_then = s.server.stats.frames
        assert a.responses[0].probs == table.stability("dvd", (0, 0)).raw
        assert answered_then < n // 2, "the good client waited for most of the burst"
        reader.join(60)
        assert got[0] == 10 * n                    # and the hog got every answer, in the end
    finally:
        hog.close()
        s.stop()


def test_a_reset_connection_is_not_answered_and_nothing_floods_the_log(table, caplog):
    s = _serve(table, tcp_port=0)
    caplog.set_level(logging.DEBUG)
    try:
        sent = 0
        for _ in range(20):
            c = socket.create_connection(s.server.tcp_address)
            c.sendall(_frames(26_000))             # 256 KiB of questions ...
            sent += 26_000
            c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            c.close()                              # ... and a reset
        assert wait_until(lambda: s.server.stats.connections == 0)
        time.sleep(0.2)
        assert s.server.stats.frames < sent // 4   # it stopped answering the dead connections
        with TcpClient(*s.server.tcp_address, L, check_schema=False) as good:
            assert good.ask(P.InfoRequest(seq=0)).error is None
    finally:
        s.stop()
    assert "socket.send() raised exception" not in caplog.text
    assert len([r for r in caplog.records if r.levelno >= logging.INFO
                and r.name.startswith(("graspaff", "asyncio"))]) < 10


def test_a_frame_must_be_complete_within_the_frame_timeout(table):
    s = _serve(table, frame_timeout=0.3, idle_timeout=30)
    try:
        drip = socket.create_connection(s.server.tcp_address)
        drip.sendall(b"\x09")                      # a 10-byte frame, one byte at a time
        for b in bytes(5):
            time.sleep(0.1)
            try:
                drip.sendall(bytes([b]))           # each byte resets nothing
            except OSError:
                break
        assert _closed_by_server(drip)
        assert s.server.stats.deadline_closed == 1 and s.server.stats.frames == 0
        with TcpClient(*s.server.tcp_address, L, check_schema=False) as good:   # complete frames
            for _ in range(3):
                time.sleep(0.15)
                assert good.ask(P.InfoRequest(seq=0)).error is None
        assert s.server.stats.deadline_closed == 1
    finally:
        s.stop()


def test_the_idle_timeout_counts_complete_frames_not_bytes(table):
    s = _serve(table, idle_timeout=0.4, frame_timeout=30)
    try:
        json_drip = socket.create_connection(s.server.tcp_address)
        json_drip.sendall(b'{"q":')                 # a JSON line that never ends
        for _ in range(6):
            time.sleep(0.1)
            try:
                json_drip.sendall(b" ")
            except OSError:
                break
        assert _closed_by_server(json_drip)
        assert s.server.stats.idle_closed == 1
    finally:
        s.stop()


def test_per_peer_limit_and_eviction_of_connections_that_never_asked(table):
    s = _serve(table, max_per_peer=2, max_connections=100)
    addr = s.server.tcp_address
    try:
        silent = [_connect_from(addr, "127.0.0.2") for _ in range(2)]   # take slots, ask nothing
        assert wait_until(lambda: s.server.stats.connections == 2)
        time.sleep(0.05)
        with socket.create_connection(addr) as other:   # another peer is not limited by them
            other.sendall(P.stream_frame(*P.encode_request(P.InfoRequest(seq=1), L)))
            assert other.recv(64)[:2] == bytes((9, 0x14))
        asker = _connect_from(addr, "127.0.0.2")        # the same peer again: evicts a silent one
        asker.sendall(P.stream_frame(*P.encode_request(P.InfoRequest(seq=2), L)))
        assert asker.recv(64)[:3] == bytes((9, 0x14, 2))
        assert s.server.stats.evicted == 1
        assert _closed_by_server(silent[0]) and s.server.stats.connections == 2
        asker2 = _connect_from(addr, "127.0.0.2")       # now silent[1] goes ...
        asker2.sendall(P.stream_frame(*P.encode_request(P.InfoRequest(seq=3), L)))
        assert asker2.recv(64)[:3] == bytes((9, 0x14, 3))
        try:                                            # ... and both slots are busy clients:
            third = _connect_from(addr, "127.0.0.2")    # refused (reset, maybe at connect)
            assert _closed_by_server(third)
            third.close()
        except ConnectionResetError:
            pass
        assert wait_until(lambda: s.server.stats.rejected == 1) and s.server.stats.evicted == 2
        for c in silent + [asker, asker2]:
            c.close()
    finally:
        s.stop()


def test_slow_drip_clients_cannot_hold_every_slot(table):
    """Every slot taken by clients that send a byte a second: new clients are still served."""
    s = _serve(table, max_connections=40, max_per_peer=40, frame_timeout=2.0)
    addr = s.server.tcp_address
    drips = []
    try:
        for k in range(40):
            d = _connect_from(addr, f"127.0.0.{10 + k}")
            d.sendall(b"\x09")
            drips.append(d)
        assert wait_until(lambda: s.server.stats.connections == 40)
        time.sleep(0.05)
        served = 0
        for k in range(20):
            with TcpClient(*addr, L, timeout=5, check_schema=False) as c:
                served += c.ask(P.StabilityRequest(seq=0, object_id=k % 21, action=(0, 1))).error is None
        assert served == 20 and s.server.stats.rejected == 0 and s.server.stats.evicted >= 1
    finally:
        for d in drips:
            d.close()
        s.stop()


def test_shutdown_with_busy_connections_leaves_nothing_pending(table, caplog):
    caplog.set_level(logging.DEBUG)
    s = _serve(table)
    socks = []
    for _ in range(30):
        c = socket.create_connection(s.server.tcp_address)
        c.sendall(_frames(20_000))                # answers pile up: nobody reads them
        socks.append(c)
    assert wait_until(lambda: s.server.stats.frames > 10_000)
    s.stop(timeout=10)
    assert not s._thread.is_alive()
    for c in socks:
        c.close()
    assert "Task was destroyed" not in caplog.text and "Traceback" not in caplog.text


def test_json_lines_never_carry_nan_or_infinity(table):
    s = _serve(table)
    try:
        with socket.create_connection(s.server.tcp_address, timeout=5) as c:
            c.sendall(b'{"q":"info","id":NaN}\n{"q":"info","id":Infinity}\n{"q":"info","id":1e999}\n'
                      b'{"q":"info","id":-0.5}\n')
            buf = b""
            while buf.count(b"\n") < 4:
                buf += c.recv(65536)

        def strict(text):
            return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in {text!r}"))
        out = [strict(x) for x in buf.splitlines()]
        assert [o["error"] for o in out[:3]] == ["bad_json"] * 3
        assert out[3]["id"] == -0.5 and out[3]["ok"]
    finally:
        s.stop()


# --- the client log: one line per peer per interval, with counts --------------------------------

class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _log(**kw):
    records: list[str] = []

    class H(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())
    logger = logging.getLogger(f"test.clientlog.{id(records)}")
    logger.propagate = False
    logger.addHandler(H())
    logger.setLevel(logging.INFO)
    clock = _Clock()
    return ClientLog(logger, clock=clock, **kw), clock, records


def test_client_log_counts_instead_of_repeating():
    log, clock, lines = _log(interval=10)
    for _ in range(1000):
        log.note("10.0.0.7", "refused frames")
    log.note("10.0.0.7", "connections refused (per-peer limit)", 3)
    assert lines == ["client 10.0.0.7: 1 refused frames"]   # the first at once
    clock.t = 9.0
    log.flush()
    assert len(lines) == 1                                  # the interval is not over
    clock.t = 10.0
    log.flush()
    assert lines[1] == ("client 10.0.0.7: in the last 10 s: 999 refused frames, "
                        "3 connections refused (per-peer limit)")
    clock.t = 20.0
    log.flush()
    assert len(lines) == 2                                  # a quiet interval writes nothing
    log.note("10.0.0.7", "refused frames")
    assert len(lines) == 3                                  # and the next trouble shows at once


def test_client_log_lines_are_bounded_whatever_the_number_of_peers():
    log, clock, lines = _log(interval=10, max_lines=8, max_peers=100)
    for k in range(300):
        for _ in range(k % 7 + 1):
            log.note(f"10.0.{k // 256}.{k % 256}", "refused datagrams")
    assert len(lines) == 4                                  # max_lines // 2 shown at once
    clock.t = 5.0
    log.flush(force=True)           # (as at shutdown) within 10 s of the first-event lines:
    assert len(lines) == 8          # they left room for 4: the busiest 3 + one for the rest
    # 100 tracked peers (one of them quiet since its first, shown, event) + "other peers"
    assert lines[-1].startswith("97 more clients in the last 5 s: ")
    counted = sum(int(x.rsplit(": ", 1)[1].split()[0]) for x in lines[4:])
    assert counted + 4 == sum(k % 7 + 1 for k in range(300))   # nothing lost, only summed
    assert log.lines == len(lines)


def test_client_log_never_passes_max_lines_in_any_window():
    """The cap is on every window of ``interval`` seconds (the first-event lines of one
    interval and the flush of the last one share it), and no count is lost."""
    import random
    log, clock, lines = _log(interval=10, max_lines=8, max_peers=50)
    stamps: list[float] = []
    log.log.handlers[0].emit = lambda record, _e=log.log.handlers[0].emit: (stamps.append(clock.t), _e(record))
    rng = random.Random(3)
    events = 0
    for step in range(4000):                                # 1000 s, a sweep every 0.25 s
        clock.t = step * 0.25
        for _ in range(rng.choice((0, 0, 0, 1, 5, 40))):
            n = rng.randrange(1, 4)
            events += n
            log.note(f"10.0.0.{rng.randrange(80)}", rng.choice(("refused frames", "connections refused")), n)
        log.flush()
    clock.t += 20
    log.flush()
    log.flush(force=True)
    assert len(stamps) == len(lines) > 100
    worst = max(sum(1 for t in stamps if s <= t < s + 10) for s in stamps)
    assert worst <= 8
    counted = 0
    for x in lines:                                         # every event is in some line
        for part in x.split(": ", 2)[-1].split(", "):
            counted += int(part.split()[0])
    assert counted == events


@pytest.mark.parametrize("delay", [0.0, 0.003, 0.3])
def test_serve_exits_130_on_sigint(tmp_path, delay):
    """Ctrl-C right after the addresses are printed (still starting), a moment later and once
    serving: exit 130, no traceback. A hang is shown with every thread's stack (faulthandler
    on SIGABRT)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    # SIGINT as a terminal delivers it, however this suite was started (a background job of
    # a script inherits SIGINT ignored, and serve rightly keeps ignoring it then)
    proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--tcp", "127.0.0.1:0",
                             "--udp", "127.0.0.1:0", "--reload-interval", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONFAULTHANDLER": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert "listening" in proc.stdout.readline()
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            _, err = proc.communicate(timeout=10)
            pytest.fail(f"serve still ran 30 s after SIGINT; its threads:\n{err}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "Task was destroyed" not in err


def test_serve_started_with_sigint_ignored_keeps_ignoring_it_and_stops_on_sigterm():
    """``nohup graspaff serve &``: Ctrl-C in that terminal is not for the server (Python leaves
    an inherited SIG_IGN alone, and so does serve); SIGTERM stops it cleanly, exit 0."""
    import signal
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--tcp", "127.0.0.1:0",
                             "--reload-interval", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert "listening" in proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(1.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
