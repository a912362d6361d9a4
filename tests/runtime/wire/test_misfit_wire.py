"""The misfit flag wherever an answer is shown: INTERVAL_RESP's status bit 2 (responder,
codec, DBC through cantools), JSON lines, the client's text, ``graspaff query`` (text and
JSON) and the TUI; on the grasp table and on a generated schema that declares an action
before its objects, built by the real ``graspaff build`` with chosen flags."""

from __future__ import annotations

import json

import pytest

from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.dbc import render_dbc
from graspaff.runtime.protocol.jsonlines import handle_json_line
from graspaff.runtime.protocol.responder import Responder, layout_of_table
from graspaff.runtime.table.lookup import default_table_path, loads_table
from graspaff.runtime.commands.answer_text import describe_answer
from graspaff.runtime.protocol.answer import Answer
from misfit_support import flagged_table, with_flags


def _frame(seq, net, obj, nibbles):
    word = seq | net << 8 | obj << 16
    for k, c in enumerate(nibbles):
        word |= c << (24 + 4 * k)
    return word.to_bytes(8, "little")


def _nibbles(t, o, a):
    return [15 if c is None else c for c in t.ext_codes(o, "object") + t.ext_codes(a, "action")]


@pytest.fixture(scope="module")
def grasp():
    """The shipped table with the dvd under action 0 flagged on the default network, and
    six seeded points on every network."""
    base = default_table_path().read_bytes()
    data, t, pts = flagged_table(base, n=6, seed=1)
    dvd = (t.object_index("dvd"), t.action_index(0))
    pts[t.default_network] = sorted(set(pts[t.default_network]) | {dvd})
    data = with_flags(base, pts)
    return data, loads_table(data), pts, dvd


def test_interval_resp_sets_misfit_exactly_at_the_flagged_entries(grasp):
    _, t, pts, dvd = grasp
    r, layout = Responder(t), layout_of_table(t)
    for net, points in pts.items():
        flagged = set(points)
        # every known action of each flagged object: flagged exactly where chosen
        for o, a in [(o, t.action_index(k)) for o, _ in points for k in range(t.n_actions)]:
            (off, data), = r.handle(P.INTERVAL, _frame(3, net, 0xFF, _nibbles(t, o, a)))
            resp = P.decode_response(off, data, layout)
            assert resp.misfit is ((o, a) in flagged) is bool(resp.status & P.MISFIT)
            assert resp.status & P.Status.MARGINAL == 0
    # the catalog path, with the default network: status 0x0C = default network | MISFIT
    (off, data), = r.handle(P.INTERVAL, _frame(4, 0xFF, layout.catalog_id("dvd"),
                                               [15] * 5 + [0, 0]))
    resp = P.decode_response(off, data, layout)
    assert resp.status & 0x0F == 0x0C and resp.misfit
    # an unknown feature: a marginal answer is never flagged
    o, a = dvd
    nib = _nibbles(t, o, a)
    nib[0] = 15
    (off, data), = r.handle(P.INTERVAL, _frame(5, 0xFF, 0xFF, nib))
    resp = P.decode_response(off, data, layout)
    assert resp.status & 0x0F == 0x0A and not resp.misfit
    # other answers keep bit 2 as TIE: STABILITY of the flagged entry has no bit 2
    (off, data), = r.handle(P.STABILITY, _frame(6, 0xFF, layout.catalog_id("dvd"),
                                                [15] * 5 + [0, 0]))
    assert P.decode_response(off, data, layout).status & 0x04 == 0


def test_cantools_names_bit_2_misfit_on_interval_resp_only(grasp):
    cantools = pytest.importorskip("cantools")
    _, t, _, _ = grasp
    layout = layout_of_table(t)
    db = cantools.database.load_string(render_dbc(layout), database_format="dbc")
    iv = db.get_message_by_name("INTERVAL_RESP")
    names = {s.name for s in iv.signals}
    assert "MISFIT" in names and "TIE" not in names
    assert "own trials" in iv.get_signal_by_name("MISFIT").comment
    assert "TIE" in {s.name for s in db.get_message_by_name("BEST_RESP").signals}
    r = Responder(t)
    for obj, want in ((layout.catalog_id("dvd"), 1), (layout.catalog_id("cup"), 0)):
        (off, data), = r.handle(P.INTERVAL, _frame(7, 0xFF, obj, [15] * 5 + [0, 0]))
        d = iv.decode(data)
        assert d["MISFIT"] == want == int(P.decode_response(off, data, layout).misfit)
        assert d["DEFAULT_NETWORK"] == 1
    assert "Offset 0x06 is INTERVAL" in render_dbc(layout)
    assert "reserved for INTERVAL" not in render_dbc(layout)


def test_the_shipped_dbc_is_the_rendered_one():
    from graspaff.runtime.protocol.dbc import shipped_dbc_path
    text = shipped_dbc_path().read_text()
    assert text == render_dbc() and "SG_ MISFIT : 10|1@1+" in text


def test_json_lines_interval_answer_has_misfit(grasp):
    _, t, _, _ = grasp
    r = Responder(t)
    got = {}
    for obj in ("dvd", "cup"):
        line = json.dumps({"q": "interval", "object": obj, "grasp": "large-power",
                           "probe": "rotate", "id": obj}).encode()
        got[obj] = json.loads(handle_json_line(line, r))
    assert got["dvd"]["misfit"] is True and got["cup"]["misfit"] is False
    assert got["dvd"]["tie"] is False and got["dvd"]["ok"] is True
    line = json.dumps({"q": "interval", "object": {"shape": "long-wide"}, "grasp": "large-power",
                       "probe": "rotate"}).encode()
    assert json.loads(handle_json_line(line, r))["misfit"] is False
    stab = json.loads(handle_json_line(b'{"q":"stability","object":"dvd","grasp":"large-power",'
                                       b'"probe":"rotate"}', r))
    assert "misfit" not in stab


def test_client_text_says_misfit(grasp):
    _, t, _, _ = grasp
    layout = layout_of_table(t)
    r = Responder(t)
    for obj, flagged in (("dvd", True), ("cup", False)):
        req = P.IntervalRequest(seq=1, network=None, object_id=layout.catalog_id(obj),
                                features=(None,) * 5, action=(0, 0))
        (off, data), = r.handle(P.INTERVAL, P.encode_request(req, layout)[1])
        text = describe_answer(Answer(req, (P.decode_response(off, data, layout),)), layout)
        assert ("MISFIT: this object's own trials with this action disagree" in text) is flagged
        assert "tie" not in text


def test_query_text_and_json(grasp, tmp_path, capsys):
    from graspaff.cli import main
    data, t, _, _ = grasp
    path = tmp_path / "flagged.msgpack"
    path.write_bytes(data)
    assert main(["query", "--table", str(path), "dvd", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    flags = [r["misfit"] for r in out["rows"]]
    assert flags == [t.misfit("dvd", a) for a in range(t.n_actions)] and flags[0] is True
    assert main(["query", "--table", str(path), "dvd"]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln.startswith("MISFIT")]
    assert lines == ["MISFIT (large-power/rotate): this object's own trials with this action "
                     "disagree with the network (see docs/method.md)"]
    # --info: flagged of checked per network
    assert main(["query", "--table", str(path), "--info", "--json"]) == 0
    nets = json.loads(capsys.readouterr().out)["networks"]
    assert [n["misfit"]["flagged"] for n in nets] == [t.misfit_count(k) for k in range(5)]
    assert main(["query", "--table", str(path), "--info"]) == 0
    assert f"{t.misfit_count(0)} of " in capsys.readouterr().out
    # an unknown action: no flag, no line
    assert main(["query", "--table", str(path), "dvd", "--action", "1,?", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"][0]["misfit"] is False
    assert main(["query", "--table", str(path), "dvd", "--action", "1,?"]) == 0
    assert "MISFIT" not in capsys.readouterr().out


def test_query_without_intervals_has_no_misfit(tmp_path, capsys):
    from graspaff.cli import main
    from graspaff.compiler import tabulate as B
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",), intervals=False),
                          write=False)
    path = tmp_path / "bare.msgpack"
    path.write_bytes(result.data)
    assert main(["query", "--table", str(path), "dvd", "--json"]) == 0
    assert {r["misfit"] for r in json.loads(capsys.readouterr().out)["rows"]} == {None}


async def test_the_tui_shows_misfit_beside_the_interval(store):
    pytest.importorskip("textual")
    from test_tui_pilot_screen import SIZE, make_app, text
    t0 = loads_table(default_table_path().read_bytes())
    every = [(t0.object_index(list(c)), t0.action_index(a))
             for c in __import__("itertools").product(*[range(k) for k in t0.schema.object_cards])
             for a in range(t0.n_actions)]
    for pts, shown in ((every, True), ([], False)):
        table = loads_table(with_flags(default_table_path().read_bytes(),
                                       {t0.default_network: pts}))
        app = make_app(store, table=table)
        async with app.run_test(size=(120, 30)) as pilot:
            await pilot.pause()
            spec = app.session.current
            assert table.misfit(tuple(spec.features), spec.action) is shown
            assert ("MISFIT" in text(app, "#trial")) is shown
            assert app.session.prediction().misfit is shown
    assert SIZE


# --- a generated schema, action declared first, through the real build --------------------

def test_action_first_schema_builds_stores_and_serves_chosen_flags(tmp_path, monkeypatch):
    import graspaff.compiler.infer.misfit as M
    from conformance.checks import build_case
    real, chosen_points = M.misfit_points, []

    def chosen(data, stability, **kw):
        # flag the first three observed fully known points (the rule may flag none here)
        m = real(data, stability, **kw)
        axes = list(data.schema.object_vars) + list(data.schema.action_vars)
        pts = sorted({tuple(int(c) for c in row) for row in data.values[:, axes]})[:3]
        chosen_points[:] = pts
        return M.Misfit(tuple(pts), m.checked, m.alpha, m.rule)

    monkeypatch.setattr(M, "misfit_points", chosen)
    case = build_case(tmp_path / "case", 11, 200, order="action_first",
                      extra=("--networks", "k2,en", "--default", "en"))
    assert case.code == 0, case.stderr
    t, s = case.table, case.schema
    assert min(s.action_vars) < min(s.object_vars) and len(chosen_points) == 3
    layout = layout_of_table(t)
    r = Responder(t)
    n_obj = len(s.object_vars)
    for k in range(len(t.networks)):
        if "interval" in t.network_info(k)["blocks"]:
            assert t.misfit_count(k) == 3
            assert t.network_info(k)["settings"]["misfit"]["flagged"] == 3
    for p in chosen_points:
        obj, act = list(p[:n_obj]), list(p[n_obj:])
        assert t.misfit(obj, act) is True
        (off, data), = r.handle(P.INTERVAL, _frame(1, 0xFF, 0xFF, obj + act))
        assert P.decode_response(off, data, layout).misfit
        act[0] = None
        assert t.misfit(obj, act) is False


def test_graspaff_client_prints_the_flag_over_tcp(grasp, capsys):
    from graspaff.cli import main
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    _, t, _, _ = grasp
    srv = ServerThread(SocketServer(t, ServerConfig(tcp_port=0, udp_port=0))).start()
    try:
        host, port = srv.server.tcp_address[:2]
        for obj, flagged in (("dvd", True), ("cup", False)):
            assert main(["client", "--tcp", f"{host}:{port}", "interval", obj,
                         "large-power", "rotate"]) == 0
            out = capsys.readouterr().out
            assert out.startswith(f"interval {obj} large-power rotate: credible interval ")
            assert ("MISFIT: this object's own trials" in out) is flagged
            assert main(["client", "--tcp", f"{host}:{port}", "--json", "interval", obj,
                         "large-power", "rotate"]) == 0
            assert json.loads(capsys.readouterr().out.splitlines()[-1])["misfit"] is flagged
    finally:
        srv.stop()
