"""NEXT (0x07) and NEXT_SET (0x08) end to end: the stored next-trial choice over the codec,
the fast path against the reference responder, the CAN bridge (virtual bus), TCP, UDP and
JSON lines, the DBC through cantools, and refusals; on the grasp table and on a schema that
declares its actions before its objects (12 actions, 3 effects, the goal under an effect)."""

from __future__ import annotations

import json
import random
import socket

import numpy as np
import pytest

from graspaff.runtime import load_table
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.responder import Responder, layout_of_table
from graspaff.runtime.table.lookup import default_table_path

from next_support import stir_table


@pytest.fixture(scope="module")
def table():
    return load_table(default_table_path())


@pytest.fixture(scope="module")
def stir():
    return stir_table()


def _next_frame(layout, seq, net, obj, feats, mode):
    word = seq | net << 8 | obj << 16 | mode << 60
    for k, c in enumerate(feats):
        word |= c << (24 + 4 * k)
    return word.to_bytes(8, "little")


def _all_next_frames(table, layout, rng, n_random=300):
    """Every catalog object × mode × network, and random feature frames (unknowns too)."""
    frames = []
    nets = list(range(len(table.networks))) + [0xFF]
    for net in nets:
        for oid in range(len(layout.catalog)):
            for mode in range(3):
                frames.append(_next_frame(layout, oid, net, oid, [0xF] * len(layout.object_names), mode))
    for _ in range(n_random):
        feats = [rng.choice(list(range(c)) + [0xF]) for c in layout.object_cards]
        frames.append(_next_frame(layout, rng.randrange(256), rng.choice(nets), 0xFF, feats,
                                  rng.randrange(3)))
    return frames


def test_next_answers_the_stored_row(table):
    r = Responder(table)
    layout = r.layout
    assert layout.next_trial and table.has_next
    dvd = layout.catalog_id("dvd")
    o = table.object_index("dvd")
    for mode in range(3):
        (off, data), = r.handle(P.NEXT, _next_frame(layout, 0x21, 0xFF, dvd, [0xF] * 5, mode))
        resp = P.decode_response(off, data, layout)
        row = table.next_raw(o, table.default_network)[4 * mode:4 * mode + 4]
        assert off == P.NEXT + P.RESPONSE_OFFSET and isinstance(resp, P.NextResponse)
        assert (resp.seq, resp.action, resp.object_id, resp.mode) == (0x21, row[0], dvd, mode)
        assert (resp.gain, resp.score, resp.reason) == (row[2], row[1] >> 8, row[3] & 0xF)
        assert bool(resp.status & P.Status.TIE) == bool(row[3] & 0x100)
        assert resp.status & P.Status.DEFAULT_NETWORK
    # exploit is BEST's action
    (off, data), = r.handle(P.NEXT, _next_frame(layout, 1, 0, dvd, [0xF] * 5, 0))
    assert P.decode_response(off, data, layout).action == table.best_raw(o, 0)[0]
    # by features with an unknown: MARGINAL, object 0xFF echoed
    (off, data), = r.handle(P.NEXT, _next_frame(layout, 2, 1, 0xFF, [1, 0, 1, 0, 0xF], 1))
    resp = P.decode_response(off, data, layout)
    assert resp.status & P.Status.MARGINAL and resp.object_id is None
    assert resp.action == table.next_raw(table.object_index([1, 0, 1, 0, None]), 1)[4]


def test_next_set_picks_the_best_candidate(table):
    r = Responder(table, fast_path=False)
    layout = r.layout
    ids = [3, 5, 8, 20]
    mask = sum(1 << (i - 3) for i in ids)
    for mode, key in ((0, 1), (1, 1), (2, 2)):
        (off, data), = r.handle(P.NEXT_SET, P.encode_request(
            P.NextSetRequest(seq=9, mode=mode, first=3, mask=mask), layout)[1])
        resp = P.decode_response(off, data, layout)
        rows = {i: table.next_raw(table.object_index(layout.catalog[i][1]), 0)[4 * mode:4 * mode + 4]
                for i in ids}
        want = max(ids, key=lambda i: (rows[i][key], -i))
        assert off == P.NEXT_SET + P.RESPONSE_OFFSET and resp.object_id == want
        assert resp.action == rows[want][0] and resp.gain == rows[want][2]


def test_next_refusals_name_the_field(table):
    r = Responder(table)
    layout = r.layout
    spec = P.message_specs(layout)[P.NEXT]
    (off, data), = r.handle(P.NEXT, _next_frame(layout, 4, 0xFF, 8, [0xF] * 5, 3))
    err = P.decode_response(off, data, layout)
    assert (err.code, err.request, err.field, err.value) == (
        P.ErrorCode.VALUE_OUT_OF_RANGE, P.NEXT, spec.field_index("mode"), 3)
    set_spec = P.message_specs(layout)[P.NEXT_SET]
    (off, data), = r.handle(P.NEXT_SET, bytes([5, 0xFF, 0, 0, 0, 0, 0, 0]))
    err = P.decode_response(off, data, layout)
    assert (err.code, err.field, err.value) == (P.ErrorCode.VALUE_OUT_OF_RANGE,
                                                set_spec.field_index("mask"), 0)
    (off, data), = r.handle(P.NEXT_SET, bytes([6, 0xFF, 0, 18, 0b1001, 0, 0, 0]))   # 18, 21
    err = P.decode_response(off, data, layout)
    assert (err.code, err.field, err.value) == (P.ErrorCode.UNKNOWN_OBJECT,
                                                set_spec.field_index("mask"), 21)
    (off, data), = r.handle(P.NEXT, _next_frame(layout, 7, 9, 8, [0xF] * 5, 0))
    err = P.decode_response(off, data, layout)
    assert (err.code, err.field, err.value) == (P.ErrorCode.UNKNOWN_NETWORK, 1, 9)


def test_a_table_without_the_block_refuses_next_as_unknown():
    from graspaff.compiler import tabulate as B
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",), intervals=False,
                                                    next_trial=False), write=False)
    assert not result.table.has_next
    r = Responder(result.table)
    for off in (P.NEXT, P.NEXT_SET):
        (o, data), = r.handle(off, bytes([5, 0xFF, 0, 0xFF, 0xFF, 0x0F, 0, 0]))
        err = P.decode_response(o, data, layout_of_table(result.table))
        assert o == P.ERROR and err.code is P.ErrorCode.UNKNOWN_MESSAGE and err.request == off


@pytest.mark.parametrize("which", ["grasp", "stir"])
def test_fast_path_equals_the_reference_on_every_next_frame(which, table, stir):
    t = table if which == "grasp" else stir[0].table
    fast, ref = Responder(t), Responder(t, fast_path=False, cache_size=0)
    layout = fast.layout
    assert fast._now()[3] is not None and P.NEXT in fast._now()[3].handles
    rng = random.Random(7)
    frames = _all_next_frames(t, layout, rng)
    for pl in frames:
        assert fast.handle(P.NEXT, pl) == ref.handle(P.NEXT, pl), pl.hex()
    assert fast.counts["NextRequest"] == len(frames)     # all answered by the fast path
    for _ in range(500):                                 # random bytes: errors agree too
        pl = bytes(rng.randrange(256) for _ in range(8))
        assert fast.handle(P.NEXT, pl) == ref.handle(P.NEXT, pl), pl.hex()


def test_stir_next_answers_over_json(stir):
    from graspaff.runtime.protocol.jsonlines import handle_json_line
    t = stir[0].table
    r = Responder(t)
    got = json.loads(handle_json_line(b'{"q":"next","object":"jar","mode":"explore","id":1}', r))
    row = t.next_raw(t.object_index("jar"), t.default_network)
    layout = r.layout
    assert got["ok"] and got["id"] == 1 and got["index"] == row[4] and got["object"] == "jar"
    assert got["action"] == layout.action_name(row[4]) and got["gain_bits"] == row[6] / 10000
    assert layout.n_actions == 12
    got = json.loads(handle_json_line(b'{"q":"next","object":["glass","pot"],"mode":"mix"}', r))
    assert got["ok"] and got["object"] in ("glass", "pot")
    got = json.loads(handle_json_line(b'{"q":"next","object":"jar","mode":"wild"}', r))
    assert got == {"ok": False, "error": "value_out_of_range",
                   "message": "mode = 'wild'; allowed: exploit, explore, mix"}


def test_next_over_can_tcp_udp_and_json_lines(table):
    can = pytest.importorskip("can")
    from graspaff.runtime.transport.can_bridge import BridgeThread
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    layout = layout_of_table(table)
    ref = Responder(table, fast_path=False)
    req = _next_frame(layout, 9, 0xFF, 8, [0xF] * 5, 1)
    (want_off, want), = ref.handle(P.NEXT, req)
    server_bus = can.Bus(interface="virtual", channel="next-test")
    bridge = BridgeThread(server_bus, table).start()
    try:
        with can.Bus(interface="virtual", channel="next-test") as bus:
            bus.send(can.Message(arbitration_id=0x607, is_extended_id=False, data=req))
            msg = bus.recv(timeout=5.0)
            while msg is not None and msg.arbitration_id != 0x617:
                msg = bus.recv(timeout=5.0)
            assert msg is not None, "no NEXT_RESP on the bus"
            assert bytes(msg.data) == want
    finally:
        bridge.stop()
        server_bus.shutdown()
    srv = ServerThread(SocketServer(table, ServerConfig(tcp_port=0, udp_port=0))).start()
    try:
        with socket.create_connection(srv.server.tcp_address, timeout=5) as s:
            s.sendall(P.stream_frame(P.NEXT, req))
            got = b""
            while len(got) < 10:
                got += s.recv(64)
        assert got == bytes((9, want_off)) + want
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
            u.settimeout(5)
            u.sendto(bytes((P.NEXT,)) + req, srv.server.udp_address)
            assert u.recv(64) == bytes((want_off,)) + want
        from graspaff.runtime.transport.client import TcpClient, UdpClient
        for cls, addr in ((TcpClient, srv.server.tcp_address), (UdpClient, srv.server.udp_address)):
            with cls(*addr, layout) as c:               # the reference clients, schema checked
                ans = c.ask(P.NextRequest(seq=0, object_id=8, mode=1))
                assert ans.error is None and ans.responses[0] == P.decode_response(want_off, want, layout).__class__(
                    **{**P.decode_response(want_off, want, layout).__dict__, "seq": ans.responses[0].seq})
        with socket.create_connection(srv.server.tcp_address, timeout=5) as s:
            s.sendall(b'{"q":"next","object":"dvd","mode":"explore","id":3}\n')
            line = s.makefile().readline()
        got = json.loads(line)
        resp = P.decode_response(want_off, want, layout)
        assert got["ok"] and got["index"] == resp.action and got["gain_bits"] == resp.gain_bits
    finally:
        srv.stop()


def test_cantools_decodes_next(table):
    cantools = pytest.importorskip("cantools")
    from graspaff.runtime.protocol.dbc import render_dbc
    layout = layout_of_table(table)
    db = cantools.database.load_string(render_dbc(layout), database_format="dbc")
    req = _next_frame(layout, 0x31, 0xFF, 8, [0xF] * 5, 2)
    assert db.decode_message(0x607, req, decode_choices=False) == {
        "seq": 0x31, "network": 0xFF, "object": 8, "shape": 15, "height": 15, "rigidity": 15,
        "texture": 15, "color": 15, "mode": 2}
    (off, data), = Responder(table).handle(P.NEXT, req)
    resp = P.decode_response(off, data, layout)
    d = db.decode_message(0x600 + off, data, decode_choices=False, scaling=False)
    assert (d["seq"], d["action"], d["object"], d["reason"], d["mode"], d["gain"], d["score"]) == (
        0x31, resp.action, 8, resp.reason, 2, resp.gain, resp.score)
    assert d["TIE"] == bool(resp.status & P.Status.TIE)
    s = db.decode_message(0x608, bytes([1, 0xFF, 1, 4, 0b101, 0, 0, 0]), decode_choices=False)
    assert (s["mode"], s["first"], s["mask"]) == (1, 4, 5)


def test_gain_matches_an_independent_dirichlet_formula(stir):
    """The compiler's gain (scipy digamma, variable elimination) against the TUI's stdlib
    formula on the CPT rows, summed by brute force over the effects' parents."""
    from itertools import product

    from graspaff.compiler.infer.inference import joint
    from graspaff.compiler.infer.choice.next_trial import gain_compact
    from graspaff.tui.suggest import expected_information_gain
    net = stir[1]["true"]
    sch = net.schema
    comp = gain_compact(net)
    full = joint(net)                  # P(all variables), schema order
    q = list(sch.object_vars) + list(sch.action_vars)
    rng = np.random.default_rng(0)
    for _ in range(6):
        point = [int(rng.integers(0, sch.cards[v] + 1)) for v in q]    # unknown = card
        sel = [slice(None)] * sch.n
        for v, c in zip(q, point):
            if c < sch.cards[v]:
                sel[v] = slice(c, c + 1)
        cond = full[tuple(sel)]
        cond = cond / cond.sum()
        want = 0.0
        for e in (5, 6):                # splash and mixed (noise is no ancestor of the goal)
            pa = net.parents[e]
            marg = cond.sum(axis=tuple(v for v in range(sch.n) if v not in pa))
            for cfg in product(*(range(cond.shape[p]) for p in pa)):
                post = net.posteriors[e][tuple(
                    cfg[k] if sel[p] == slice(None) else point[q.index(p)]
                    for k, p in enumerate(pa))]
                w = marg[tuple(cfg)] if marg.ndim else float(marg)
                want += w * expected_information_gain(list(post)) / np.log(2)
        got = float(comp.at(point)[0])
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), point


def test_protocol_md_next_examples_are_the_shipped_tables_answers(table):
    """The worked NEXT examples are not illustrative: they are what the shipped table says."""
    import re
    from pathlib import Path
    text = (Path(P.__file__).parents[1] / "PROTOCOL.md").read_text()
    frames = re.findall(r"^\s*(0x6[0-9A-F]{2})\s+((?:[0-9A-F]{2} ){7}[0-9A-F]{2})", text, re.M)
    r = Responder(table)
    pairs = [(int(a, 16) - 0x600, bytes.fromhex(x), int(b, 16) - 0x600, bytes.fromhex(y))
             for (a, x), (b, y) in zip(frames, frames[1:]) if a in ("0x607", "0x608")]
    assert len(pairs) == 3
    for off, req, want_off, want in pairs:
        assert r.handle(off, req) == [(want_off, want)]


def test_a_goal_without_parents_still_gets_a_choice(stir):
    """No axes for the answers at all, yet the choice differs by object: the value keeps the
    features along which the balanced share and the structure evidence vary (a DAG without
    parents does not make every object look learned), within the size budget."""
    from graspaff.compiler.tabulate import build_table, network_arrays
    from graspaff.compiler.infer.choice.trial_table import value_compact
    from graspaff.compiler.learn.params import fit_network
    data = stir[2]
    net = fit_network(data, ((),) * data.schema.n, name="empty", method="en")
    arr = network_arrays("empty", net, data)
    assert arr.settings["next"]["choice"] == "loss"
    res = build_table(data, [arr], default="empty", seed=0, params={}, built_at=0)
    t = res.table
    rows = {t.next_raw(o, 0) for o in range(t.n_object_points)}
    n_obj = len(data.schema.object_vars)
    value = value_compact(net, data.values)
    assert t.block_axes("stability") == ()
    assert [a for a in value.axes if a < n_obj] == list(range(n_obj))   # every feature kept
    assert len(rows) > 1 and all(r[4] < data.schema.n_actions() for r in rows)


def test_an_announcement_says_when_the_robot_chose_the_trial_by_next(table):
    """ANNOUNCE byte 1 (reserved before, so 0 = the old meaning): the trial came from NEXT;
    the TUI's trial panel shows the mode and the reason."""
    from graspaff.tui.link import announced_reason
    layout = layout_of_table(table)
    chosen = P.CHOSEN_BY_NEXT | 1 << 4 | 1                 # explore, never tried
    off, data = P.encode_request(P.Announce(seq=5, object_id=8, action=(0, 1), chosen=chosen), layout)
    assert data[1] == chosen
    ann = P.decode_request(off, data, layout)
    assert ann.next_choice == ("explore", "never_tried")
    assert announced_reason(ann) == "the robot chose it (NEXT, explore): never tried yet (seq 5)"
    plain = P.decode_request(off, data[:1] + b"\0" + data[2:], layout)
    assert plain.next_choice is None
    assert announced_reason(plain) == "announced by the robot (seq 5)"
    assert P.decode_request(off, data[:1] + b"\x87" + data[2:], layout).next_choice is None  # reason 7


def test_a_table_where_only_some_networks_store_the_choice(stir):
    """Per network: next_raw answers where the block is, names the network where it is not;
    the wire offers NEXT only when every network has it (as INTERVAL)."""
    import dataclasses

    from graspaff.compiler.tabulate import build_table, network_arrays
    from graspaff.runtime.errors import QueryError
    res, models, data = stir
    arrs = [network_arrays("k2", models["k2"], data),
            dataclasses.replace(network_arrays("true", models["true"], data), next=None)]
    t = build_table(data, arrs, default="k2", seed=0, params={}, built_at=0).table
    assert not t.has_next and not layout_of_table(t).next_trial
    o = t.object_index("jar")
    assert t.next_raw(o, 0) == res.table.next_raw(o, res.table.network_index("k2"))
    with pytest.raises(QueryError) as exc:
        t.next_raw(o, 1)
    assert exc.value.field == "network" and exc.value.allowed == "k2"
    with pytest.raises(QueryError) as exc:
        t.next_raw(t.n_object_points, 0)
    assert exc.value.field == "object"
    (off, data_), = Responder(t).handle(P.NEXT, bytes([1, 0xFF, 3, 0xFF, 0xFF, 0xFF, 0xFF, 0]))
    assert off == P.ERROR and data_[1] == P.ErrorCode.UNKNOWN_MESSAGE


@pytest.mark.parametrize("slot, value, what", [(4, 200, "names action 200"), (7, 9, "reason 9"),
                                               (3, 0x200 | 2, "reason 514")])
def test_the_loader_refuses_a_bad_next_row(slot, value, what):
    import struct

    from graspaff.runtime.errors import CorruptTableError
    from graspaff.runtime.table import format as fmt
    from graspaff.runtime.table.lookup import loads_table
    payload = dict(fmt.decode_table(default_table_path().read_bytes()).payload)
    blocks = [dict(b) for b in payload["blocks"]]
    k = next(i for i, b in enumerate(blocks) if b["kind"] == "next")
    data = bytearray(blocks[k]["data"])
    struct.pack_into("<H", data, 2 * slot, value)
    blocks[k]["data"] = bytes(data)
    payload["blocks"] = blocks
    with pytest.raises(CorruptTableError, match=what):
        loads_table(fmt.encode_table(payload))
