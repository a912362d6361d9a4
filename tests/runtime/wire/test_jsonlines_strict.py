"""Strict JSON lines (issue 23): every case RFC 8259 or the protocol refuses gets its
documented error (runtime/PROTOCOL.md, "JSON lines: what is refused"), and every name
follows one case rule — for the grasp schema and for another one."""

from __future__ import annotations

import json
import socket

import pytest

from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.protocol.jsonlines import handle_json_line, match_name
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.table.lookup import loads_table
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from helpers import schema_toml
from proto_support import synthetic_table, synthetic_table_bytes

L = Layout.default()


@pytest.fixture(scope="module")
def responder():
    return Responder(synthetic_table(seed=4))


def _ask(responder, line: bytes) -> dict:
    out = handle_json_line(line, responder)
    assert out.endswith(b"\n") and out.count(b"\n") == 1
    return json.loads(out.decode("utf-8"))   # always valid UTF-8 JSON, whatever came in


INFO = '{"q":"info","id":7}'
CASES = [
    # (line, error, a piece of the message)
    (b'{"q":"stability","q":"pda","object":"dvd"}', "bad_json", "duplicate key 'q'"),
    (b'{"q":"pda","object":{"shape":"long-wide","shape":"short-wide"}}', "bad_json", "duplicate key 'shape'"),
    (b'\xef\xbb\xbf' + INFO.encode(), "bad_encoding", "byte order mark"),
    (INFO.encode("utf-16-le"), "bad_encoding", "NUL byte at offset 1"),
    (INFO.encode("utf-16-be"), "bad_encoding", "NUL byte at offset 0"),
    (INFO.encode("utf-32"), "bad_encoding", "NUL byte"),
    ('{"q":"info","id":"caf\u00e9"}'.encode("latin-1"), "bad_encoding", "byte 0xe9 at offset 21"),
    (b'{"q":["stability"]}', "unknown_message", "'q' = ['stability']"),
    (b'{"q":{"a":1}}', "unknown_message", "allowed: stability, pda"),
    (b'{"q":7}', "unknown_message", "'q' = 7"),
    (b'{"q":null}', "unknown_message", "'q' = None"),
    (b'{"object":"dvd"}', "unknown_message", "'q' = None"),
    (b'{"q":"info","id":"\\ud800"}', "bad_json", "lone surrogate"),
    (b'{"q":"info","id":"a\\udfffb"}', "bad_json", "lone surrogate"),
    (b'{"q":"stability","object":"\\ud83d"}', "bad_json", "lone surrogate"),
    (b'{"q":"stability","object":"dvd","grasp":"large-power","Grasp":"small-power"}',
     "value_out_of_range", "'grasp' given twice ('grasp' and 'Grasp')"),
    (b'{"q":"stability","object":"dvd","grasp":" large-power"}', "value_out_of_range",
     "allowed: large-power"),
    (b'{"q":"stability","object":"dvd "}', "unknown_object", "unknown object 'dvd '"),
    (b'{"q":"info","id":NaN}', "bad_json", "NaN is not JSON"),
]


@pytest.mark.parametrize("line, error, message", CASES, ids=[c[1] + ":" + c[2][:20] for c in CASES])
def test_each_refused_case_gets_its_documented_error(responder, line, error, message):
    out = _ask(responder, line)
    assert out["ok"] is False and out["error"] == error, out
    assert message in out["message"], out
    assert "id" not in out or out["id"] == 7


def test_a_surrogate_pair_is_valid_unicode_and_echoed(responder):
    out = _ask(responder, b'{"q":"info","id":"\\ud83d\\ude00"}')
    assert out["ok"] and out["id"] == "\U0001F600"


def test_names_match_exactly_or_ignoring_case(responder):
    base = _ask(responder, b'{"q":"stability","object":"dvd","grasp":"large-power","probe":"rotate","network":"net0"}')
    other = _ask(responder, b'{"q":"STABILITY","object":"DvD","GRASP":"Large-Power","Probe":"ROTATE","network":"NET0"}')
    assert base["ok"] and other == base
    feats = _ask(responder, b'{"q":"pda","object":{"Shape":"LONG-WIDE","height":"Short"}}')
    assert feats == _ask(responder, b'{"q":"pda","object":{"shape":"long-wide","height":"short"}}')
    assert feats["ok"]


def test_match_name_prefers_the_exact_name_and_refuses_an_ambiguous_one():
    assert match_name(["A", "a"], "A") == 0 and match_name(["A", "a"], "a") == 1
    assert match_name(["Ab", "aB"], "ab") is None          # two names equal ignoring case
    assert match_name(["x", "y"], "Y") == 1
    assert match_name(["x"], ["x"]) is None and match_name(["x"], None) is None
    assert match_name(["straße"], "STRASSE") == 0          # casefold, not lower


MINI = schema_toml("mini", [
    ("size", "object", ["Small", "large"]), ("weight", "object", ["light", "heavy"]),
    ("grip", "action", ["pinch", "wrap", "Hook"]), ("held", "effect", ["yes", "slips", "no"])],
    objects={"Block": [1, 2], "ball": [2, 1]})


def test_the_case_rule_holds_for_another_schema():
    from graspaff.schema import parse_schema
    table = loads_table(synthetic_table_bytes(seed=2, schema=parse_schema(MINI, source="mini.toml")))
    r = Responder(table)
    exact = _ask(r, b'{"q":"stability","object":"Block","grip":"Hook"}')
    folded = _ask(r, b'{"q":"stability","object":"block","GRIP":"hook"}')
    assert exact["ok"] and folded == exact
    by_features = _ask(r, b'{"q":"pea","object":{"SIZE":"small","Weight":"HEAVY"}}')
    assert by_features["ok"]
    wrong = _ask(r, b'{"q":"stability","object":"Block","grip":"hook ","id":1}')
    assert wrong["error"] == "value_out_of_range" and "pinch, wrap, Hook" in wrong["message"]


def test_a_connection_starting_with_a_bom_is_json_and_refused_then_served(responder):
    s = ServerThread(SocketServer(synthetic_table(seed=4), ServerConfig(tcp_port=0, udp_port=0))).start()
    try:
        with socket.create_connection(s.server.tcp_address, timeout=5) as c:
            c.sendall(b'\xef\xbb\xbf{"q":"info"}\n{"q":"info","id":2}\n')
            buf = b""
            while buf.count(b"\n") < 2:
                buf += c.recv(65536)
        first, second = (json.loads(x) for x in buf.splitlines())
        assert first["error"] == "bad_encoding" and second["ok"] and second["id"] == 2
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:   # a datagram too
            u.settimeout(5)
            u.sendto(b'\xef\xbb\xbf{"q":"info"}', s.server.udp_address)
            assert json.loads(u.recvfrom(4096)[0])["error"] == "bad_encoding"
    finally:
        s.stop()
