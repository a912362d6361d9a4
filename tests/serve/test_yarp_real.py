"""graspaff's YARP ports against the real YARP 3.5 (issue 34): ``yarp rpc`` asks, ``yarp name``
looks them up, ``yarp read``/``yarp write``/``yarp connect`` stream, ``yarpserver`` restarts.

The peer is YARP's own tools (tests/support/yarp/yarp_peer.py; skipped with the reason where they
are not built). The expected answers come from the runtime over JSON lines
(``handle_json_line`` on a reference responder, ``fast_path=False``), for questions written
twice by the test — as the text a user types into ``yarp rpc`` and as the JSON request.
The default run asks a sample; ``-m slow`` asks 1 200 per schema.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from yarp_peer import YarpWorld, need_yarp
from yarp_questions import sample

from graspaff.runtime.protocol.jsonlines import handle_json_line
from graspaff.runtime.protocol.responder import Responder, layout_of_table
from graspaff.runtime.table.location import table_for_reading
from graspaff.runtime.table.lookup import load_table
from graspaff.runtime.table.reload import TableHolder
from graspaff.runtime.transport.yarp.bottle import Vocab, parse_text
from graspaff.runtime.transport.yarp.commands import to_bottle
from graspaff.runtime.transport.yarp.service import YarpService

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    need_yarp()
    w = YarpWorld(tmp_path_factory.mktemp("yarp")).start()
    yield w
    w.stop()


def _server(world) -> str:
    return "%s:%d" % world.address


@pytest.fixture(scope="module")
def bundled(world):
    holder = TableHolder(str(table_for_reading(None).path))
    s = YarpService("/gtest", holder, server=_server(world)).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def generated(world, tmp_path_factory):
    from conformance.checks import build_case
    case = build_case(tmp_path_factory.mktemp("case15"), 15, 200, extra=("--networks", "en,k2"))
    assert not case.refused, case.stderr
    holder = TableHolder(str(case.table_path))
    s = YarpService("/gtest/gen", holder, server=_server(world)).start()
    yield s
    s.stop()


def _same(got, want, path="reply") -> None:
    """Equal Bottles, floats within 1e-12 (YARP prints 21 significant digits)."""
    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-12), f"{path}: {got} != {want}"
        return
    if isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{path}: {got!r} != {want!r}"
        for i, (g, w) in enumerate(zip(got, want)):
            _same(g, w, f"{path}[{i}]")
        return
    assert type(got) is type(want) and got == want, f"{path}: {got!r} != {want!r}"


def _expected(obj, reference: Responder) -> list:
    """The runtime's answer to the JSON request, as a reply Bottle."""
    line = json.dumps(obj).encode()
    return to_bottle(json.loads(handle_json_line(line, reference)))


def _check_sample(world, service, n: int, seed: int) -> int:
    table = load_table(service.source.path)
    layout = layout_of_table(table)
    reference = Responder(table, fast_path=False)
    questions = sample(layout, tuple(table.networks), n, seed=seed)
    replies = world.rpc(service.names["rpc"], [q for q, _ in questions], timeout=300)
    assert len(replies) == len(questions), replies[-3:]
    kinds = set()
    for (text, obj), reply in zip(questions, replies):
        got = parse_text(reply)
        if "fail" in obj:
            assert got[0] == Vocab("fail") and ["code", obj["fail"]] in got, (text, reply)
            kinds.add("refused")
            continue
        _same(got, _expected(obj, reference), text)
        kinds.add(obj["q"] if got[0] == Vocab("ok") else "refused")
    assert {"stability", "pda", "pea", "best", "info", "refused"} <= kinds
    return len(questions)


@pytest.mark.parametrize("which", ["bundled", "generated"])
def test_yarp_rpc_answers_equal_the_runtime(world, which, request):
    service = request.getfixturevalue(which)
    assert _check_sample(world, service, 150, seed=1) == 150


@pytest.mark.slow
@pytest.mark.parametrize("which", ["bundled", "generated"])
def test_yarp_rpc_answers_equal_the_runtime_on_1200_questions(world, which, request):
    service = request.getfixturevalue(which)
    assert _check_sample(world, service, 1200, seed=2) == 1200


def test_help_lists_every_command_as_yarp_rpc_shows_it(world, bundled):
    from graspaff.runtime.transport.yarp.commands import COMMANDS
    (listing, usage) = world.rpc(bundled.names["rpc"], ["help", "help stability"])
    assert listing.splitlines() == ["*** Available commands:", *COMMANDS]
    assert usage.splitlines()[0] == "stability OBJECT ACTION"


def test_schema_identity_info_carries_the_digest_and_a_mismatch_is_refused(world, bundled):
    info, ok, bad = world.rpc(bundled.names["rpc"], [
        "info", "stability dvd 0 0 (schema grasp)", 'stability dvd 0 0 (schema "00000000")'])
    info = parse_text(info)
    digest = dict(x for x in info[1:] if isinstance(x, list))["schema_sha256"]
    assert len(digest) == 64
    ok2, = world.rpc(bundled.names["rpc"], [f"pda cube (schema {digest[:8]})"])
    assert parse_text(ok)[0] == parse_text(ok2)[0] == Vocab("ok")
    bad = parse_text(bad)
    assert bad[0] == Vocab("fail") and ["code", 8] in bad and ["error", "schema_mismatch"] in bad


def test_yarp_name_query_shows_the_ports(world, bundled):
    for name, (host, port) in bundled.addresses().items():
        out = world.yarp("name", "query", name)
        assert f"registration name {name} ip {host} port {port} type tcp" in out.stdout + out.stderr
    listed = world.yarp("name", "list")
    for name in bundled.addresses():
        assert name in listed.stdout + listed.stderr


def test_the_text_carrier_answers_a_telnet_session(world, bundled):
    import socket
    host, port = bundled.addresses()[bundled.names["rpc"]]
    with socket.create_connection((host, port), timeout=5) as s:
        s.sendall(b"CONNACK telnet\r\nd\r\npea 5\r\nd\r\n(broken\r\nq\r\n")
        data = b""
        while b"\n" not in data or data.count(b"<ACK>") < 2:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    lines = data.decode().splitlines()
    assert lines[0] == "Welcome telnet"
    assert lines[1].startswith("[ok] (q pea)") and lines[2] == "<ACK>"
    assert "bad_bottle" in lines[3] and lines[4] == "<ACK>"


def test_announcements_written_with_yarp_write_reach_the_hook(world, bundled):
    got = []
    bundled.responder.on_announce = got.append
    try:
        w = world.popen("write", "/gtest/robot:o", bundled.names["announce"],
                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            _until(lambda: _connected(bundled.ports["announce"]), "yarp write did not connect")
            w.stdin.write("dvd large-power rotate\nannounce cube small-precision up-down\n")
            w.stdin.flush()
            deadline = time.monotonic() + 10
            while len(got) < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            w.stdin.close()
            _end(w)
    finally:
        bundled.responder.on_announce = None
    layout = bundled.responder.layout
    assert [(a.object_id, a.action) for a in got] == [
        (layout.catalog_id("dvd"), (0, 0)), (layout.catalog_id("cube"), (3, 1))]


def test_the_tables_port_streams_each_swapped_table_to_yarp_read(world, tmp_path):
    """A reload (what --follow's swaps are) streams the new table's identity."""
    from proto_support import replace_synthetic_table, synthetic_holder
    holder = synthetic_holder(tmp_path / "t.msgpack", seed=1)
    s = YarpService("/gswap", holder, server=_server(world)).start()
    r = world.popen("read", "/gswap/reader", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 10
        while world.yarp("name", "query", "/gswap/reader").returncode != 0:
            assert time.monotonic() < deadline, "yarp read did not register"
            time.sleep(0.1)
        assert world.yarp("connect", s.names["tables"], "/gswap/reader").returncode == 0
        lines = []

        def identities():
            while len(lines) < 2:
                line = r.stdout.readline()
                if not line:
                    return
                if line.startswith("table "):
                    lines.append(parse_text(line.strip()))
        reader = __import__("threading").Thread(target=identities, daemon=True)
        reader.start()
        deadline = time.monotonic() + 10
        while not lines and time.monotonic() < deadline:
            time.sleep(0.05)
        assert replace_synthetic_table(holder, seed=2)
        reader.join(10)
    finally:
        _end(r)
        s.stop()
    shas = [dict(x for x in t[1:] if isinstance(x, list))["sha256"] for t in lines]
    assert len(shas) == 2 and shas[0] != shas[1]
    assert shas[1] == bytes(holder.table.checksum).hex()


def test_the_tables_port_streams_the_identity_to_yarp_read(world, bundled):
    r = world.popen("read", "/gtest/reader", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 10
        while world.yarp("name", "query", "/gtest/reader").returncode != 0:
            assert time.monotonic() < deadline, "yarp read did not register"
            time.sleep(0.1)
        out = world.yarp("connect", bundled.names["tables"], "/gtest/reader")
        assert out.returncode == 0, out.stdout + out.stderr
        _until(lambda: bundled.ports["tables"].links, "the tables port did not connect")
        bundled.publish_table()
        lines = []
        deadline = time.monotonic() + 10
        while sum(line.startswith("table ") for line in lines) < 2 and time.monotonic() < deadline:
            line = r.stdout.readline()
            if line:
                lines.append(line.strip())
    finally:
        _end(r)
    tables = [parse_text(line) for line in lines if line.startswith("table ")]
    assert len(tables) == 2, lines          # the greeting, then the publication
    sha = dict(x for x in tables[0][1:] if isinstance(x, list))["sha256"]
    assert sha == bytes(load_table(bundled.source.path).checksum).hex()


def _end(proc, grace: float = 0.0) -> None:
    """Stop a YARP tool we started, after ``grace`` seconds to finish by itself (SIGTERM,
    then SIGKILL: under load it may linger)."""
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        pass
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _until(condition, what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def _connected(port) -> bool:
    """A peer has finished the carrier's handshake on ``port`` (a YarpPort)."""
    return any(c.receiver.carrier is not None for c in list(port._conns))


def _serve(world, *args, name="/gserve"):
    cmd = [sys.executable, "-m", "graspaff", "serve", "--yarp", name, *args]
    return subprocess.Popen(cmd, env=world.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_line(proc, prefix: str, timeout: float = 30) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith(prefix):
            return line
        if not line and proc.poll() is not None:
            raise AssertionError(f"serve exited {proc.returncode}: {proc.stderr.read()[-500:]}")
    raise AssertionError(f"no {prefix!r} line within {timeout} s")


def test_a_second_serve_with_the_same_name_is_refused_in_one_line_and_stop_unregisters(world):
    first = _serve(world, "--duration", "60")
    try:
        _wait_line(first, "yarp: ")
        second = subprocess.run([sys.executable, "-m", "graspaff", "serve", "--yarp", "/gserve",
                                 "--duration", "5"], env=world.env, capture_output=True,
                                text=True, timeout=60)
        assert second.returncode == 2
        err = [line for line in second.stderr.splitlines() if " INFO " not in line]  # the log
        assert len(err) == 1 and "already registered" in err[0] and "Traceback" not in second.stderr
        assert world.yarp("name", "query", "/gserve/rpc").returncode == 0
    finally:
        first.terminate()
        first.wait(20)
    assert first.returncode == 0
    for port in ("/gserve/rpc", "/gserve/announce:i", "/gserve/tables:o"):
        assert world.yarp("name", "query", port).returncode != 0, port


def test_no_name_server_is_one_line(tmp_path):
    import os
    env = {**os.environ, "YARP_CONFIG_HOME": str(tmp_path / "none")}
    out = subprocess.run([sys.executable, "-m", "graspaff", "serve", "--yarp", "/gx",
                          "--duration", "1"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if " INFO " not in line]
    assert len(lines) == 1 and "no YARP name server configured" in lines[0]


def test_a_restarted_name_server_gets_the_ports_registered_again(tmp_path):
    w = YarpWorld(tmp_path / "restart").start()
    holder = TableHolder(str(table_for_reading(None).path))
    s = YarpService("/grestart", holder, server=None, watch_interval=0.2)
    import os
    saved = {k: os.environ.get(k) for k in ("YARP_CONFIG_HOME", "YARP_DATA_HOME")}
    os.environ.update(YARP_CONFIG_HOME=str(w.conf), YARP_DATA_HOME=str(w.data))
    try:
        s.start()
        w.stop(kill=True)
        time.sleep(0.6)                     # the watchdog sees it gone (and logs once)
        w.start()
        w.yarp("name", "unregister", "/grestart/rpc")   # whatever the database kept
        deadline = time.monotonic() + 15
        while w.yarp("name", "query", "/grestart/rpc").returncode != 0:
            assert time.monotonic() < deadline, "not registered again"
            time.sleep(0.2)
        (reply,) = w.rpc("/grestart/rpc", ["pea 5"])
        assert reply.startswith("[ok] (q pea)")
        assert s.reregistrations >= 1
    finally:
        s.stop()
        w.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_the_tui_follows_announcements_written_to_its_yarp_port(world, monkeypatch):
    """``graspaff tui --follow-yarp PORT``: the link the TUI runs in its worker delivers what
    ``yarp write`` sends, and notes what is not an announcement."""
    import threading
    from graspaff.schema import default_schema
    from graspaff.tui.link import make_follower
    monkeypatch.setenv("YARP_CONFIG_HOME", str(world.conf))
    follow = make_follower(default_schema(), yarp="/gtest/tui:i")
    got, rejected, stop = [], [], threading.Event()
    worker = threading.Thread(target=follow, args=(lambda *a: got.append(a), stop.is_set,
                                                   rejected.append), daemon=True)
    worker.start()
    try:
        assert world.yarp("name", "query", "/gtest/tui:i").returncode == 0
        w = world.popen("write", "/gtest/robot2:o", "/gtest/tui:i", stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        _until(lambda: _connected(follow.listener.port), "yarp write did not connect")
        w.stdin.write("dvd large-power rotate\nnosuchthing 0 0\n(2 0 1 0 ?) 3 1\n")
        w.stdin.close()
        _end(w, grace=10)           # yarp write sends what it read, then ends at EOF
        deadline = time.monotonic() + 10
        while (len(got) < 2 or not rejected) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        worker.join(10)
    assert [(name, action) for name, _, action, _ in got] == [("dvd", 0), (None, 7)]
    assert got[1][1] == (2, 0, 1, 0, None)
    assert any("nosuchthing" in r for r in rejected)
    assert world.yarp("name", "query", "/gtest/tui:i").returncode != 0   # closed: unregistered


def test_the_docs_cpp_rpc_client_compiles_against_yarp_and_reads_the_reply(world, bundled, tmp_path):
    """docs/yarp.md's C++ RpcClient, compiled against the YARP 3.5 build and run: it checks
    the schema, asks, and reads P(stable) from the reply Bottle without parsing a string."""
    import re
    import shutil
    from yarp_peer import CACHE
    src, out = CACHE / "yarp_middleware-3.5.0" / "src", CACHE / "yarp-out"
    if shutil.which("g++") is None or not (out / "lib").is_dir():
        pytest.skip("no g++ or no YARP build tree to compile the C++ client against")
    doc = (Path(__file__).resolve().parents[2] / "docs" / "yarp.md").read_text()
    code = re.search(r"```cpp\n(.*?)```", doc, re.S).group(1)
    (tmp_path / "ask.cpp").write_text(code.replace('"/graspaff/rpc"', f'"{bundled.names["rpc"]}"'))
    inc = [f"-I{p}" for p in (src / "libYARP_os/src", src / "libYARP_conf/src", src / "libYARP_init/src",
                              out / "src/libYARP_conf/src", out / "src/libYARP_os/src",
                              out / "src/libYARP_init/src")]
    build = subprocess.run(["g++", "-std=c++17", "-O1", str(tmp_path / "ask.cpp"), *inc,
                            f"-L{out / 'lib'}", "-lYARP_os", "-lYARP_init",
                            f"-Wl,-rpath,{out / 'lib'}", "-o", str(tmp_path / "ask")],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    run = subprocess.run([str(tmp_path / "ask")], env=world.env, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    p = load_table(bundled.source.path).stability("dvd", (0, 0)).probs[0]   # stable
    assert f"P(stable) = {p:.3f}" in run.stdout


@pytest.mark.parametrize("args, says", [
    (["--yarp", "graspaff"], "a YARP port name starts with '/'"),
    (["--yarp", "/g", "--yarp-server", "nohost"], "--yarp-server 'nohost': allowed HOST:PORT"),
    (["--tcp", "127.0.0.1:0", "--yarp-server", "127.0.0.1:10000"], "--yarp-server needs --yarp NAME"),
])
def test_bad_yarp_options_are_one_line(args, says):
    out = subprocess.run([sys.executable, "-m", "graspaff", "serve", *args, "--duration", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if " INFO " not in line]
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in out.stderr, out.stderr


def test_yarp_read_with_the_tables_port_as_its_source(world, bundled):
    """``yarp read /me NAME/tables:o`` connects itself and gets the current identity."""
    r = world.popen("read", "/gtest/reader3", bundled.names["tables"], stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT)
    try:
        line = ""
        deadline = time.monotonic() + 20
        while not line.startswith("table ") and time.monotonic() < deadline:
            line = r.stdout.readline()
            if not line and r.poll() is not None:
                break
    finally:
        _end(r)
    assert line.startswith("table (q info)"), line
