"""Schema identity on the wire: a client of one schema refuses a server of another.

A "mini" table (another schema, shaped so that grasp-schema frames still decode on it: the
silent case) is served over TCP, UDP, JSON lines and CAN; a grasp-schema client is refused
with a message naming both schemas, a mini-schema client is served. ``graspaff serve``
logs the schema and refuses a reload to another schema unless told otherwise.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time

import pytest

from graspaff.errors import GraspaffError
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.transport.client import TcpClient, UdpClient
from graspaff.runtime.errors import SchemaMismatch
from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
from graspaff.runtime.table.lookup import loads_table
from graspaff.schema import default_schema

from helpers import schema_toml
from proto_support import synthetic_table_bytes, unique_channel

GRASP = Layout.default()
MINI_TOML = schema_toml("mini", [
    ("size", "object", ["small", "large"]), ("weight", "object", ["light", "heavy"]),
    ("surface", "object", ["dry", "wet"]), ("edge", "object", ["round", "sharp"]),
    ("tint", "object", ["pale", "dark"]), ("grip", "action", ["pinch", "wrap"]),
    ("speed", "action", ["slow", "fast"]), ("held", "effect", ["yes", "slips", "no"])],
    objects={"block": [1, 2, 1, 2, 1], "ball": [2, 1, 2, 1, 2]})


@pytest.fixture(scope="module")
def mini_schema():
    from graspaff.schema import parse_schema
    return parse_schema(MINI_TOML, source="mini.toml")


@pytest.fixture(scope="module")
def mini_table(mini_schema):
    return loads_table(synthetic_table_bytes(seed=11, schema=mini_schema, record_schema_digest=True))


@pytest.fixture(scope="module")
def served(mini_table):
    s = ServerThread(SocketServer(mini_table, ServerConfig(tcp_port=0, udp_port=0))).start()
    yield s
    s.stop()


def _stability(layout: Layout):
    return P.StabilityRequest(seq=0, features=(0, 0, 0, 0, 0), action=(0, 0))


def test_the_identity_frame_carries_the_tables_schema_digest(served, mini_schema, mini_table):
    with TcpClient(*served.server.tcp_address, Layout.from_schema(mini_schema)) as c:
        ident = c.ask(P.InfoRequest(seq=0)).identity
    assert ident.schema_digest == bytes.fromhex(mini_schema.sha256())[:4]
    assert ident.table_digest == mini_table.checksum[:2]
    assert mini_schema.sha256()[:8] != default_schema().sha256()[:8]


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_a_socket_client_of_another_schema_is_refused(served, transport):
    cls, addr = ((TcpClient, served.server.tcp_address) if transport == "tcp"
                 else (UdpClient, served.server.udp_address))
    with cls(*addr, GRASP) as c:
        with pytest.raises(SchemaMismatch) as info:
            c.ask(_stability(GRASP))
        msg = str(info.value)
        assert "'grasp'" in msg and default_schema().sha256()[:8] in msg
        assert "'mini'" in msg   # the server's schema by name too (asked over JSON)
    mini_digest = served.server.responder.current()[1].schema_sha256[:8]
    assert mini_digest in msg and "--no-check" in msg
    with cls(*addr, GRASP, check_schema=False) as c:   # told not to check: it asks anyway
        assert c.ask(_stability(GRASP)).error is None


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_a_socket_client_of_the_same_schema_is_served(served, mini_schema, mini_table, transport):
    lay = Layout.from_schema(mini_schema)
    cls, addr = ((TcpClient, served.server.tcp_address) if transport == "tcp"
                 else (UdpClient, served.server.udp_address))
    with cls(*addr, lay) as c:
        got = c.ask(P.StabilityRequest(seq=0, object_id=1, action=(1, 0))).responses[0]
    assert got.probs == mini_table.stability("ball", (1, 0)).raw


def _json_lines(addr, *lines: dict) -> list[dict]:
    with socket.create_connection(addr, timeout=5) as s:
        s.sendall(b"".join(json.dumps(x).encode() + b"\n" for x in lines))
        buf = b""
        while buf.count(b"\n") < len(lines):
            chunk = s.recv(65536)
            assert chunk
            buf += chunk
    return [json.loads(x) for x in buf.splitlines()]


def test_json_lines_refuse_a_request_for_another_schema(served, mini_schema, mini_table):
    mine = mini_schema.sha256()
    ask = {"q": "stability", "object": "ball", "grip": "wrap", "speed": "slow"}
    wrong, by_name, by_digest, plain, info = _json_lines(
        served.server.tcp_address, {**ask, "schema": "grasp"}, {**ask, "schema": "mini"},
        {**ask, "schema": mine[:12]}, ask, {"q": "info"})
    assert wrong["ok"] is False and wrong["error"] == "schema_mismatch"
    assert "'mini'" in wrong["message"] and "'grasp'" in wrong["message"] and mine[:8] in wrong["message"]
    want = list(mini_table.stability("ball", (1, 0)).raw)
    assert by_name["raw"] == want and by_digest["raw"] == want and plain["raw"] == want
    assert info["schema"] == "mini" and info["schema_sha256"] == mine and info["schema_digest"] == mine[:8]
    wrong_digest = _json_lines(served.server.tcp_address, {**ask, "schema": default_schema().sha256()[:8]})[0]
    assert wrong_digest["error"] == "schema_mismatch"


def test_cli_client_refuses_a_mismatch_unless_no_check(served, tmp_path, capsys):
    from graspaff.cli import main
    host, port = served.server.tcp_address
    # the example: a grasp-schema question to a mini-schema server
    rc = main(["client", "--tcp", f"{host}:{port}", "stability", "1,1,1,1,1", "large-power", "rotate"])
    err = capsys.readouterr().err
    assert rc != 0 and "schema mismatch" in err and "'grasp'" in err
    assert served.server.responder.current()[1].schema_sha256[:8] in err
    assert main(["client", "--tcp", f"{host}:{port}", "--no-check", "stability", "1,1,1,1,1",
                 "large-power", "rotate"]) == 0
    capsys.readouterr()
    path = tmp_path / "mini.toml"
    path.write_text(MINI_TOML)
    assert main(["client", "--tcp", f"{host}:{port}", "--schema", str(path), "stability", "ball",
                 "wrap", "slow"]) == 0
    assert "yes " in capsys.readouterr().out
    uh, up = served.server.udp_address
    assert main(["client", "--udp", f"{uh}:{up}", "info"]) != 0
    assert "schema mismatch" in capsys.readouterr().err


def test_cli_client_names_the_servers_schema_before_reading_the_object(served, capsys):
    """A mini-catalog object asked without --schema: the client checks INFO first and says
    which schema to pass (one line, exit 2), not "not a catalog object" from grasp's catalog."""
    from graspaff.cli import main
    host, port = served.server.tcp_address
    rc = main(["client", "--tcp", f"{host}:{port}", "pda", "ball"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "this server's table is for schema 'mini'" in err and "pass --schema FILE" in err
    assert "the TOML of schema 'mini'" in err and "catalog" not in err


def test_can_client_refuses_a_mismatch_over_the_virtual_bus(mini_table, mini_schema, capsys):
    can = pytest.importorskip("can")
    from graspaff.cli import main
    from graspaff.runtime.transport.can_bridge import BridgeThread, CanClient
    ch = unique_channel()
    server_bus = can.Bus(interface="virtual", channel=ch)
    client_bus = can.Bus(interface="virtual", channel=ch)
    serving = BridgeThread(server_bus, mini_table, poll_interval=0.02).start()
    try:
        with pytest.raises(SchemaMismatch, match="'grasp'"):
            CanClient(client_bus, GRASP, timeout=3.0).ask(_stability(GRASP))
        ok = CanClient(client_bus, Layout.from_schema(mini_schema), timeout=3.0)
        got = ok.ask(P.StabilityRequest(seq=0, object_id=0, action=(0, 1))).responses[0]
        assert got.probs == mini_table.stability("block", (0, 1)).raw
        rc = main(["client", "--can-interface", "virtual", "--can-channel", ch, "--timeout", "3",
                   "pda", "2,1,2,1,2"])
        assert rc != 0 and "schema mismatch" in capsys.readouterr().err
    finally:
        serving.stop(5)
        server_bus.shutdown()
        client_bus.shutdown()


def test_a_client_is_checked_once_not_per_question(mini_table, mini_schema):
    from graspaff.runtime.protocol.responder import Responder
    responder = Responder(mini_table, cache_size=0)   # every INFO is counted
    s = ServerThread(SocketServer(config=ServerConfig(tcp_port=0, udp_port=None),
                                  responder=responder)).start()
    try:
        with TcpClient(*s.server.tcp_address, Layout.from_schema(mini_schema)) as c:
            for _ in range(5):
                c.ask(P.PdaRequest(seq=0, object_id=0))
        assert responder.counts["InfoRequest"] == 1 and responder.counts["PdaRequest"] == 5
    finally:
        s.stop()


def test_a_server_without_a_table_cannot_be_checked_and_says_so_per_question():
    s = ServerThread(SocketServer(None, ServerConfig(tcp_port=0, udp_port=None))).start()
    try:
        with TcpClient(*s.server.tcp_address, GRASP) as c:
            a = c.ask(P.PdaRequest(seq=0, object_id=1))
            assert a.error.code is P.ErrorCode.NO_TABLE
    finally:
        s.stop()


# --- graspaff serve: the schema in the log, no silent schema change on reload ---------------------

def _serve_in_thread(argv, caplog):
    from graspaff.cli import main
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("rc", main(argv)), daemon=True)
    caplog.set_level(logging.INFO)
    t.start()
    return t, out


def _wait_for(caplog, text, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in caplog.text:
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("allow", [False, True])
def test_serve_logs_the_schema_and_guards_reloads(tmp_path, caplog, mini_schema, allow):
    from graspaff.atomic import atomic_write_bytes
    path = tmp_path / "t.msgpack"
    atomic_write_bytes(path, synthetic_table_bytes(seed=1))
    grasp_digest = default_schema().sha256()[:12]
    argv = ["serve", "--table", str(path), "--tcp", "127.0.0.1:0", "--reload-interval", "0.05",
            "--duration", "3"] + (["--allow-schema-change"] if allow else [])
    t, out = _serve_in_thread(argv, caplog)
    try:
        assert _wait_for(caplog, f"schema 'grasp' (sha256 {grasp_digest}")
        atomic_write_bytes(path, synthetic_table_bytes(seed=2))           # same schema: reloaded
        assert _wait_for(caplog, "reloaded ")
        assert caplog.text.count(f"schema 'grasp' (sha256 {grasp_digest}") >= 2
        atomic_write_bytes(path, synthetic_table_bytes(seed=3, schema=mini_schema))
        mini = f"'mini' (sha256 {mini_schema.sha256()[:12]}"
        if allow:
            assert _wait_for(caplog, f"schema {mini}")
        else:
            assert _wait_for(caplog, "refused new table")
            line = next(x for x in caplog.text.splitlines() if "refused new table" in x)
            assert mini in line and "'grasp'" in line and "--allow-schema-change" in line
    finally:
        t.join(15)   # --duration ends it
    assert not t.is_alive() and out["rc"] == 0


def test_the_schema_guard_is_local_to_serve(tmp_path, mini_schema):
    """TableHolder itself accepts any valid table (the guard is serve's ``accept`` hook)."""
    from graspaff.atomic import atomic_write_bytes
    from graspaff.runtime.commands.cmd_serve import _same_schema
    from graspaff.runtime.table.reload import TableHolder
    path = tmp_path / "t.msgpack"
    atomic_write_bytes(path, synthetic_table_bytes(seed=1))
    plain, guarded = TableHolder(path), TableHolder(path, accept=_same_schema)
    atomic_write_bytes(path, synthetic_table_bytes(seed=4, schema=mini_schema))
    assert plain.maybe_reload() is True and plain.table.schema.name == "mini"
    assert guarded.maybe_reload() is False and guarded.table.schema.name == "grasp"
    assert "'mini'" in guarded.last_error.reason
    assert guarded.maybe_reload() is False   # the same refused file is not read again
    assert isinstance(guarded.last_error, GraspaffError)
