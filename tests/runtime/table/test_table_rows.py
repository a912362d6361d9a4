"""How a loaded table keeps its rows (runtime/table/_rows.py) and locates them
(runtime/table/_coords.py, _locate.py) never changes an answer.

Every block kept as the file's bytes with every offset computed, the same with coordinate
tuples, the stability blocks that fit the budget as tuples (the default), and every stability
block as tuples with every coordinate tuple: each answer is checked, on every extended
point, against the row read straight from the decoded file (``Σ stride_k · code_k`` over the
block's strides, FORMAT.md) — an independent reference, not the loader against itself.
"""

from __future__ import annotations

import itertools
import sys

import pytest

from graspaff.runtime.table import _coords, _rows
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import default_table_path, loads_table
from helpers import schema_from
from proto_support import synthetic_table_bytes

# mode -> (tuple budget, coordinate budget), per byte of file
BUDGETS = {"packed": (0.0, 0.0), "packed, coordinates": (0.0, _coords.COORD_BUDGET),
           "default": (_rows.TUPLE_BUDGET, _coords.COORD_BUDGET), "all tuples": (1e9, 1e9)}


def _other_schema():
    """Actions declared before the objects, three action variables, four object features."""
    vs = [("grip", "action", ["g0", "g1", "g2"]), ("speed", "action", ["v0", "v1"]),
          ("side", "action", ["l", "r"])]
    vs += [(f"f{k}", "object", [f"s{j}" for j in range(3 if k % 2 else 2)]) for k in range(4)]
    vs += [("held", "effect", ["yes", "slips", "no"])]
    return schema_from("rows", vs, objects={"first": [1, 2, 1, 3]})


def _projected_blob() -> bytes:
    """The other schema with blocks that drop axes (so offsets divide: coordinate tuples):
    network 0 varies along object features 1-2 and the middle action variable only, network
    1 along feature 3 alone and no action, network 2 along every axis."""
    import numpy as np

    from graspaff.compiler.emit.tables import NetworkArrays, table_bytes
    sch = _other_schema()
    rng = np.random.default_rng(11)
    ext_o = tuple(sch.cards[i] + 1 for i in sch.object_vars)
    ext_a = tuple(sch.cards[i] + 1 for i in sch.action_vars)
    r, n_act = sch.cards[sch.goal_index], sch.n_actions()
    full = ext_o + ext_a

    def over(kept: tuple[int, ...], width: int):
        shape = tuple(e if k in kept else 1 for k, e in enumerate(full)) + (width,)
        x = rng.dirichlet(np.ones(width), size=shape[:-1]) if width > 1 else rng.integers(0, 5, shape)
        return np.broadcast_to(x, full + ((width,) if width > 1 else (1,)))
    nets = []
    for k, kept in enumerate(((1, 2, 5), (3,), tuple(range(len(full))))):
        o_kept = tuple(i for i in kept if i < len(ext_o))
        pda_shape = tuple(e if i in o_kept else 1 for i, e in enumerate(ext_o)) + (n_act,)
        pda = np.broadcast_to(rng.dirichlet(np.ones(n_act), size=pda_shape[:-1]), ext_o + (n_act,))
        nets.append(NetworkArrays(name=f"net{k}", method="en", stability=over(kept, r).copy(),
                                  support=over(kept, 1)[..., 0].copy(), pda=pda.copy(),
                                  pea=pda.copy()))
    prov = {"built_at": 1, "trials_sha256": "0" * 64, "n_trials": 0, "compiler_version": "test",
            "params": {}, "seed": 0}
    return table_bytes(sch, nets, default=0, provenance=prov)


@pytest.fixture(scope="module", params=["shipped", "other schema", "other schema, projected"])
def blob(request):
    if request.param == "shipped":
        return default_table_path().read_bytes()
    if request.param == "other schema, projected":
        return _projected_blob()
    return synthetic_table_bytes(seed=3, n_networks=3, schema=_other_schema())


def _load(blob: bytes, budgets: tuple[float, float], monkeypatch):
    monkeypatch.setattr(_rows, "TUPLE_BUDGET", budgets[0])
    monkeypatch.setattr(_coords, "COORD_BUDGET", budgets[1])
    return loads_table(blob)


def _reference(blob: bytes):
    """``row(kind, net, codes)``: the stored row of a network's block at extended codes
    (object codes, then action codes), read from the decoded file alone."""
    c = fmt.decode_table(blob)
    p = c.payload

    def row(kind: str, net: int, codes: tuple[int, ...]):
        ref = p["networks"][net]["blocks"][kind]
        st = p["blocks"][ref]["strides"]
        return c.rows[ref][sum(s * x for s, x in zip(st, codes))]
    return row


def _argmax(r):
    best = max(range(len(r)), key=lambda i: (r[i], -i))
    return best, r[best]


@pytest.mark.parametrize("mode", BUDGETS)
def test_every_stored_entry_answers_as_the_file_says(blob, mode, monkeypatch):
    t = _load(blob, BUDGETS[mode], monkeypatch)
    ref = _reference(blob)
    if mode.startswith("packed"):
        assert t.packed and t.tuple_blocks == 0
    if mode == "all tuples":
        assert not t.packed and t.tuple_blocks >= 1
    n_obj = len(t._obj_axes)
    divides = any(0 < sum(k < n_obj for k in t.block_axes(kind, n)) < n_obj
                  for n in range(len(t.networks)) for kind in ("stability", "support"))
    assert (t.coord_bytes > 0) == (divides and mode != "packed")
    o_cards = [e for e, _ in t._obj_axes]
    a_cards = [e for e, _ in t._act_axes]
    o_points = list(itertools.product(*(range(e + 1) for e in o_cards)))
    a_points = list(itertools.product(*(range(e + 1) for e in a_cards)))
    assert len(o_points) == t.n_object_points and len(a_points) == t.n_action_points
    ostr, astr = [s for _, s in t._obj_axes], [s for _, s in t._act_axes]
    for net in range(len(t.networks)):
        for oc in o_points:
            o = sum(s * x for s, x in zip(ostr, oc))
            for kind, got in (("pda", t.pda_raw(o, net)), ("pea", t.pea_raw(o, net))):
                want = ref(kind, net, oc)
                assert type(got) is tuple and got == want
                best = t.best_raw(o, net) if kind == "pda" else t.pea_best_raw(o, net)
                assert type(best) is tuple and best == _argmax(want)
            assert t._pda_f[net](o) == tuple(x / t.scale for x in ref("pda", net, oc))
            assert t._pea_f[net](o) == tuple(x / t.scale for x in ref("pea", net, oc))
            if t._has_next[net]:
                assert t.next_raw(o, net) == ref("next", net, oc)
            for ac in a_points:
                a = sum(s * x for s, x in zip(astr, ac))
                want = ref("stability", net, oc + ac)
                got = t.stability_raw(o, a, net)
                assert type(got) is tuple and got == want
                assert t.support_raw(o, a, net) == ref("support", net, oc + ac)
                if t._has_interval[net]:
                    assert t.interval_raw(o, a, net) == ref("interval", net, oc + ac)
                ans = t._answer[net](o, a)      # what Table.stability() returns
                assert ans.raw == want and ans.probs == tuple(x / t.scale for x in want)
                assert ans.support == ref("support", net, oc + ac)
    name = next(iter(t.schema.catalog))
    assert t.stability(name, 1).raw == t.stability_raw(t.object_index(name), t.action_index(1),
                                                       t.default_network)


def test_budget_takes_the_smallest_stability_blocks_first():
    blocks = [{"kind": "stability"}, {"kind": "pda"}, {"kind": "stability"},
              {"kind": "stability"}]

    class Rows(list):
        width = 3
    rows = [Rows([()] * 100), Rows([()] * 1), Rows([()] * 10), Rows([()] * 10)]
    cost = _rows.tuple_cost(10, 3)
    assert _rows.tuple_blocks(blocks, rows, 1000, 0.0) == frozenset()
    assert _rows.tuple_blocks(blocks, rows, cost, 1.0) == {2}          # tie: lower index
    assert _rows.tuple_blocks(blocks, rows, 2 * cost, 1.0) == {2, 3}
    assert _rows.tuple_blocks(blocks, rows, 2 * cost - 1, 1.0) == {2}
    assert _rows.tuple_blocks(blocks, rows, 10 * cost + 1, 1.0) == {2, 3}   # 0 no longer fits
    assert _rows.tuple_blocks(blocks, rows, 12 * cost, 1.0) == {0, 2, 3}


def test_tuple_cost_bounds_the_memory_of_tuple_rows():
    """The budget is charged an upper bound: distinct rows of distinct large ints cost at
    most :func:`tuple_cost` (what ``sys.getsizeof`` counts, objects counted once)."""
    rows = [(1000 + 3 * k, 40000 + k, 65535 - k) for k in range(500)]
    kept = _rows.as_tuples(rows)
    assert kept == tuple(rows)
    seen = {id(kept): sys.getsizeof(kept)}
    for r in kept:
        seen[id(r)] = sys.getsizeof(r)
        for x in r:
            seen[id(x)] = sys.getsizeof(x)
    assert sum(seen.values()) <= _rows.tuple_cost(len(rows), 3)
    shared = _rows.as_tuples([(70000, 70000)] * 3)
    assert shared[0] is shared[2] and shared[0][0] is shared[0][1]


def test_best_rows_pack_as_u16_pairs_when_they_fit():
    best = _rows.packed_best([(1, 5, 5), (65535, 0, 0)])
    assert best.code == "H" and list(best) == [(1, 5), (0, 65535)]
    wide = _rows.packed_best([(1, 70000)])
    assert wide.code == "I" and list(wide) == [(1, 70000)]


def _partial_interval_blob() -> bytes:
    """Two networks over the other schema; only the first stores credible intervals."""
    import numpy as np

    from graspaff.compiler.emit.tables import NetworkArrays, table_bytes
    sch = _other_schema()
    rng = np.random.default_rng(5)
    ext_o = tuple(sch.cards[i] + 1 for i in sch.object_vars)
    ext_a = tuple(sch.cards[i] + 1 for i in sch.action_vars)
    r, n_act = sch.cards[sch.goal_index], sch.n_actions()
    nets = []
    for k in range(2):
        lo = rng.random(ext_o + ext_a) * 0.5
        nets.append(NetworkArrays(
            name=f"net{k}", method="en", stability=rng.dirichlet(np.ones(r), size=ext_o + ext_a),
            support=rng.integers(0, 4, size=ext_o + ext_a),
            pda=rng.dirichlet(np.ones(n_act), size=ext_o), pea=rng.dirichlet(np.ones(n_act), size=ext_o),
            interval=np.stack([lo, lo + 0.3], axis=-1) if k == 0 else None))
    prov = {"built_at": 1, "trials_sha256": "0" * 64, "n_trials": 0, "compiler_version": "test",
            "params": {}, "seed": 0}
    return table_bytes(sch, nets, default=1, provenance=prov)


@pytest.mark.parametrize("mode", ["packed", "default"])
def test_intervals_on_some_networks_only(mode, monkeypatch):
    from graspaff.runtime.errors import QueryError, ValueOutOfRange
    blob = _partial_interval_blob()
    t = _load(blob, BUDGETS[mode], monkeypatch)
    ref = _reference(blob)
    assert not t.has_intervals and t._has_interval == (True, False)
    for o in range(0, t.n_object_points, 5):
        codes = tuple((o // s) % (e + 1) for e, s in t._obj_axes)
        for a in range(t.n_action_points):
            ac = tuple((a // s) % (e + 1) for e, s in t._act_axes)
            assert t.interval_raw(o, a, 0) == ref("interval", 0, codes + ac)
    lo, hi = t.interval("first", 2, 0)
    assert (lo * t.scale, hi * t.scale) == t.interval_raw(t.object_index("first"), t.action_index(2), 0)
    assert t.interval("first", 2, 1) is None
    with pytest.raises(QueryError, match="no credible intervals") as e:
        t.interval_raw(0, 0, 1)
    assert e.value.field == "network"
    for o, a, field in ((-1, 0, "object"), (t.n_object_points, 0, "object"), (0.0, 0, "object"),
                        (0, -1, "action"), (0, t.n_action_points, "action"), (0, 1.0, "action")):
        with pytest.raises(ValueOutOfRange) as e:
            t.interval_raw(o, a, 0)
        assert e.value.field == field
        with pytest.raises(ValueOutOfRange) as e:
            t.stability_raw(o, a, 0)
        assert e.value.field == field


def test_block_axes_name_the_axes_a_block_varies_along():
    t = loads_table(default_table_path().read_bytes())
    p = fmt.decode_table(default_table_path().read_bytes()).payload
    for net in range(len(t.networks)):
        for kind in ("stability", "support", "pda", "pea"):
            st = p["blocks"][p["networks"][net]["blocks"][kind]]["strides"]
            assert t.block_axes(kind, net) == tuple(k for k, x in enumerate(st) if x)
    assert t.block_axes("stability") == t.block_axes("stability", t.default_network)


@pytest.mark.parametrize("mode", ["packed", "default"])
def test_raw_lookups_refuse_every_bad_index_on_every_network(blob, mode, monkeypatch):
    """Offsets computed (``packed``: range compared in the leaf) or read from coordinate
    tuples (which bound the index from above alone): the same refusals, naming the field."""
    from graspaff.runtime.errors import QueryError
    t = _load(blob, BUDGETS[mode], monkeypatch)
    n_o, n_a = t.n_object_points, t.n_action_points
    bad_o = (-1, -n_o, -n_o - 1, -2 * n_o - 1, n_o, 2 * n_o, 10 ** 30, 1.0, "1", None)
    bad_a = (-1, -n_a - 1, n_a, 2 * n_a, 10 ** 30, 0.0, None)
    for net in range(len(t.networks)):
        for o in bad_o:
            for call in (lambda: t.stability_raw(o, 0, net), lambda: t.support_raw(o, 0, net),
                         lambda: t.pda_raw(o, net), lambda: t.best_raw(o, net)):
                with pytest.raises(QueryError) as e:
                    call()
                assert e.value.field == "object", (net, o)
        for a in bad_a:
            for call in (lambda: t.stability_raw(0, a, net), lambda: t.support_raw(0, a, net)):
                with pytest.raises(QueryError) as e:
                    call()
                assert e.value.field == "action", (net, a)
        for bad in (-1, len(t.networks), 0.0):
            with pytest.raises(QueryError) as e:
                t.stability_raw(0, 0, bad)
            assert e.value.field == "network"
        # the last valid index of each axis answers (no off-by-one in a bound)
        assert t.stability_raw(n_o - 1, n_a - 1, net) == t._stab[net](n_o - 1, n_a - 1)


def test_coordinate_tuples_stay_within_their_budget_and_are_shared():
    expr = "((o // 4) % 48) * 5"
    c = _coords.Coordinates(budget=_coords.coord_cost(960, 0))
    ns: dict = {}
    name = c.name(expr, "o", 960, ns)
    assert ns[name] == tuple(((o // 4) % 48) * 5 for o in range(960))
    assert c.left == 0                                 # every offset <= 256: ints cost nothing
    assert c.name(expr, "o", 960, ns) == name          # the same expression: the same tuple
    assert c.name("(o // 3) * 7", "o", 960, ns) is None    # past the budget: the arithmetic
    assert c.name("0", "o", 960, ns) is None           # a block that keeps no axis: nothing
    assert _coords.Coordinates(1e9).name("o * 3", "o", 960, ns) is None   # no division to save
    big = _coords.Coordinates(budget=1e9)
    name = big.name("(o // 4) * 90", "o", 960, ns)
    kept = ns[name]
    assert kept[4] is kept[7]                          # equal offsets share one int
    seen = {id(kept): sys.getsizeof(kept)}
    for x in kept:
        seen[id(x)] = sys.getsizeof(x) if x > 256 else 0
    assert sum(seen.values()) <= 1e9 - big.left == _coords.coord_cost(960, 237)   # 90·k > 256 from k = 3
    # a tuple that cannot fit is never started (nothing loops over an unpaid-for space)
    assert _coords.Coordinates(budget=100).name("o", "o", 4 ** 16, ns) is None
