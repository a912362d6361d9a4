"""The runtime against the compiler's exact inference, over the whole extended space.

Two tables: the default build of the bundled trials (five networks), and a "dense" one whose
answers depend on every feature (object features that depend on each other, and the
DP+MCMC ensemble learned without layering), so no block can be projected away.
"""

from __future__ import annotations

import hashlib
import itertools

import msgpack
import numpy as np
import pytest

from graspaff.compiler.infer.affordances import known_slice, pda as exact_pda
from graspaff.compiler.tabulate import build_table, learn_models, network_arrays
from graspaff.compiler.learn.params import fit_network
import graspaff.runtime as rt
from graspaff.runtime.errors import (QueryError, UnknownNetwork, UnknownObject, UnknownVariable,
                                     ValueOutOfRange)

TOL = 1 / 65535 + 1e-9


@pytest.fixture(scope="module")
def data(bundled_dataset):
    return bundled_dataset


@pytest.fixture(scope="module")
def dense_build(data, schema):
    ix = schema.index
    g = ix("stability")
    dep = [()] * schema.n
    dep[g] = (ix("height"), ix("rigidity"), ix("texture"), ix("grasp"))
    dep[ix("height")] = (ix("shape"),)        # unknown height: shape informs it
    dep[ix("texture")] = (ix("color"), ix("rigidity"))
    dep[ix("probe")] = (ix("grasp"),)         # an action that depends on the other
    models = {"dep": fit_network(data, dep, name="dep", method="hand")}
    # test-sized DP+MCMC (the default convergence rule doubles to 160 000 samples here): any
    # ensemble serves to check the dense table against exact inference
    (bma, _, _), = learn_models(data, ("bma",), layering=False,
                                mcmc={"chains": 2, "samples": 500, "max_samples": 2000,
                                      "burn_in": 200}).values()
    models["bma"] = bma
    arrays = [network_arrays(n, m, data) for n, m in models.items()]
    return build_table(data, arrays, default="bma", seed=0, params={}, built_at=0), models


def _ext_points(cards):
    return list(itertools.product(*[list(range(c)) + [None] for c in cards]))


def _check_full_space(result):
    t = result.table
    s = t.schema
    for arr in result.arrays:
        k = t.network_index(arr.name)
        stab = arr.dense("stability", s.to_schema()).reshape(t.n_object_points, t.n_action_points, -1)
        sup = arr.dense("support", s.to_schema()).reshape(t.n_object_points, t.n_action_points)
        pda = arr.dense("pda", s.to_schema()).reshape(t.n_object_points, -1)
        pea = arr.dense("pea", s.to_schema()).reshape(t.n_object_points, -1)
        for o in range(t.n_object_points):
            for a in range(t.n_action_points):
                raw = t.stability_raw(o, a, k)
                assert sum(raw) == t.scale
                assert np.abs(np.array(raw) / t.scale - stab[o, a]).max() <= TOL
                assert t.support_raw(o, a, k) == sup[o, a]
            assert np.abs(np.array(t.pda_raw(o, k)) / t.scale - pda[o]).max() <= TOL
            assert np.abs(np.array(t.pea_raw(o, k)) / t.scale - pea[o]).max() <= TOL
            # The recommendation is a best action of the exact PDA up to the resolution.
            i, p = t.best_raw(o, k)
            assert pda[o, i] >= pda[o].max() - 2 * TOL and abs(p / t.scale - pda[o, i]) <= TOL
            j, q = t.pea_best_raw(o, k)
            assert pea[o, j] >= pea[o].max() - 2 * TOL and abs(q / t.scale - pea[o, j]) <= TOL
    assert len(s.names) == 8


def test_every_entry_of_every_network_matches_exact_inference(default_build):
    result, _ = default_build
    assert result.table.networks == ("dp", "dpmcmc", "k2", "en", "bma")
    _check_full_space(result)


def test_the_shipped_file_matches_exact_inference(default_build):
    """The file itself (not only a fresh build), against freshly learned models."""
    from types import SimpleNamespace
    shipped = rt.load_table(rt.default_table_path())
    assert shipped.provenance["trials_sha256"] == default_build[0].table.provenance["trials_sha256"]
    _check_full_space(SimpleNamespace(table=shipped, arrays=default_build[0].arrays))


def test_dense_table_matches_exact_inference_everywhere(dense_build):
    result, _ = dense_build
    p = result.payload
    # The dependent-features network really needs every object axis in its stability block.
    stab = p["blocks"][p["networks"][0]["blocks"]["stability"]]
    assert stab["axes"] == [0, 1, 2, 3, 4, 5, 6]
    _check_full_space(result)


def test_high_level_api_indexes_the_same_entries_as_numpy(dense_build, schema):
    """stability() through code specs (None = unknown) against plain numpy indexing."""
    result, _ = dense_build
    t = result.table
    arr = result.arrays[0]
    obj_cards = [schema.cards[i] for i in schema.object_vars]
    act_cards = [schema.cards[i] for i in schema.action_vars]
    acts = _ext_points(act_cards)
    for obj in _ext_points(obj_cards):
        oi = tuple(c if c is not None else card for c, card in zip(obj, obj_cards))
        for act in acts:
            ai = tuple(c if c is not None else card for c, card in zip(act, act_cards))
            st = t.stability(list(obj), list(act), network="dep")
            assert np.abs(np.array(st.probs) - arr.dense("stability", schema)[oi + ai]).max() <= TOL
            assert st.support == arr.dense("support", schema)[oi + ai] and st.novel == (st.support == 0)


def test_runtime_agrees_with_pgmpy_variable_elimination(dense_build, schema):
    """An independent reference: pgmpy's VE on the same network, with unknowns left out."""
    pytest.importorskip("pgmpy")
    from graspaff.compiler.pgmpy_adapter import variable_elimination_queries
    result, models = dense_build
    t, net = result.table, models["dep"]
    rng = np.random.default_rng(7)
    qvars = list(schema.object_vars) + list(schema.action_vars)
    queries, specs = [], []
    for _ in range(60):
        ev = {}
        codes = []
        for v in qvars:
            c = int(rng.integers(0, schema.cards[v] + 1))
            codes.append(None if c == schema.cards[v] else c)
            if c < schema.cards[v]:
                ev[v] = c
        queries.append(ev)
        specs.append(codes)
    ref = variable_elimination_queries(net, queries)
    n_obj = len(schema.object_vars)
    for codes, want in zip(specs, ref):
        got = t.stability(codes[:n_obj], codes[n_obj:], network="dep").probs
        assert np.abs(np.array(got) - want).max() <= TOL


def test_custom_weights_from_stored_rows(default_build, schema):
    result, _ = default_build
    t = result.table
    arr = result.arrays[result.table.network_index("en")]
    n_obj = len(schema.object_vars)
    known = arr.dense("stability", schema)[(slice(None),) * n_obj + known_slice(schema)[n_obj:]]
    known = known.reshape(known.shape[:n_obj] + (t.n_actions, -1)).reshape(t.n_object_points, t.n_actions, -1)
    for w in ([3, -1, -4], [1, 0, 0], [0.5, 2, -7.25]):
        exact = exact_pda(known, w)
        eps = sum(abs(x) for x in w) / t.scale
        n = t.n_actions
        for o in range(t.n_object_points):
            got = np.array(t.pda(list(t.ext_codes(o)), network="en", weights=w))
            assert abs(got.sum() - 1) < 1e-9
            score = known[o] @ np.array(w, float)
            total = (score - score.min()).sum()
            if total > 100 * n * eps:  # well conditioned: bound the propagated rounding
                bound = (2 * eps + 2 * n * eps) / (total - 2 * n * eps)
                assert np.abs(got - exact[o]).max() <= bound + 1e-12
    # Weights by state name; equal weights make every action score the same: uniform.
    assert t.pda("bottle", weights={"stable": 3, "unstable": -1, "lost": -4}) == \
        t.pda("bottle", weights=[3, -1, -4])
    assert t.pda("bottle", weights=[2, 2, 2]) == (1 / t.n_actions,) * t.n_actions


def test_catalog_names_codes_and_mappings_agree(default_build, schema):
    t = default_build[0].table
    for obj in schema.catalog:
        codes = list(obj.features)
        by_name = {schema.names[v]: schema.variables[v].states[c].name
                   for v, c in zip(schema.object_vars, codes)}
        assert t.object_index(obj.name) == t.object_index(codes) == t.object_index(by_name)
        assert t.ext_codes(t.object_index(obj.name)) == tuple(codes)
        for net in t.networks:
            assert t.pda(obj.name, net) == t.pda(codes, net) == t.pda(by_name, net)
            assert t.stability(obj.name, 3, net) == t.stability(codes, [1, 1], net)
    assert t.object_index({}) == t.n_object_points - 1          # all unknown
    assert t.object_index({"shape": "LONG-WIDE"}) == t.object_index([1, None, None, None, None])
    assert t.object_index([1, "?", "unknown", None, 0]) == t.object_index({"shape": 1, "color": 0})
    assert t.action_index([None, None]) == t.action_index(None) == t.n_action_points - 1
    assert [t.action_index(i) for i in range(8)] == [t.action_index([g, p]) for g in range(4) for p in range(2)]
    assert t.action_codes(5) == (2, 1) and t.action_label(5) == "large-precision/up-down"


def test_query_errors_name_the_field_and_the_allowed_values(default_build):
    t = default_build[0].table
    with pytest.raises(UnknownObject, match="object.*bottl.*bottle, brush"):
        t.pda("bottl")
    with pytest.raises(ValueOutOfRange, match=r"object\.rigidity.*0\.\.2.*hard, normal, soft"):
        t.pda([0, 0, 3, 0, 0])
    with pytest.raises(ValueOutOfRange, match=r"object\.height"):
        t.pda({"height": "huge"})
    with pytest.raises(UnknownVariable, match="weight.*shape, height"):
        t.pda({"weight": 1})
    with pytest.raises(QueryError, match="expected 5 values"):
        t.pda([0, 0, 0])
    with pytest.raises(QueryError, match="cannot read"):
        t.pda(3.5)
    with pytest.raises(ValueOutOfRange, match=r"action.*0\.\.7"):
        t.stability("bottle", 8)
    with pytest.raises(ValueOutOfRange, match=r"action\.probe"):
        t.stability("bottle", [0, 2])
    with pytest.raises(UnknownNetwork, match="0=dp, 1=dpmcmc"):
        t.pda("bottle", network="nope")
    with pytest.raises(UnknownNetwork):
        t.pda("bottle", network=5)
    with pytest.raises(ValueOutOfRange, match="weights"):
        t.pda("bottle", weights=[1, 2])
    with pytest.raises(ValueOutOfRange, match="weights"):
        t.pda("bottle", weights={"stable": 1})
    with pytest.raises(ValueOutOfRange, match="weights"):
        t.pda("bottle", weights=[1, float("nan"), 0])
    for bad in [(-1, 0, 0), (960, 0, 0), (0, 15, 0), (0, -1, 0), (0, 0, 5), (0, 0, -1)]:
        with pytest.raises(QueryError):
            t.stability_raw(*bad)
        with pytest.raises(QueryError):
            t.support_raw(*bad)
    with pytest.raises(QueryError):
        t.pda_raw(960, 0)
    with pytest.raises(QueryError):
        t.best_raw(0, 9)
    for cls in (UnknownObject, ValueOutOfRange, UnknownVariable, UnknownNetwork):
        assert issubclass(cls, QueryError) and cls.code != QueryError.code


def test_table_attributes(default_build):
    result, _ = default_build
    t = result.table
    box = msgpack.unpackb(result.data, raw=False)
    assert t.format_version == rt.FORMAT_VERSION == 2
    assert t.checksum == hashlib.sha256(box["payload"]).digest()
    assert t.built_at == 1234567890 and t.scale == 65535 and t.resolution == pytest.approx(1 / 65535)
    assert t.networks[t.default_network] == "dp" and t.n_actions == 8
    assert (t.n_object_points, t.n_action_points) == (960, 15)
    s = t.schema
    assert s.names == ("shape", "height", "rigidity", "texture", "color", "grasp", "probe", "stability")
    assert s.object_vars == (0, 1, 2, 3, 4) and s.action_vars == (5, 6)
    assert s.goal == "stability" and s.goal_states == ("stable", "unstable", "lost")
    assert s.weights == (3.0, -1.0, -4.0) and s.catalog["bottle"] == (1, 1, 1, 0, 1)
    assert s.to_schema().sha256() == t.provenance["schema_sha256"]
    assert t.provenance["n_trials"] == 758
    assert "dp" in repr(t)


def test_ties_novelty_and_pea(default_build, data):
    t = default_build[0].table
    # DP: the probe has no influence, so each grasp's two actions tie.
    best = t.best_actions("bottle", "dp")
    assert len(best) % 2 == 0 and all(b ^ 1 in best for b in best)
    assert t.best_action("bottle", "dp")[0] == min(best)
    # K2's table has no action parent at all: every action ties ("ALL").
    assert t.best_actions("bottle", "k2") == tuple(range(8))
    # Novelty is support == 0; the fully unknown object is supported by every trial.
    assert t.support({}, None, "dp") == data.n_rows and not t.novel({})
    novel = [o for o in range(t.n_object_points) if t.support_raw(o, t.n_action_points - 1, 0) == 0]
    assert novel, "some feature combination of the dp parents never occurs in the trials"
    assert t.novel(list(t.ext_codes(novel[0])))
    i, p = t.pea("bottle")
    assert 0 <= i < 8 and p == max(t.pea_probs("bottle"))


def test_loader_layers_and_sources(default_build, tmp_path):
    data = default_build[0].data
    path = tmp_path / "t.msgpack"
    path.write_bytes(data)
    a = rt.load_table(path)
    with open(path, "rb") as fh:
        b = rt.load_table_file(fh)
    c = rt.loads_table(data)
    assert a.checksum == b.checksum == c.checksum
    assert a.source == str(path) and b.source == str(path) and c.source == "<bytes>"
    with pytest.raises(rt.errors.TableReadError, match="nope.msgpack"):
        rt.load_table(tmp_path / "nope.msgpack")
    path.write_bytes(data[:100])
    with pytest.raises(rt.errors.TruncatedTableError, match=str(path)):
        rt.load_table(path)


def test_shipped_table_loads():
    t = rt.load_table(rt.default_table_path())
    assert t.networks == ("dp", "dpmcmc", "k2", "en", "bma") and t.networks[t.default_network] == "dp"
    assert t.best_action("bottle")[0] in range(8)


def test_package_all_is_sorted_and_complete():
    from graspaff.runtime import errors
    from graspaff.runtime.table import lookup as table, reload, spec
    assert rt.__all__ == sorted(rt.__all__)
    for name in rt.__all__:
        assert hasattr(rt, name), name
    for mod in (table, spec, reload):
        assert set(mod.__all__) <= set(rt.__all__), mod.__name__
        assert mod.__all__ == sorted(mod.__all__)
    assert errors.__all__ == sorted(errors.__all__)
    for name in errors.__all__:
        assert issubclass(getattr(errors, name), rt.errors.GraspaffError)


# --- hot reload --------------------------------------------------------------------------------

def _query(capsys, *argv):
    from graspaff.cli import main
    code = main(["query", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_query_command(capsys):
    import json
    t = rt.load_table(rt.default_table_path())
    code, out, _ = _query(capsys, "bottle")
    assert code == 0 and "network dp" in out and out.count("\n") <= 16
    best, p = t.best_action("bottle")
    assert f"best action (PDA): {t.action_label(best)}  {p:.4f}" in out
    code, out, _ = _query(capsys, "2,2,2,1,2", "--json")  # bottle by 1-based codes
    d = json.loads(out)
    assert [r["pda"] for r in d["rows"]] == list(t.pda("bottle"))
    assert d["rows"][3]["probs"] == dict(zip(t.schema.goal_states, t.stability("bottle", 3).probs))
    code, out, _ = _query(capsys, "shape=long-wide,height=?", "--action", "?,2", "--network", "en", "--json")
    d = json.loads(out)
    st = t.stability({"shape": "long-wide"}, [None, 1], "en")
    assert d["network"] == "en" and list(d["rows"][0]["probs"].values()) == list(st.probs)
    assert d["rows"][0]["support"] == st.support
    code, out, _ = _query(capsys, "cup", "--weights", "stable=1,unstable=0,lost=0", "--json")
    assert [r["pda"] for r in json.loads(out)["rows"]] == list(t.pda("cup", weights=[1, 0, 0]))
    code, out, _ = _query(capsys, "--info")
    assert code == 0 and "dp" in out and "goal parents" in out and "bottle" in out
    assert json.loads(_query(capsys, "--info", "--json")[1])["sha256"] == t.checksum.hex()


@pytest.mark.parametrize("argv, message", [
    (["bottl"], "not in the table's catalog"),
    (["2,2,4,1,2"], "object.rigidity: not a state of rigidity (got '4'); allowed: 1..3"),
    (["colour=red"], "not an object variable"),
    (["1,2"], "expected 5 comma-separated values"),
    (["cup", "--action", "5,1"], "action.grasp"),
    (["cup", "--network", "xx"], "no such network"),
    (["cup", "--weights", "stable=x"], "a weight must be a number"),
    (["cup", "--table", "/nonexistent/t.msgpack"], "cannot open the table"),
    ([], "give an object"),
])
def test_query_errors_are_one_line(capsys, argv, message):
    code, out, err = _query(capsys, *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_numpy_codes_and_weights_are_accepted(default_build):
    t = default_build[0].table
    codes = np.array([1, 1, 1, 0, 1])
    assert t.object_index(list(codes)) == t.object_index("bottle")
    assert t.pda("bottle", weights=np.array([3.0, -1.0, -4.0])) == t.pda("bottle", weights=[3, -1, -4])
    with pytest.raises(ValueOutOfRange):
        t.object_index([True, 1, 1, 0, 1])  # a bool is not a code


def test_the_generated_code_parser_agrees_with_the_general_one():
    """By codes, the fast path gives the general parser's index or leaves it to it (which
    refuses bools, floats, out-of-range codes and wrong lengths) — for every shape."""
    import random
    from graspaff.runtime.errors import QueryError
    from graspaff.runtime.table.lookup import default_table_path, load_table
    t = load_table(default_table_path())
    rng = random.Random(5)
    axes = t._obj_axes
    values = [None, True, False, 1.0, -1, "1", *range(6)]
    for _ in range(3000):
        n = len(axes) + rng.choice((0, 0, 0, -1, 1))
        spec = tuple(rng.choice(values) for _ in range(n))
        fast = t._obj_fast(spec)
        try:
            general = t._ext(t._codes(spec, t.schema.object_vars, t._obj_pos, "object"),
                             t._obj_strides)
        except QueryError:
            general = None
        if fast is not None:
            assert fast == general, spec
        elif general is not None:        # the general parser accepted it: only for names/"1"?
            assert any(type(v) is not int and v is not None for v in spec), spec
        assert t.object_index(list(spec)) == general if general is not None else True
    assert t._act_fast((0, None)) == t.action_index([0, None])


@pytest.mark.parametrize("net", [1.0, "1", -1, None, 99])
def test_raw_lookups_refuse_a_network_that_is_not_an_index(net):
    from graspaff.runtime.errors import QueryError
    from graspaff.runtime.table.lookup import default_table_path, load_table
    t = load_table(default_table_path())
    o, a = t.object_index("dvd"), t.action_index(0)
    for call in (lambda: t.stability_raw(o, a, net), lambda: t.support_raw(o, a, net),
                 lambda: t.pda_raw(o, net), lambda: t.pea_raw(o, net), lambda: t.best_raw(o, net),
                 lambda: t.interval_raw(o, a, net)):
        with pytest.raises(QueryError, match="network"):
            call()
    assert t.stability_raw(o, a, 1) == t.stability("dvd", 0, 1).raw


def test_packed_and_tuple_rows_answer_alike(monkeypatch):
    """Memory that follows the file: with no tuple budget every block stays the file's bytes;
    every raw and API answer equals the default table's (stability blocks within the budget
    as tuples; the shipped one, loaded both ways). tests/runtime/table/test_table_rows.py checks every
    stored entry against the decoded file."""
    from graspaff.runtime.table import _rows
    from graspaff.runtime.table import lookup as Lk
    from graspaff.runtime.table.format.layout import PackedRows
    blob = Lk.default_table_path().read_bytes()
    small = Lk.loads_table(blob)
    monkeypatch.setattr(_rows, "TUPLE_BUDGET", 0)
    packed = Lk.loads_table(blob)
    assert not small.packed and packed.packed and packed.tuple_blocks == 0
    assert small.tuple_blocks == 2        # the 16- and 240-row blocks; the 3600-row one stays packed
    assert packed.stored_rows == small.stored_rows
    assert any(isinstance(v, bytes) for v in packed.stability_raw.__globals__.values())
    assert not any(isinstance(v, tuple) and v and isinstance(v[0], tuple)
                   for v in packed.stability_raw.__globals__.values())
    assert any(isinstance(v, tuple) and v and isinstance(v[0], tuple)
               for v in small.stability_raw.__globals__.values())
    for net in range(len(small.networks)):
        for o in range(0, small.n_object_points, 7):
            assert packed.pda_raw(o, net) == small.pda_raw(o, net)
            assert packed.pea_raw(o, net) == small.pea_raw(o, net)
            assert packed.best_raw(o, net) == small.best_raw(o, net)
            assert packed.pea_best_raw(o, net) == small.pea_best_raw(o, net)
            for a in range(small.n_action_points):
                assert packed.stability_raw(o, a, net) == small.stability_raw(o, a, net)
                assert packed.support_raw(o, a, net) == small.support_raw(o, a, net)
                assert packed.interval_raw(o, a, net) == small.interval_raw(o, a, net)
    for name in small.schema.catalog:
        assert packed.stability(name, 3) == small.stability(name, 3)
        assert packed.pda(name) == small.pda(name) and packed.pea(name) == small.pea(name)
        assert packed.pea_probs(name) == small.pea_probs(name)
        assert packed.pda(name, weights=(2, 0, -1)) == small.pda(name, weights=(2, 0, -1))
    rows = PackedRows(bytes(range(12)), "H", 3, 2)
    assert rows[1] == rows[-1] == (0x0706, 0x0908, 0x0B0A) and list(rows) == [rows[0], rows[1]]
    with pytest.raises(IndexError):
        rows[2]
