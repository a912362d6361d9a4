"""A client written from grasp.dbc alone (cantools + the virtual bus) against the bridge.

The client below knows nothing of graspaff's codec: message names, signal names, value
tables (catalog objects, state names) and scalings all come from the DBC file. Its answers
must equal the runtime's in-process answers for every catalog object and every action.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings

cantools = pytest.importorskip("cantools")
can = pytest.importorskip("can")

from graspaff.runtime.protocol import codec as P  # noqa: E402
from graspaff.runtime.transport.can_bridge import BridgeThread  # noqa: E402
from graspaff.runtime.protocol.dbc import render_dbc, shipped_dbc_path  # noqa: E402
from graspaff.runtime.protocol.codec import Layout, Status, message_specs, signal_values, unpack  # noqa: E402

from proto_support import synthetic_table, unique_channel  # noqa: E402
from test_protocol import requests, responses  # noqa: E402

L = Layout.default()
HALF_UNIT = 0.5 / 65535 + 1e-12
DB = cantools.database.load_file(str(shipped_dbc_path()))


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(shipped_dbc_path()))


def test_shipped_dbc_is_the_rendering_of_the_message_table():
    assert shipped_dbc_path().read_text() == render_dbc(), \
        "grasp.dbc is stale: python -m graspaff.runtime.protocol.dbc -o runtime/grasp.dbc"


def test_dbc_lists_every_message_once(db):
    specs = message_specs(L)
    assert sorted(m.frame_id for m in db.messages) == sorted(0x600 + o for o in specs)
    for m in db.messages:
        spec = specs[m.frame_id - 0x600]
        assert m.name == spec.name and m.length == 8
        names = []
        for f in spec.fields:   # a field of flags is one signal per flag
            names += [p[0] for p in f.parts] if f.parts else [f.name]
        assert sorted(s.name for s in m.signals) == sorted(names)


@settings(max_examples=400, deadline=None)
@given(responses)
def test_cantools_decodes_responses_like_the_codec(resp):
    db = DB
    off, data = P.encode_response(resp, L)
    got = db.decode_message(0x600 + off, data, decode_choices=False, scaling=False)
    spec = message_specs(L)[off]
    want = unpack(spec, data)
    if any(f.kind == "mux" for f in spec.fields):  # only the frame's own signals are present
        want = {f.name: want[f.name] for f in spec.fields if f.mux in (None, resp.index)}
    assert got == signal_values(spec, want)


@pytest.mark.parametrize("name", ["STABILITY_RESP", "PEA_RESP", "BEST_RESP", "ANNOUNCE_ACK", "PDA_RESP"])
def test_cantools_decodes_the_status_flags_as_separate_signals(db, name):
    msg = db.get_message_by_name(name)
    for status in range(256 if name != "PDA_RESP" else 16):
        data = bytearray(8)
        data[1] = status
        got = msg.decode(bytes(data), decode_choices=False)
        # the reference: the flag enum's bits, independently of the DBC renderer
        for flag in Status:
            assert got[flag.name] == bool(status & flag), (name, status, flag)
        if name != "PDA_RESP":
            assert got["generation"] == status >> 4


def test_cantools_decodes_both_info_frames(db):
    ident = P.InfoIdentity(seq=7, flags=0b01, schema_digest=bytes.fromhex("407a7688"),
                           table_digest=bytes.fromhex("abcd"))
    info = P.InfoResponse(seq=7, format_version=1, n_networks=5, default_network=3, built_at=1765584000)
    d0 = db.decode_message(0x614, P.encode_response(info, L)[1], decode_choices=False)
    d1 = db.decode_message(0x614, P.encode_response(ident, L)[1], decode_choices=False)
    assert d0 == {"seq": 7, "frame_index": 0, "format_version": 1, "n_networks": 5,
                  "default_network": 3, "built_at": 1765584000}
    assert d1 == {"seq": 7, "frame_index": 1, "INTERVALS": 1, "IN_PROCESS_ONLY": 0,
                  "NEXT_TRIAL": 0,
                  "schema_digest": 0x88767A40, "table_digest": 0xCDAB}


def test_dbc_comment_names_the_schema_and_its_digest(db):
    text = shipped_dbc_path().read_text()
    assert f"schema grasp sha256 {L.schema_sha256}," in text
    assert "0x88767A40" in text and L.schema_sha256.startswith("407a7688")


@settings(max_examples=400, deadline=None)
@given(requests)
def test_cantools_encodes_requests_like_the_codec(req):
    db = DB
    off, data = P.encode_request(req, L)
    msg = db.get_message_by_frame_id(0x600 + off)
    values = msg.decode(data, decode_choices=False, scaling=False)
    assert msg.encode(values, scaling=False) == data


# --- the DBC-only client ---------------------------------------------------------------------------

class DbcClient:
    """Everything from the DBC: names, value tables, scaling. Sequence numbers to match."""

    def __init__(self, db, bus):
        self.db, self.bus, self.seq = db, bus, 0
        req = db.get_message_by_name("STABILITY_REQ")
        self.features = [s.name for s in req.signals[3:8]]
        self.actions = [s.name for s in req.signals[8:]]
        self.objects = {str(v): k for k, v in req.get_signal_by_name("object").choices.items() if k != 255}

    def _ask(self, name: str, signals: dict, n_frames: int = 1) -> list[dict]:
        self.seq = (self.seq + 1) % 256
        msg = self.db.get_message_by_name(name)
        data = msg.encode({"seq": self.seq, **signals}, strict=True)
        self.bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))
        out = []
        while len(out) < n_frames:
            m = self.bus.recv(timeout=3.0)
            assert m is not None, f"no answer to {name}"
            if m.arbitration_id < 0x610:
                continue
            dec = self.db.decode_message(m.arbitration_id, m.data)
            assert dec["seq"] == self.seq
            assert self.db.get_message_by_frame_id(m.arbitration_id).name != "ERROR", dec
            out.append(dec)
        return out

    def _obj(self, obj: str) -> dict:
        return {"network": "default", "object": obj, **{f: "unknown" for f in self.features}}

    def stability(self, obj: str, action: dict) -> dict:
        return self._ask("STABILITY_REQ", {**self._obj(obj), **action})[0]

    def stability_by_features(self, features: dict, action: dict) -> dict:
        return self._ask("STABILITY_REQ", {"network": "default", "object": "by_features",
                                           **features, **action})[0]

    def pda(self, obj: str) -> dict:
        frames = self._ask("PDA_REQ", self._obj(obj), n_frames=3)
        merged = {}
        for f in frames:
            merged.update({k: v for k, v in f.items() if k.startswith("P_")})
        return merged

    def pea(self, obj: str) -> dict:
        return self._ask("PEA_REQ", self._obj(obj))[0]

    def best(self, obj: str) -> dict:
        return self._ask("BEST_REQ", self._obj(obj))[0]


def _tables():
    from graspaff.runtime.table.lookup import default_table_path, load_table
    out = [pytest.param(lambda: synthetic_table(seed=7), id="synthetic")]
    if Path(default_table_path()).exists():
        out.append(pytest.param(lambda: load_table(default_table_path()), id="shipped"))
    return out


@pytest.mark.parametrize("make_table", _tables())
def test_dbc_client_gets_the_runtime_answers_for_every_object_and_action(db, make_table):
    table = make_table()
    ch = unique_channel()
    server_bus = can.Bus(interface="virtual", channel=ch)
    client_bus = can.Bus(interface="virtual", channel=ch)
    serving = BridgeThread(server_bus, table, poll_interval=0.02).start()
    try:
        cl = DbcClient(db, client_bus)
        states = {s.name: s.choices for s in db.get_message_by_name("STABILITY_REQ").signals}
        goal = [s.name for s in sorted(db.get_message_by_name("STABILITY_RESP").signals,
                                       key=lambda s: s.start) if s.name.startswith("P_")]
        # action index -> name from the value table of PEA_RESP.action; PDA signals are P_<name>
        act_choices = db.get_message_by_name("PEA_RESP").get_signal_by_name("action").choices
        pda_names = ["P_" + str(act_choices[k]) for k in sorted(act_choices)]
        assert sorted(cl.objects) == sorted(table.schema.catalog)
        n_actions = 0
        for obj, codes in table.schema.catalog.items():
            # every action: the product of the action signals' named states (not "unknown")
            grid = [[(a, str(v)) for k, v in sorted(states[a].items()) if str(v) != "unknown"]
                    for a in cl.actions]
            actions = [dict(x) for x in __import__("itertools").product(*grid)]
            n_actions = len(actions)
            for k, action in enumerate(actions):
                ans = cl.stability(obj, action)
                want = table.stability(obj, {a: v for a, v in action.items()})
                assert all(abs(ans[g] - p) <= HALF_UNIT for g, p in zip(goal, want.probs)), (obj, action)
                # the flags are signals of their own: no masking in a DBC-only client
                assert (ans["NOVEL"], ans["MARGINAL"], ans["DEFAULT_NETWORK"]) == (want.novel, 0, 1)
            feats = {f: str(states[f][c]) for f, c in zip(cl.features, codes)}
            ans = cl.stability_by_features(feats, actions[-1])
            want = table.stability(obj, {a: v for a, v in actions[-1].items()})
            assert all(abs(ans[g] - p) <= HALF_UNIT for g, p in zip(goal, want.probs))
            pda = cl.pda(obj)
            assert all(abs(pda[n] - p) <= HALF_UNIT for n, p in zip(pda_names, table.pda(obj)))
            pea, (pa, pp) = cl.pea(obj), table.pea(obj)
            assert str(pea["action"]) == pda_names[pa][2:] and abs(pea["probability"] - pp) <= HALF_UNIT
            best, (ba, bp) = cl.best(obj), table.best_action(obj)
            assert str(best["action"]) == pda_names[ba][2:] and abs(best["probability"] - bp) <= HALF_UNIT
            assert table.action_label(ba) == f"{best['grasp']}/{best['probe']}"
        assert n_actions == table.n_actions
    finally:
        serving.stop(5)
        server_bus.shutdown()
        client_bus.shutdown()


def test_dbc_renders_for_another_schema_and_base_id():
    from graspaff.schema import parse_schema
    text = """
[schema]
name = "cups"
[goal]
variable = "outcome"
[[variable]]
name = "size"
role = "object"
states = ["s", "m", "l"]
[[variable]]
name = "grip"
role = "action"
states = ["a", "b", "c"]
[[variable]]
name = "wrist"
role = "action"
states = ["x", "y"]
[[variable]]
name = "outcome"
role = "effect"
states = ["ok", "slip", "drop", "crush", "spill"]
[objects]
mug = [2]
"""
    lay = Layout.from_schema(parse_schema(text))
    db = cantools.database.load_string(render_dbc(lay, 0x100), database_format="dbc")
    assert {m.frame_id for m in db.messages} == {0x100 + o for o in message_specs(lay)}
    resp = db.get_message_by_name("STABILITY_RESP")
    assert [s.length for s in sorted(resp.signals, key=lambda s: s.start)][6:] == [8] * 5  # u8 beyond 3 states
    pda = db.get_message_by_name("PDA_RESP")
    assert pda.is_multiplexed() and len([s for s in pda.signals if s.name.startswith("P_")]) == 6
    off, data = P.encode_response(P.PdaFrame(seq=9, index=1, flags=0, values=(1, 2, 3)), lay)
    assert db.decode_message(0x100 + off, data, scaling=False) == {
        "seq": 9, "NOVEL": 0, "MARGINAL": 0, "TIE": 0, "DEFAULT_NETWORK": 0, "frame_index": 1,
        "P_b_y": 1, "P_c_x": 2, "P_c_y": 3}
    assert f"schema cups sha256 {lay.schema_sha256}," in render_dbc(lay, 0x100)
    with pytest.raises(ValueError):
        render_dbc(lay, 0x7F0)
