"""``graspaff client next`` / ``next-set`` over TCP, UDP and CAN, and ``query --next``:
the answer the command prints is the stored next-trial row read directly from the table
(``next_raw``) and, for a set, the brute-force best over the candidates — on the shipped
grasp table and on an own schema that declares its actions before its objects (stir)."""

from __future__ import annotations

import re
import threading

import pytest

from graspaff.cli import main
from graspaff.runtime import load_table
from graspaff.runtime.protocol.wire import NEXT_MODES, NEXT_REASONS
from graspaff.runtime.table.lookup import default_table_path
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from helpers import schema_toml
from next_support import STIR_OBJECTS, STIR_VARS, stir_table
from proto_support import unique_channel


@pytest.fixture(scope="module")
def grasp():
    return load_table(default_table_path()), None


@pytest.fixture(scope="module")
def stir(tmp_path_factory):
    d = tmp_path_factory.mktemp("stir")
    blob, _, _ = stir_table()
    (d / "stir.msgpack").write_bytes(blob.data)
    (d / "stir.toml").write_text(schema_toml("stir", STIR_VARS, goal="mixed", state="well",
                                             weights={"well": 3, "partly": 1, "not": -2},
                                             objects=STIR_OBJECTS))
    return load_table(d / "stir.msgpack"), str(d / "stir.toml")


def _row(table, obj, mode):
    """(action, reason name, score u16, gain) of ``mode`` stored for catalog object ``obj``."""
    row = table.next_raw(table.object_index(obj), table.default_network)
    a, score, gain, reason = row[4 * mode: 4 * mode + 4]
    return a, dict(NEXT_REASONS)[reason & 0xFF], score, gain


def _expect_set(table, names, mode):
    """The brute-force NEXT_SET winner over catalog ``names`` (at most 32, one frame;
    catalog order, lowest id on ties): the largest u16 score, or for mix the largest gain."""
    catalog = list(table.schema.catalog)          # catalog ids are the schema's order
    best = None
    for name in sorted(names, key=catalog.index):
        a, reason, score, gain = _row(table, name, mode)
        key = gain if mode == 2 else score
        if best is None or key > best[0]:
            best = (key, name, a, reason)
    return best[1:]


class _Servers:
    """The socket server (TCP + UDP) and a CAN bridge on a virtual bus, in this process
    (python-can's virtual bus reaches only the process that opened it)."""

    def __init__(self, table):
        import can
        from graspaff.runtime.transport.can_bridge import BridgeThread
        self.sock = ServerThread(SocketServer(table, ServerConfig(tcp_port=0, udp_port=0))).start()
        self.channel = unique_channel("next-cli")
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.bridge = BridgeThread(self.bus, table).start()

    def transports(self):
        h, p = self.sock.server.tcp_address
        uh, up = self.sock.server.udp_address
        return {"tcp": ["--tcp", f"{h}:{p}"], "udp": ["--udp", f"{uh}:{up}"],
                "can": ["--can-interface", "virtual", "--can-channel", self.channel]}

    def stop(self):
        self.bridge.stop()
        self.bus.shutdown()
        self.sock.stop()


@pytest.fixture(scope="module", params=["grasp", "stir"])
def served(request):
    pytest.importorskip("can")
    table, toml = request.getfixturevalue(request.param)
    s = _Servers(table)
    yield table, toml, s.transports()
    s.stop()


def _client(capsys, transport, toml, *args):
    argv = ["client", *transport, *(["--schema", toml] if toml else []), "--timeout", "3", *args]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, (argv, out, err)
    return out.strip()


_LINE = re.compile(r"try (?P<action>\S+)(?: on (?P<object>\S+))? \((?P<mode>\w+): (?P<reason>[\w ]+)\)")


@pytest.mark.parametrize("via", ["tcp", "udp", "can"])
def test_client_asks_next_over_every_transport(served, via, capsys):
    table, toml, transports = served
    names = list(table.schema.catalog)
    for mode, mode_name in enumerate(NEXT_MODES):
        for obj in (names[0], names[-1]):
            out = _client(capsys, transports[via], toml, "--by-id", "--mode", mode_name, "next", obj)
            m = _LINE.search(out)
            assert m, out
            a, reason, _, _ = _row(table, obj, mode)
            assert (m["action"], m["object"], m["mode"], m["reason"]) == (
                table.action_label(a), obj, mode_name, reason.replace("_", " ")), out


@pytest.mark.parametrize("via", ["tcp", "udp", "can"])
def test_client_asks_next_set_over_every_transport(served, via, capsys):
    table, toml, transports = served
    names = list(table.schema.catalog)
    for mode, mode_name in enumerate(NEXT_MODES):
        for subset in (names, names[1:3]):
            args = ["--mode", mode_name, "next-set", *(subset if subset is not names else [])]
            out = _client(capsys, transports[via], toml, *args)
            m = _LINE.search(out)
            assert m, out
            obj, a, reason = _expect_set(table, subset, mode)
            assert (m["object"], m["action"], m["reason"]) == (
                obj, table.action_label(a), reason.replace("_", " ")), (args, out)


def test_next_set_over_more_than_32_objects_asks_window_by_window():
    """Candidates 0..39: two NEXT_SET frames (ids 0-31, 32-39), the winner compared across."""
    from graspaff.runtime.commands.cmd_client import next_set_requests
    import dataclasses
    from graspaff.runtime.protocol.wire import Layout
    layout = Layout.default()
    many = dataclasses.replace(layout, catalog=tuple((f"o{i}", layout.catalog[0][1])
                                                     for i in range(40)))
    reqs = next_set_requests([], many, mode=1)
    assert [(r.first, r.candidates[-1]) for r in reqs] == [(0, 31), (32, 39)]
    assert sum(len(r.candidates) for r in reqs) == 40
    from graspaff.runtime.commands.cmd_client import pick_next_set
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.transport.client import Answer

    def ans(req, obj, score, gain):
        return Answer(req, (P.NextSetResponse(seq=0, status=0, action=0, object_id=obj,
                                              reason=3, mode=1, gain=gain, score=score),))
    lo, hi = ans(reqs[0], 3, 7, 100), ans(reqs[1], 35, 9, 50)
    assert pick_next_set([lo, hi], 1) is hi                  # explore: the score byte
    assert pick_next_set([lo, hi], 2) is lo                  # mix: the gain
    assert pick_next_set([lo, ans(reqs[1], 35, 7, 100)], 1) is lo   # a tie: the lower window


def test_query_next_is_the_stored_row(grasp, capsys):
    table, _ = grasp
    for mode, mode_name in enumerate(NEXT_MODES):
        assert main(["query", "--table", str(default_table_path()), "cube", "--next", mode_name]) == 0
        out = capsys.readouterr().out
        a, reason, _, _ = _row(table, "cube", mode)
        m = _LINE.search(out)
        assert m and (m["action"], m["reason"]) == (table.action_label(a), reason.replace("_", " "))
        assert main(["query", "--table", str(default_table_path()), "--next", mode_name,
                     "--among", "all"]) == 0
        m = _LINE.search(capsys.readouterr().out)
        obj, a, _ = _expect_set(table, list(table.schema.catalog), mode)
        assert m and (m["object"], m["action"]) == (obj, table.action_label(a))


def test_next_refusals_are_one_line(served, capsys):
    table, toml, transports = served
    for args in (["next-set", "no-such-thing"], ["next"], ["next", list(table.schema.catalog)[0], "x"]):
        rc = main(["client", *transports["tcp"], *(["--schema", toml] if toml else []), *args])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, (args, err)
