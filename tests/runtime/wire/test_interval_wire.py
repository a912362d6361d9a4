"""INTERVAL (0x06) end to end: the credible interval and support of a stability question,
over the codec, the CAN bridge (virtual bus), TCP and JSON lines; an unknown message for a
table that stores no intervals (as on a controller built from it)."""

from __future__ import annotations

import json
import socket

import pytest

from graspaff.runtime import load_table
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.responder import Responder, layout_of_table
from graspaff.runtime.table.lookup import default_table_path


@pytest.fixture(scope="module")
def table():
    return load_table(default_table_path())


def _frame(seq, net, obj, feats, acts):
    nibbles = list(feats) + list(acts)
    word = seq | net << 8 | obj << 16
    for k, c in enumerate(nibbles):
        word |= c << (24 + 4 * k)
    return word.to_bytes(8, "little")


def test_interval_frames_answer_from_the_table(table):
    r = Responder(table)
    layout = layout_of_table(table)
    assert layout.intervals
    dvd = layout.catalog_id("dvd")
    o, a = table.object_index("dvd"), table.action_index(2)
    (off, data), = r.handle(P.INTERVAL, _frame(0x21, 0xFF, dvd, [0xF] * 5, [1, 0]))
    assert off == P.INTERVAL + P.RESPONSE_OFFSET
    resp = P.decode_response(off, data, layout)
    lo, hi = table.interval_raw(o, a, table.default_network)
    assert (resp.seq, resp.lo, resp.hi) == (0x21, lo, hi)
    assert resp.support == table.support_raw(o, a, table.default_network)
    assert resp.status & 0x0F == int(P.Status.DEFAULT_NETWORK)
    # unknown color and probe: MARGINAL, and the marginal's own interval
    (off, data), = r.handle(P.INTERVAL, _frame(1, 2, 0xFF, [1, 0, 1, 0, 0xF], [2, 0xF]))
    resp = P.decode_response(off, data, layout)
    o2, a2 = table.object_index([1, 0, 1, 0, None]), table.action_index([2, None])
    assert (resp.lo, resp.hi) == table.interval_raw(o2, a2, 2)
    assert resp.status & int(P.Status.MARGINAL)


def test_a_table_without_intervals_refuses_interval_as_unknown(table):
    from graspaff.compiler import tabulate as B
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",), intervals=False), write=False)
    r = Responder(result.table)
    (off, data), = r.handle(P.INTERVAL, _frame(5, 0xFF, 0, [0xF] * 5, [0, 0]))
    err = P.decode_response(off, data, layout_of_table(result.table))
    assert off == P.ERROR and err.code is P.ErrorCode.UNKNOWN_MESSAGE and err.request == P.INTERVAL


def test_interval_over_can_and_json(table):
    can = pytest.importorskip("can")
    from graspaff.runtime.transport.can_bridge import BridgeThread
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    server_bus = can.Bus(interface="virtual", channel="iv-test")
    bridge = BridgeThread(server_bus, table).start()
    try:
        with can.Bus(interface="virtual", channel="iv-test") as bus:
            bus.send(can.Message(arbitration_id=0x606, is_extended_id=False,
                                 data=_frame(9, 0xFF, 8, [0xF] * 5, [0, 0])))
            msg = bus.recv(timeout=5.0)
            while msg is not None and msg.arbitration_id != 0x616:
                msg = bus.recv(timeout=5.0)
            assert msg is not None, "no INTERVAL_RESP on the bus"
            resp = P.decode_response(0x16, bytes(msg.data), layout_of_table(table))
            assert (resp.lo, resp.hi) == table.interval_raw(table.object_index("dvd"), 0, 0)
    finally:
        bridge.stop()
        server_bus.shutdown()
    srv = ServerThread(SocketServer(table, ServerConfig(tcp_port=0, udp_port=0))).start()
    try:
        with socket.create_connection(srv.server.tcp_address, timeout=5) as s:
            s.sendall(b'{"q":"interval","object":"dvd","grasp":"large-power","probe":"rotate","id":3}\n')
            line = s.makefile().readline()
        got = json.loads(line)
        lo, hi = table.interval("dvd", 0)
        assert got["ok"] and got["id"] == 3 and abs(got["lo"] - lo) < 1e-4 and abs(got["hi"] - hi) < 1e-4
        assert got["support"] == table.support("dvd", 0)
    finally:
        srv.stop()
