"""The socket server: TCP frames with pipelining, UDP datagrams, JSON lines, and its bounds."""

from __future__ import annotations

import json
import re
import socket
import threading
import time

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.transport.client import TcpClient, UdpClient
from graspaff.runtime.protocol.codec import ErrorCode, Layout
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from proto_support import replace_synthetic_table, synthetic_holder, synthetic_table

L = Layout.default()


@pytest.fixture(scope="module")
def table():
    return synthetic_table(seed=3)


def _wait_for(cond, timeout=10.0) -> bool:
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()


def _serve(source, **cfg):
    cfg = {"tcp_port": 0, "udp_port": 0, **cfg}
    return ServerThread(SocketServer(source, ServerConfig(**cfg))).start()


@pytest.fixture
def server(table):
    s = _serve(table)
    yield s
    s.stop()
    assert not s._thread.is_alive()


def test_binds_loopback_by_default():
    assert ServerConfig().host == "127.0.0.1"
    s = _serve(None)
    try:
        assert s.server.tcp_address[0] == "127.0.0.1" and s.server.udp_address[0] == "127.0.0.1"
    finally:
        s.stop()


def test_tcp_answers_every_question_like_the_runtime(server, table):
    with TcpClient(*server.server.tcp_address, L) as c:
        reqs, want = [], []
        for name, feats in L.catalog:
            for a in range(L.n_actions):
                reqs.append(P.StabilityRequest(seq=0, object_id=L.catalog_id(name), action=L.action_codes(a)))
                want.append(table.stability(name, a).raw)
        answers = c.ask_many(reqs, window=200)   # pipelined: 168 questions in flight
        assert [a.responses[0].probs for a in answers] == want
        pda = c.ask(P.PdaRequest(seq=0, features=L.catalog[4][1], network=0))
        assert pda.pda_values == table.pda_raw(table.object_index(L.catalog[4][0]), 0)
        info = c.ask(P.InfoRequest(seq=0))
        assert [r.index for r in info.responses] == [0, 1]
        assert info.info.n_networks == 2 and info.info.default_network == table.default_network
        assert info.identity.table_hex == table.checksum.hex()[:4]
        assert info.identity.schema_hex == table.provenance.get("schema_sha256", L.schema_sha256)[:8]


def test_tcp_pipelined_answers_come_in_request_order(server):
    sock = socket.create_connection(server.server.tcp_address, timeout=5)
    try:
        frames = []
        for seq in range(200):
            off, data = P.encode_request(P.PeaRequest(seq=seq, object_id=seq % 21), L)
            frames.append(P.stream_frame(off, data))
        frames.append(bytes([3, 0x00, 1, 2]))            # a short stability frame: BAD_LENGTH
        frames.append(bytes([0]))                        # an empty frame
        sock.sendall(b"".join(frames))
        dec, got = P.StreamDecoder(), []
        while len(got) < 202:
            got += dec.feed(sock.recv(65536))
    finally:
        sock.close()
    seqs = [P.decode_response(o, d, L).seq for o, d in got]
    assert seqs[:200] == list(range(200))
    assert [P.decode_response(o, d, L).code for o, d in got[200:]] == [ErrorCode.BAD_LENGTH] * 2


def test_udp_one_frame_per_datagram(server, table):
    with UdpClient(*server.server.udp_address, L) as c:
        a = c.ask(P.PdaRequest(seq=0, object_id=8))
        assert len(a.responses) == 3
        assert a.pda_values == table.pda_raw(table.object_index("dvd"), table.default_network)
        s = c.ask(P.StabilityRequest(seq=0, object_id=8, action=(0, 0))).responses[0]
        assert s.probs == table.stability("dvd", (0, 0)).raw
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(2)
    try:
        sock.sendto(b"", server.server.udp_address)        # empty datagram: BAD_LENGTH
        data, _ = sock.recvfrom(64)
        assert P.decode_response(data[0], data[1:], L).code is ErrorCode.BAD_LENGTH
        sock.sendto(b'{"q":"best","object":"cube"}', server.server.udp_address)
        data, _ = sock.recvfrom(4096)
        assert json.loads(data)["index"] == table.best_action("cube")[0]
    finally:
        sock.close()


def _json_session(addr, lines: list[bytes]) -> list[dict]:
    sock = socket.create_connection(addr, timeout=5)
    try:
        sock.sendall(b"".join(lines))
        buf = b""
        while buf.count(b"\n") < len(lines):
            chunk = sock.recv(65536)
            assert chunk, "server closed the JSON connection"
            buf += chunk
    finally:
        sock.close()
    return [json.loads(x) for x in buf.splitlines()]


def test_json_lines_mode(server, table):
    out = _json_session(server.server.tcp_address, [
        b'{"q":"stability","object":"dvd","grasp":"large-power","probe":"rotate","id":1}\n',
        b'{"q":"stability","object":{"shape":"long-wide","height":null},"action":{"grasp":"small-power"},"network":"net0"}\n',
        b'{"q":"pda","object":"cube","id":"x"}\n',
        b'{"q":"pea","object":"cube"}\n',
        b'{"q":"info"}\n',
        b'{"q":"announce","object":"dvd","grasp":"large-power","probe":"rotate"}\n',
        b'{"q":"stability","object":"teapot","grasp":"large-power","probe":"rotate"}\n',
        b'{"q":"stability","object":"dvd","grasp":"huge","probe":"rotate"}\n',
        b'{"q":"dance"}\n',
        b'{"q":"pda","object":"dvd","network":9}\n',
        b'not json at all\n',
    ])
    st = table.stability("dvd", (0, 0))
    assert out[0]["id"] == 1 and out[0]["ok"] and out[0]["raw"] == list(st.raw)
    assert out[0]["p"]["stable"] == pytest.approx(st.probs[0], abs=1e-12)
    marg = table.stability({"shape": "long-wide"}, {"grasp": "small-power"}, network="net0")
    assert out[1]["raw"] == list(marg.raw) and out[1]["marginal"]
    assert out[2]["id"] == "x" and out[2]["raw"] == list(table.pda_raw(table.object_index("cube"),
                                                                       table.default_network))
    assert out[3]["index"] == table.pea("cube")[0]
    assert out[4]["sha256"] == table.checksum.hex() and out[4]["networks"] == ["net0", "net1"]
    assert out[5]["ok"]
    assert [o["error"] for o in out[6:]] == ["unknown_object", "value_out_of_range", "unknown_message",
                                            "unknown_network", "bad_json"]


def test_overlong_json_line_is_refused_and_the_connection_recovers(server):
    out = _json_session(server.server.tcp_address, [b'{"q":"info","pad":"' + b"x" * 10000 + b'"}\n',
                                                    b'{"q":"info"}\n'])
    assert out[0]["error"] == "bad_length" and out[1]["ok"]


def test_a_full_server_evicts_its_least_useful_connection(table):
    """At max_connections a newcomer takes the slot of the connection with the fewest
    answers per second (per byte held); the busier ones are untouched."""
    s = _serve(table, max_connections=3)
    socks = []
    try:
        for asks in (20, 1, 8):
            c = TcpClient(*s.server.tcp_address, L)
            for _ in range(asks):
                assert c.ask(P.InfoRequest(seq=0)).error is None
            socks.append(c)
        time.sleep(0.05)                   # older than evict_grace
        with TcpClient(*s.server.tcp_address, L) as extra:
            assert extra.ask(P.InfoRequest(seq=0)).error is None
            assert _wait_for(lambda: s.server.stats.evicted == 1)
            with pytest.raises(OSError):   # the one that asked once is gone ...
                socks[1].ask(P.InfoRequest(seq=0))
            for c in (socks[0], socks[2]):  # ... the others are unaffected
                assert c.ask(P.InfoRequest(seq=0)).error is None
        assert s.server.stats.rejected == 0
    finally:
        for c in socks:
            c.close()
        s.stop()


def test_a_full_server_of_young_connections_rejects_the_extra_one(table):
    s = _serve(table, max_connections=3, evict_grace=60)
    socks = []
    try:
        for _ in range(3):
            c = TcpClient(*s.server.tcp_address, L)
            assert c.ask(P.InfoRequest(seq=0)).error is None
            socks.append(c)
        # the refused connection is reset at once: at connect, send or receive, whichever
        # the reset reaches first; it never gets an answer
        try:
            with socket.create_connection(s.server.tcp_address, timeout=3) as extra:
                extra.sendall(P.stream_frame(*P.encode_request(P.InfoRequest(seq=0), L)))
                assert extra.recv(64) == b""
        except ConnectionResetError:
            pass
        assert _wait_for(lambda: s.server.stats.rejected == 1)
        assert socks[0].ask(P.InfoRequest(seq=0)).error is None   # the others are unaffected
    finally:
        for c in socks:
            c.close()
        s.stop()


def test_idle_connections_are_closed_and_active_ones_kept(table):
    # 1.5 s against a frame every ~50 ms: a loaded machine may stall the active client for a
    # while without it being taken for idle (the bound is the behaviour, not a speed)
    s = _serve(table, idle_timeout=1.5)
    try:
        idle = socket.create_connection(s.server.tcp_address, timeout=5)
        with TcpClient(*s.server.tcp_address, L, check_schema=False) as active:
            end = time.monotonic() + 30
            while s.server.stats.idle_closed == 0 and time.monotonic() < end:
                assert active.ask(P.InfoRequest(seq=0)).error is None  # a frame every ~50 ms
                time.sleep(0.05)
            assert idle.recv(16) == b""        # closed by the server ...
            assert s.server.stats.idle_closed == 1
            time.sleep(0.2)
            assert active.ask(P.InfoRequest(seq=0)).error is None   # ... the active one is not
        idle.close()
        assert s.server.stats.idle_closed == 1
    finally:
        s.stop()


def test_a_client_that_never_reads_is_dropped_without_stalling_others(table):
    s = _serve(table, write_buffer=4096, write_timeout=0.5, kernel_send_buffer=4096)
    stop = threading.Event()
    hog = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    hog.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    hog.connect(s.server.tcp_address)
    flood = P.stream_frame(*P.encode_request(P.PdaRequest(seq=1, object_id=2), L)) * 2000

    def push():
        try:
            while not stop.is_set():
                hog.sendall(flood)
        except OSError:
            pass

    t = threading.Thread(target=push, daemon=True)
    t.start()
    try:
        with TcpClient(*s.server.tcp_address, L, timeout=5) as good:
            t0 = time.monotonic()
            while s.server.stats.slow_dropped == 0 and time.monotonic() - t0 < 10:
                assert good.ask(P.InfoRequest(seq=0)).error is None
            assert s.server.stats.slow_dropped == 1
            assert good.ask(P.PdaRequest(seq=0, object_id=3)).error is None
    finally:
        stop.set()
        hog.close()
        t.join(5)
        s.stop()


def test_reload_and_no_table(tmp_path):
    holder = synthetic_holder(tmp_path / "t.msgpack", seed=4)
    s = _serve(holder)
    try:
        with TcpClient(*s.server.tcp_address, L) as c:
            before = c.ask(P.InfoRequest(seq=0)).identity
            assert replace_synthetic_table(holder, seed=5)
            after = c.ask(P.InfoRequest(seq=0)).identity
            assert before.table_digest != after.table_digest
            assert after.table_hex == holder.table.checksum.hex()[:4]
    finally:
        s.stop()
    s = _serve(None)
    try:
        with TcpClient(*s.server.tcp_address, L) as c:
            assert c.ask(P.PdaRequest(seq=0, object_id=1)).error.code is ErrorCode.NO_TABLE
    finally:
        s.stop()


def test_cli_client_against_the_server(server, table, capsys):
    from graspaff.cli import main
    host, port = server.server.tcp_address
    assert main(["client", "--tcp", f"{host}:{port}", "stability", "dvd", "large-power", "rotate"]) == 0
    out = capsys.readouterr().out
    st = table.stability("dvd", (0, 0))
    assert out.startswith("stability dvd large-power rotate: ") and f"stable {st.probs[0]:.4f}" in out
    assert main(["client", "--tcp", f"{host}:{port}", "--json", "pda", "2,1,2,1,?"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["raw"] == list(table.pda_raw(table.object_index([1, 0, 1, 0, None]), table.default_network))
    assert main(["client", "--tcp", f"{host}:{port}", "--count", "300", "--pipeline", "16", "best",
                 "shape=short-narrow,height=short"]) == 0
    first, rate = capsys.readouterr().out.splitlines()
    best = table.best_action({"shape": "short-narrow", "height": "short"})[0]
    assert first.startswith(f"best shape=short-narrow,height=short: {table.action_label(best)}  p=")
    assert re.fullmatch(r"300 answers in [0-9.]+ s: [0-9,]+ answers/s; latency p50 \d+ us, p99 \d+ us", rate)
    uh, up = server.server.udp_address
    assert main(["client", "--udp", f"{uh}:{up}", "--by-id", "--network", "1", "pea", "cube"]) == 0
    assert table.action_label(table.pea("cube", network=0)[0]) in capsys.readouterr().out
    assert main(["client", "--tcp", f"{host}:{port}", "--network", "9", "pda", "cube"]) == 2
    err = capsys.readouterr().err      # checked against INFO before asking, 1-based
    assert f"has {len(table.networks)} network(s)" in err and "--network" in err and "9" in err
    assert f"1..{len(table.networks)}" in err and len(err.strip().splitlines()) == 1
    assert main(["client", "--tcp", f"{host}:{port}", "--no-check", "--network", "9", "pda",
                 "cube"]) == 1          # the server's own refusal, 1-based too
    assert "refused: UNKNOWN_NETWORK network 9 (1-based)" in capsys.readouterr().out
    assert main(["client", "--tcp", f"{host}:{port}", "stability", "teapot", "1", "1"]) == 2
    assert "teapot" in capsys.readouterr().err
    assert main(["client", "stability", "dvd", "1", "1"]) == 2     # no transport


def test_demo_runs_end_to_end(capsys, tmp_path):
    from graspaff.cli import main
    assert main(["demo", "--workdir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "over CAN (virtual bus" in out and "over TCP" in out and "over UDP" in out
    assert "MISMATCH" not in out and "equal to the runtime's in-process answers" in out


def test_announce_listener_on_udp():
    from graspaff.runtime.transport.announce import AnnounceListener
    with AnnounceListener.udp(0) as listen:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            off, data = P.encode_request(P.Announce(seq=4, features=L.catalog[L.catalog_id("pump")][1],
                                                    action=(3, 1)), L)
            sock.sendto(b"\x05" + data[:3], listen.address)              # malformed: skipped
            sock.sendto(b"\x00" + data, listen.address)                  # not an announcement
            sock.sendto(bytes((off,)) + data, listen.address)
            ann = listen.receive(timeout=2)
        finally:
            sock.close()
        assert ann == P.Announce(seq=4, features=L.catalog[L.catalog_id("pump")][1], action=(3, 1))
        assert listen.describe(ann) == "pump: small-precision/up-down"   # features of one object
        assert listen.invalid == 2 and listen.receive(timeout=0.05) is None
