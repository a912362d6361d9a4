"""Measured features, layer 2: the table carries the cut points (``measured``, FORMAT.md) and
every path that takes an object bins a number with them — the Python API, `graspaff query`,
JSON lines — to exactly the answer of the binned codes, boundaries, NaN, ±inf and values
outside the range included (against an independent reference binning: a linear scan)."""

import json
import math
import random

import msgpack
import pytest

from graspaff.runtime.errors import CorruptTableError
from graspaff.runtime.protocol.jsonlines import handle_json_line
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import load_table


def reference_code(x, cuts, lo, hi):
    """Independent of bisect: count the cut points at or below x, after the range check."""
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return None
    if x < lo or x > hi:
        return None
    return sum(1 for c in cuts if c <= x)


def probe_values(b, n, seed=0):
    """Cut points, their neighbouring doubles, the range's ends and beyond, NaN, ±inf, then
    uniform draws over the range widened by 10 % on each side."""
    edges = [b.lo, *b.cuts, b.hi]
    vals = [math.nan, math.inf, -math.inf]
    for e in edges:
        vals += [e, math.nextafter(e, -math.inf), math.nextafter(e, math.inf)]
    rng = random.Random(seed)
    w = b.hi - b.lo
    while len(vals) < n:
        vals.append(rng.uniform(b.lo - 0.1 * w, b.hi + 0.1 * w))
    return vals


def test_table_records_cut_points_and_origin(given_table, learned_table):
    t = load_table(given_table[0])
    assert t.measured["height"].cuts == (40.0, 80.0)
    assert t.measured_meta["height"]["origin"] == "schema"
    lt = load_table(learned_table[0])
    meta = lt.measured_meta["height"]
    assert meta["origin"] == "learned:held-out" and meta["learned_on"]["n_trials"] == 400
    assert len(meta["learned_on"]["values_sha256"]) == 64
    assert 1 <= len(meta["cuts"]) <= 2


@pytest.mark.parametrize("which", ["given_table", "learned_table"])
def test_raw_answer_equals_binned_answer_everywhere(which, request):
    t = load_table(request.getfixturevalue(which)[0])
    b = t.measured["height"]
    vals = probe_values(b, 100_000)
    for k, x in enumerate(vals):
        code = reference_code(x, b.cuts, b.lo, b.hi)
        tex, act, net = k % 3, k % t.n_actions, k % len(t.networks)
        tex = None if tex == 2 else tex
        got = t.stability_raw(t.object_index([x, tex]), t.action_index(act), net)
        want = t.stability_raw(t.object_index([code, tex]), t.action_index(act), net)
        assert got == want, (x, code)
    # mapping specs and text with the unit take the same path
    assert t.object_index({"height": "61.5mm"}) == t.object_index({"height": 61.5})
    assert t.object_index({"height": "tall"}) == t.object_index([2, None])


def test_cli_query_takes_numbers(given_table, capsys):
    from graspaff.cli import main
    path = str(given_table[0])
    assert main(["query", "61.5,smooth", "--table", path, "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["query", "normal,smooth", "--table", path, "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["rows"] == b["rows"] and a["measured"]["height"]["state"] == "normal"
    assert main(["query", "40,smooth", "--table", path, "--json"]) == 0     # on the cut: above
    assert json.loads(capsys.readouterr().out)["measured"]["height"]["state"] == "normal"
    assert main(["query", "250,smooth", "--table", path, "--json"]) == 0    # outside: unknown
    assert json.loads(capsys.readouterr().out)["rows"] == \
        (main(["query", "?,smooth", "--table", path, "--json"]), json.loads(capsys.readouterr().out))[1]["rows"]
    for bad in ("abc,smooth", "61.5cm,smooth"):
        assert main(["query", bad, "--table", path]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and "height" in err and "a number in mm" in err


def test_cli_query_names_the_cut_points_it_binned_with(given_table, tmp_path, capsys):
    """The human answer names the state, the cut points and their origin; a feature whose
    learned cuts are none (seed 5, 758 trials: one bin predicts best) says so in words."""
    from graspaff.cli import main
    from tests.measured.conftest import FAST, build
    from tests.measured.schemas import learned
    assert main(["query", "61.5,smooth", "--table", str(given_table[0])]) == 0
    assert "height: normal (cut points 40, 80 mm, schema)" in capsys.readouterr().out
    none, *_ = build(learned(), tmp_path, n=758, seed=5, settings=FAST)
    assert main(["query", "61.5,smooth", "--table", str(none)]) == 0
    out = capsys.readouterr().out
    assert "height: short (no cut points: every value in one state, learned:held-out)" in out
    assert "none mm" not in out and "no measured value falls" not in out
    # a state past the last bin, asked by name: said to be the prior's, in text and JSON
    assert main(["query", "tall,smooth", "--table", str(none)]) == 0
    out = capsys.readouterr().out
    assert ("height: no measured value falls in tall: the cut points use 1 of its 3 states, "
            "and this answer is the prior's") in out
    assert main(["query", "tall,smooth", "--table", str(none), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["measured"]["height"]
    assert got["reached"] is False and (got["bins"], got["states"]) == (1, 3)
    assert main(["query", "?,smooth", "--table", str(none), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["measured"]["height"]["reached"] is True


def test_json_lines_take_numbers(given_table):
    t = load_table(given_table[0])
    r = Responder(t)

    def ask(height):
        line = json.dumps({"q": "stability", "object": {"height": height, "texture": "rough"},
                           "action": {"grip": "wrap"}}).encode()
        return json.loads(handle_json_line(line + b"\n", r))

    assert ask(61.5) == ask("normal") and ask(80.0) == ask("tall") and ask(79.999) == ask("normal")
    assert ask(-3) == ask(None) and ask(1e308) == ask(None)
    assert ask(61.5)["ok"] is True
    bad = json.loads(handle_json_line(b'{"q":"stability","object":{"height":"x"},"action":{"grip":"wrap"}}\n', r))
    assert bad["ok"] is False


def test_loader_refuses_bad_measured_map(given_table):
    box = msgpack.unpackb(given_table[0].read_bytes(), raw=False)
    payload = msgpack.unpackb(box["payload"], raw=False)
    for bad in ({"height": {"unit": "mm", "range": [0.0, 200.0], "cuts": [80.0, 40.0], "origin": "x"}},
                {"height": {"unit": "mm", "range": [0.0, 200.0], "cuts": [40.0, 80.0, 90.0], "origin": "x"}},
                {"grip": {"unit": "mm", "range": [0.0, 200.0], "cuts": [40.0], "origin": "x"}},
                {"height": {"unit": "mm", "range": [0.0, 200.0], "origin": "x"}}):
        p = {**payload, "measured": bad}
        with pytest.raises((CorruptTableError, fmt.MissingBlockError if hasattr(fmt, "MissingBlockError") else CorruptTableError, Exception)) as e:
            fmt.encode_table(p)
        assert "measured" in str(e.value)


def test_cut_points_travel_in_info_and_dbc(given_table, learned_table, capsys):
    from graspaff.cli import main
    from graspaff.runtime.protocol.dbc import dbc_for_table
    for path in (given_table[0], learned_table[0]):
        t = load_table(path)
        info = json.loads(handle_json_line(b'{"q":"info"}\n', Responder(t)))
        assert info["measured"]["height"]["cuts"] == list(t.measured["height"].cuts)
        dbc = dbc_for_table(t)
        vals = [line for line in dbc.splitlines() if line.startswith("VAL_") and " height " in line]
        assert vals and all(repr(t.measured["height"].cuts[0]) in line for line in vals)
    assert main(["dbc", "--table", str(given_table[0])]) == 0
    assert '0 "short [0.0, 40.0) mm" 1 "normal [40.0, 80.0) mm" 2 "tall [80.0, 200.0] mm"' in \
        capsys.readouterr().out
    assert main(["query", "--info", "--table", str(given_table[0])]) == 0
    assert "cut points 40, 80 (schema)" in capsys.readouterr().out
