"""`graspaff client` takes a number for a measured feature: it bins it with the served
table's cut points before it sends the binary frame (frames carry codes) — checked value by
value against the runtime's own binning (``Bins.code``) and an independent reference (a
linear scan), boundaries, NaN, ±inf and values outside the range included; then over a real
socket (TCP and UDP), the cut points from the server's JSON INFO, from ``--table FILE`` and
from the schema, and the refusals (one line, exit 2)."""

import json
import math

import pytest

from graspaff.cli import main
from graspaff.runtime.commands.cmd_client import Measured, build_request, measured_features
from graspaff.runtime.protocol.wire import Layout
from graspaff.runtime.table.lookup import load_table
from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

from tests.measured.schemas import GIVEN, LEARNED
from tests.measured.answer.test_query_bins import probe_values, reference_code


def _token(x: float) -> str:
    return repr(x)          # round-trips every double exactly; 'nan', 'inf', '-inf' parse


@pytest.mark.parametrize("which", ["given_table", "learned_table"])
def test_client_bins_as_the_runtime_bins(which, request):
    t = load_table(request.getfixturevalue(which)[0])
    layout = Layout.from_schema(t.schema)
    b = t.measured["height"]
    m = Measured({"height": b})
    for k, x in enumerate(probe_values(b, 20_000, seed=7)):
        tex = ("smooth", "rough", "?")[k % 3]
        unit = " mm" if k % 5 == 0 else ("mm" if k % 5 == 1 else "")
        req = build_request("stability", f"{_token(x)}{unit},{tex}", ["wrap"], layout,
                            measured=m)
        want = b.code(x)
        assert req.features[0] == want == reference_code(x, b.cuts, b.lo, b.hi), x
        # the binned frame asks the same table row as the runtime's own float path
        assert t.object_index(list(req.features)) == t.object_index([x, req.features[1]])
        by_name = build_request("stability", f"height={_token(x)},texture={tex}", ["wrap"],
                                layout, measured=m)
        assert by_name.features == req.features


def test_a_measured_feature_without_cut_points_is_refused_for_a_number(given_table):
    t = load_table(given_table[0])
    layout = Layout.from_schema(t.schema)
    m = Measured(unknown_cuts={"height": "mm"})
    from graspaff.errors import InputError
    with pytest.raises(InputError) as e:
        build_request("pda", "61.5,smooth", [], layout, measured=m)
    assert "--table FILE" in str(e.value) and "height" in str(e.value)
    # a state name needs no cut points
    assert build_request("pda", "normal,smooth", [], layout, measured=m).features == (1, 0)


class _FakeClient:
    def __init__(self, info):
        self.info = info

    def server_json_info(self):
        return self.info


def test_cut_points_come_from_table_info_or_schema(given_table, learned_table):
    from graspaff.schema import parse_schema
    lt = load_table(learned_table[0])
    layout = Layout.from_schema(lt.schema)
    info = {"sha256": bytes(lt.checksum).hex(), "measured": {n: b.to_dict() for n, b in lt.measured.items()}}
    got = measured_features(layout, parse_schema(LEARNED), None, _FakeClient(info), None)
    assert got.bins["height"] == lt.measured["height"] and got.source == "the server's INFO"
    # learned cut points and no JSON INFO (CAN, --no-json): none to bin with
    got = measured_features(layout, parse_schema(LEARNED), None, _FakeClient(None), None)
    assert not got.bins and got.unknown_cuts == {"height": "mm"}
    # given cut points: the schema's, once the schema check has passed
    gt = load_table(given_table[0])
    got = measured_features(Layout.from_schema(gt.schema), parse_schema(GIVEN), None,
                            _FakeClient(None), None)
    assert got.bins["height"].cuts == gt.measured["height"].cuts == (40.0, 80.0)
    got = measured_features(layout, None, lt, None, None, table_path="x")
    assert got.bins["height"] == lt.measured["height"]


@pytest.fixture(scope="module")
def served(learned_table, tmp_path_factory):
    """The learned table served over TCP and UDP (JSON lines on), and once with JSON off."""
    d = tmp_path_factory.mktemp("client")
    (d / "learned.toml").write_text(LEARNED)
    t = load_table(learned_table[0])
    on = ServerThread(SocketServer(t, ServerConfig(tcp_port=0, udp_port=0))).start()
    off = ServerThread(SocketServer(t, ServerConfig(tcp_port=0, udp_port=None,
                                                    json_lines=False))).start()
    yield t, str(d / "learned.toml"), on.server, off.server
    on.stop()
    off.stop()


def _ask(capsys, *argv):
    rc = main(["client", "--timeout", "3", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_client_takes_numbers_over_a_real_socket(served, learned_table, capsys):
    t, toml, on, off = served
    b = t.measured["height"]
    tcp = ["--tcp", "%s:%d" % on.tcp_address]
    udp = ["--udp", "%s:%d" % on.udp_address]
    points = [b.lo, *b.cuts, *(math.nextafter(c, -math.inf) for c in b.cuts), b.hi,
              (b.lo + b.hi) / 2, b.hi + 1.0, b.lo - 1.0, math.nan, math.inf, -math.inf]
    for x in points:
        code = reference_code(x, b.cuts, b.lo, b.hi)
        state = "?" if code is None else t.schema.states[0][code]
        for via, extra in ((tcp, ["--schema", toml]), (udp, ["--schema", toml]),
                           (tcp, ["--table", str(learned_table[0])])):
            # height=... : a bare "-1.0,rough" would read as an option (or pass "--" first)
            rc, out, err = _ask(capsys, *via, *extra, "--json", "stability",
                                f"height={_token(x)},texture=rough", "wrap")
            assert rc == 0, (x, err)
            got = json.loads(out)
            rc, out2, err = _ask(capsys, *via, *extra, "--json", "stability", f"{state},rough",
                                 "wrap")
            want = json.loads(out2)
            assert rc == 0 and got["raw"] == want["raw"], (x, got, want)
            assert got["measured"]["height"]["state"] == (None if code is None else state)
            # and the answer is the runtime's own for the float
            assert got["raw"] == list(t.stability_raw(t.object_index([x, 1]), t.action_index([1]),
                                                      t.default_network))
    rc, out, _ = _ask(capsys, *tcp, "--schema", toml, "stability", "61.5mm,rough", "wrap")
    assert rc == 0 and "measured height 61.5 mm ->" in out and "the server's INFO" in out
    rc, out, err = _ask(capsys, *tcp, "--schema", toml, "--json", "stability", "--", "-1,rough", "wrap")
    assert rc == 0 and json.loads(out)["measured"]["height"]["state"] is None, err


def test_client_refuses_bad_measured_input_in_one_line(served, given_table, capsys):
    t, toml, on, off = served
    tcp = ["--tcp", "%s:%d" % on.tcp_address]
    cases = [
        ([*tcp, "--schema", toml, "stability", "abc,rough", "wrap"], "a number in mm"),
        ([*tcp, "--schema", toml, "stability", "61.5cm,rough", "wrap"], "object.height"),
        ([*tcp, "--schema", toml, "--table", str(given_table[0]), "stability", "61.5,rough", "wrap"], "--table"),
        (["--tcp", "%s:%d" % off.tcp_address, "--schema", toml, "stability", "61.5,rough", "wrap"],
         "--table FILE"),
        ([*tcp, "--table", "/nonexistent/x.msgpack", "stability", "61.5,rough", "wrap"], "--table"),
    ]
    for argv, needle in cases:
        rc, out, err = _ask(capsys, *argv)
        assert rc == 2, (argv, out, err)
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and needle in err, (argv, err)
    # JSON off: a state name still works (no cut points needed)
    rc, out, err = _ask(capsys, "--tcp", "%s:%d" % off.tcp_address, "--schema", toml,
                        "stability", "tall,rough", "wrap")
    assert rc == 0, err
