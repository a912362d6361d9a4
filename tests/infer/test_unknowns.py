"""Issue 11: the two meanings of an unknown object feature, and PEA's action prior.

References are brute force written here: the joint of a small non-grasp schema as the
product of its CPTs (numpy, every assignment), conditioned by summing; the catalog meaning by
enumerating the trials' objects that share the known features.
"""

from __future__ import annotations

import itertools
import string

import numpy as np
import pytest

from graspaff.cli import main
from graspaff.compiler import tabulate as B
from graspaff.compiler.infer.inference import (MAX_FACTOR_CELLS, PEA_PRIORS, ext_shape,
                                         stability_compact)
from graspaff.compiler.learn.params import Ensemble, fit_network
from graspaff.compiler.evaluate.unknown_eval import masked_loo
from graspaff.compiler.infer.unknowns import (DEFAULT_PEA_PRIOR, DEFAULT_UNKNOWN, TrialCatalog,
                                        answers, catalog_budget)
from graspaff.errors import SchemaError
from graspaff.runtime import load_table
from graspaff.schema import PEA_PRIORS as SCHEMA_PEA_PRIORS
from graspaff.schema import parse_schema
from helpers import dataset_from, schema_toml

SMALL = schema_toml("bench", [
    ("f1", "object", ["a", "b", "c"]), ("f2", "object", ["x", "y"]),
    ("f3", "object", ["p", "q", "r"]),
    ("act", "action", ["push", "pull", "lift"]), ("tool", "action", ["hand", "hook"]),
    ("moved", "effect", ["yes", "no"]), ("goal", "effect", ["ok", "meh", "bad"])],
    goal="goal", state="ok", weights={"ok": 2, "meh": 0, "bad": -1})

# name -> (features, trials); "a2" duplicates "a1" (two objects, one feature vector)
OBJECTS = {"a1": ((0, 0, 0), 30), "a2": ((0, 0, 0), 9), "b": ((0, 1, 0), 17),
           "c": ((1, 0, 2), 25), "d": ((1, 0, 1), 12), "e": ((2, 1, 2), 21)}


def small_data(seed=0):
    schema = parse_schema(SMALL)
    rng = np.random.default_rng(seed)
    rows, names = [], []
    for name, (feats, n) in OBJECTS.items():
        for _ in range(n):
            rows.append([*feats, rng.integers(3), rng.integers(2), rng.integers(2), rng.integers(3)])
            names.append(name)
    return schema, dataset_from(schema, rows, names)


def small_net(schema, data, parents_by_name=None, ess=1.0):
    # goal <- f1, act, moved; moved <- f2, tool; act <- f3 (so P(a | o) depends on the object)
    by = parents_by_name or {"goal": ("f1", "act", "moved"), "moved": ("f2", "tool"),
                             "act": ("f3",)}
    parents = [tuple(schema.index(p) for p in by.get(n, ())) for n in schema.names]
    return fit_network(data, parents, name="hand", method="hand", ess=ess)


def brute_joint(net) -> np.ndarray:
    """Π_i P(x_i | pa_i) over every assignment, one einsum per CPT."""
    letters = string.ascii_letters
    j = np.ones(net.schema.cards)
    for i, (pa, cpt) in enumerate(zip(net.parents, net.cpts)):
        sub = "".join(letters[p] for p in pa) + letters[i]
        full = "".join(letters[k] for k in range(net.schema.n))
        j = np.einsum(f"{full},{sub}->{full}", j, cpt)
    return j


def cond(j, schema, evidence: dict, target: int) -> np.ndarray:
    """P(target | evidence) from the joint by slicing and summing."""
    idx = tuple(evidence.get(v, slice(None)) for v in range(schema.n))
    sub = j[idx]
    free = [v for v in range(schema.n) if v not in evidence]
    p = sub.sum(axis=tuple(k for k, v in enumerate(free) if v != target))
    return p / p.sum()


def objects_of(data):
    """Distinct object feature vectors and their trial counts, by enumeration."""
    counts = {}
    for row in data.values:
        key = tuple(int(row[v]) for v in data.schema.object_vars)
        counts[key] = counts.get(key, 0) + 1
    return counts


def ext_points(schema, vars_):
    return itertools.product(*[range(schema.cards[v] + 1) for v in vars_])


def brute_stability(models, schema, data, meaning):
    """{(ext object, ext action): P(goal | ...)} under ``meaning`` for a weighted list of
    networks ``models`` [(w, net)]."""
    js = [(w, brute_joint(n)) for w, n in models]
    g, ov, av = schema.goal_index, schema.object_vars, schema.action_vars
    cat = objects_of(data)

    def p(evidence):
        return sum(w * cond(j, schema, evidence, g) for w, j in js)
    out = {}
    for eo in ext_points(schema, ov):
        for ea in ext_points(schema, av):
            ev_a = {v: c for v, c in zip(av, ea) if c < schema.cards[v]}
            ev_o = {v: c for v, c in zip(ov, eo) if c < schema.cards[v]}
            match = [(c, n) for c, n in cat.items() if all(c[k] == eo[k] for k, v in
                                                            enumerate(ov) if v in ev_o)]
            if meaning == "catalog" and match:
                tot = sum(n for _, n in match)
                out[eo, ea] = sum(n * p({**dict(zip(ov, c)), **ev_a}) for c, n in match) / tot
            else:
                out[eo, ea] = p({**ev_o, **ev_a})
    return out


def brute_pea(net, schema, data, meaning, prior):
    """{ext object: P(a | o, goal state)} over the known actions (flattened, C order)."""
    j = brute_joint(net)
    g, ov, av, gs = schema.goal_index, schema.object_vars, schema.action_vars, schema.goal_state
    acts = list(itertools.product(*[range(schema.cards[v]) for v in av]))
    cat = objects_of(data)

    def joint_ag(ev_o):  # P(a, goal state | ev_o) for every known action
        num = np.array([j[tuple({**ev_o, **dict(zip(av, a)), g: gs}.get(v, slice(None))
                                for v in range(schema.n))].sum() for a in acts])
        den = j[tuple(ev_o.get(v, slice(None)) for v in range(schema.n))].sum()
        return num / den

    def p_goal(ev):
        return cond(j, schema, ev, g)[gs]
    out = {}
    for eo in ext_points(schema, ov):
        ev_o = {v: c for v, c in zip(ov, eo) if c < schema.cards[v]}
        match = [(c, n) for c, n in cat.items()
                 if all(c[k] == eo[k] for k, v in enumerate(ov) if v in ev_o)]
        if meaning == "catalog" and match:
            if prior == "design":
                row = sum(n * joint_ag(dict(zip(ov, c))) for c, n in match)
            else:
                row = np.array([sum(n * p_goal({**dict(zip(ov, c)), **dict(zip(av, a))})
                                    for c, n in match) for a in acts])
        elif prior == "design":
            row = joint_ag(ev_o)
        else:
            row = np.array([p_goal({**ev_o, **dict(zip(av, a))}) for a in acts])
        out[eo] = row / row.sum()
    return out


def _dense(comp, schema):
    return np.asarray(comp.dense(ext_shape(schema)))


@pytest.mark.parametrize("meaning", ["independent", "catalog"])
def test_stability_and_pda_equal_brute_force(meaning):
    schema, data = small_data()
    net = small_net(schema, data)
    ans = answers(net, data, unknown=meaning, pea_prior="design")
    assert ans.record["unknown"] == meaning and "fallback" not in ans.record
    want = brute_stability([(1.0, net)], schema, data, meaning)
    got = _dense(ans.stability, schema)
    n_obj = len(schema.object_vars)
    for (eo, ea), p in want.items():
        np.testing.assert_allclose(got[eo + ea], p, atol=1e-12)
    # PDA from the same conditionals: shift the weighted score so the worst action is 0
    pda = _dense(ans.pda, schema)
    w = np.array(schema.weights)
    acts = list(itertools.product(*[range(schema.cards[v]) for v in schema.action_vars]))
    for eo in ext_points(schema, schema.object_vars):
        score = np.array([want[eo, a] @ w for a in acts])
        shifted = score - score.min()
        ref = shifted / shifted.sum() if shifted.sum() > 1e-12 else np.full(len(acts), 1 / len(acts))
        np.testing.assert_allclose(pda[eo], ref, atol=1e-9)
    if meaning == "catalog":   # the answer is stored over every object axis
        assert ans.stability.axes[:n_obj] == tuple(range(n_obj))


@pytest.mark.parametrize("meaning", ["independent", "catalog"])
@pytest.mark.parametrize("prior", ["design", "uniform"])
def test_pea_equals_brute_force(meaning, prior):
    schema, data = small_data(1)
    net = small_net(schema, data)
    ans = answers(net, data, unknown=meaning, pea_prior=prior)
    got = _dense(ans.pea, schema)
    for eo, row in brute_pea(net, schema, data, meaning, prior).items():
        np.testing.assert_allclose(got[eo], row, atol=1e-12)
    assert ans.record["pea_prior"] == prior


def test_uniform_pea_is_normalised_p_goal_state_and_differs_from_design():
    """PEA uniform = P(goal state | a, o) / Σ_a, from the brute-force joint — the design prior
    (act <- f3 here, so P(a | o) is not flat) gives other numbers."""
    schema, data = small_data(2)
    net = small_net(schema, data)
    j = brute_joint(net)
    uni = _dense(answers(net, data, unknown="independent", pea_prior="uniform").pea, schema)
    des = _dense(answers(net, data, unknown="independent", pea_prior="design").pea, schema)
    av, ov = schema.action_vars, schema.object_vars
    for eo in ext_points(schema, ov):
        ev = {v: c for v, c in zip(ov, eo) if c < schema.cards[v]}
        p = np.array([cond(j, schema, {**ev, **dict(zip(av, a))}, schema.goal_index)[schema.goal_state]
                      for a in itertools.product(*[range(schema.cards[v]) for v in av])])
        np.testing.assert_allclose(uni[eo], p / p.sum(), atol=1e-12)
    assert np.abs(uni - des).max() > 0.01
    assert PEA_PRIORS == SCHEMA_PEA_PRIORS and DEFAULT_PEA_PRIOR == "uniform"


def test_an_ensemble_mixes_members_then_catalog():
    schema, data = small_data(3)
    a = small_net(schema, data)
    b = small_net(schema, data, {"goal": ("f3", "tool"), "act": ()})
    ens = Ensemble("bma", "bma", schema, ((0.25, a), (0.75, b)))
    ans = answers(ens, data, unknown="catalog", pea_prior="uniform")
    want = brute_stability([(0.25, a), (0.75, b)], schema, data, "catalog")
    got = _dense(ans.stability, schema)
    for (eo, ea), p in want.items():
        np.testing.assert_allclose(got[eo + ea], p, atol=1e-12)
    pea = _dense(ans.pea, schema)
    acts = list(itertools.product(*[range(schema.cards[v]) for v in schema.action_vars]))
    for eo in ext_points(schema, schema.object_vars):
        row = np.array([want[eo, x][schema.goal_state] for x in acts])
        np.testing.assert_allclose(pea[eo], row / row.sum(), atol=1e-12)


def test_no_matching_object_falls_back_to_independent_and_a_match_does_not():
    schema, data = small_data()
    net = small_net(schema, data)
    ind = _dense(stability_compact(net), schema)
    cat = _dense(answers(net, data, unknown="catalog").stability, schema)
    unk = [schema.cards[v] for v in schema.object_vars]
    # f1 = c and f2 = x: no object (only e has f1 = c, and it has f2 = y)
    no_match = (2, 0, unk[2])
    assert not TrialCatalog.from_data(data).matching(no_match, unk).any()
    np.testing.assert_array_equal(cat[no_match], ind[no_match])
    # a complete feature vector nobody has is the independent answer too
    np.testing.assert_array_equal(cat[(2, 0, 0)], ind[(2, 0, 0)])
    # f2 = y alone matches b (0, 1, 0) and e (2, 1, 2): the catalog answer is their mixture,
    # which the network's own marginal (f1 independent of f2) is not
    assert np.abs(cat[(unk[0], 1, unk[2])] - ind[(unk[0], 1, unk[2])]).max() > 1e-3


def _wide(n_features):
    variables = [(f"f{k}", "object", ["a", "b", "c"]) for k in range(n_features)]
    variables += [("act", "action", ["x", "y"]), ("out", "effect", ["ok", "bad"])]
    return schema_toml("wide", variables, goal="out", state="ok", weights={"ok": 1, "bad": -1})


def test_a_catalog_answer_over_the_limit_falls_back_before_allocating(tmp_path, capsys):
    """14 three-state features: 4^14 · 3 · 2 cells > MAX_FACTOR_CELLS — the network answers
    with independent, says why, the table records it and query --info prints it."""
    schema = parse_schema(_wide(14))
    assert catalog_budget(schema, (14,), 2).startswith(f"{4 ** 14 * 3 * 2:,} cells")
    rng = np.random.default_rng(0)
    feats = rng.integers(0, 3, size=(8, 14))
    rows = [[*feats[k % 8], rng.integers(2), rng.integers(2)] for k in range(80)]
    data = dataset_from(schema, rows, [f"o{k % 8}" for k in range(80)])
    parents = [()] * schema.n
    parents[schema.goal_index] = (schema.index("f2"), schema.index("act"))
    net = fit_network(data, parents, name="two", method="hand")
    ans = answers(net, data, unknown="catalog")
    assert ans.record["unknown"] == "independent" and ans.record["requested"] == "catalog"
    assert "the limit is" in ans.record["fallback"] and "'two'" in ans.record["fallback"]
    assert ans.stability.values.shape == (4, 3, 2)
    # end to end
    (tmp_path / "w.toml").write_text(_wide(14))
    lines = ["object," + ",".join(f"f{k}" for k in range(14)) + ",act,out"]
    lines += [f"o{k % 8}," + ",".join(str(int(c) + 1) for c in r) for k, r in enumerate(rows)]
    (tmp_path / "w.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "w.msgpack"
    code = main(["build", "--schema", str(tmp_path / "w.toml"), "--data", str(tmp_path / "w.csv"),
                 "--out", str(out), "--networks", "k2", "--default", "k2", "--no-protocol",
                 "--unknown", "catalog", "-q"])
    text = capsys.readouterr().out
    assert code == 0 and "it answers with unknown = independent" in text
    t = load_table(out)
    rec = t.network_info("k2")["settings"]["unknown"]
    assert rec["unknown"] == "independent" and "cells" in rec["fallback"]
    assert t.provenance["params"]["unknown"] == "catalog"
    assert main(["query", "--info", "--table", str(out)]) == 0
    info = capsys.readouterr().out
    assert "unknown features: catalog" in info and "independent (fallback)" in info


def test_block_limits_refuse_before_the_cell_limit():
    """Rows beyond the table format's per-block limit are refused even under the cell limit."""
    schema = parse_schema(schema_toml("rows", [
        *[(f"f{k}", "object", ["a", "b", "c"]) for k in range(10)],
        ("g", "object", ["a", "b", "c", "d"]),
        ("act", "action", ["x", "y"]), ("out", "effect", ["ok", "bad"])]))
    points = 4 ** 10 * 5
    assert points * 2 < MAX_FACTOR_CELLS and points > 1 << 22
    assert f"{points:,} rows in one block" in catalog_budget(schema, (), 2)
    assert catalog_budget(parse_schema(SMALL), (3, 4), 3) is None


def _small_csv(tmp_path, data):
    s = data.schema
    lines = ["object," + ",".join(s.names)]
    lines += [f"{o}," + ",".join(str(int(c) + 1) for c in row) for o, row in zip(data.objects, data.values)]
    (tmp_path / "s.toml").write_text(SMALL)
    (tmp_path / "s.csv").write_text("\n".join(lines) + "\n")
    return tmp_path / "s.toml", tmp_path / "s.csv"


def test_catalog_builds_are_byte_identical_verified_and_recorded(tmp_path):
    from graspaff.schema import load_schema
    _, data = small_data()
    toml, csv = _small_csv(tmp_path, data)
    schema = load_schema(toml)
    kw = dict(data=csv, schema=schema, write=False)
    base = B.BuildSettings(networks=("k2", "en"), default="en", built_at=1, pea_prior="design")
    one, _ = B.rebuild("unused", base.replace(unknown="catalog"), **kw)
    two, _ = B.rebuild("unused", base.replace(unknown="catalog"), **kw)
    ind, _ = B.rebuild("unused", base.replace(unknown="independent"), **kw)
    assert one.data == two.data and one.data != ind.data
    params = one.table.provenance["params"]
    assert (params["unknown"], params["pea_prior"]) == ("catalog", "design")
    for name in ("k2", "en"):
        rec = one.table.network_info(name)["settings"]["unknown"]
        assert rec == {"unknown": "catalog", "pea_prior": "design", "catalog_objects": 5,
                       "catalog_trials": 114}
    # the runtime answers the catalog meaning (build verified every entry; spot-check one)
    t = one.table
    unk = [schema.cards[v] for v in schema.object_vars]
    got = np.array(t.stability_raw(t.object_index([None, 1, None]), t.action_index([0, 0]),
                                   t.network_index("en"))) / t.scale
    want = one.arrays[1].dense("stability", schema)[(unk[0], 1, unk[2], 0, 0)]
    assert np.abs(got - want).max() <= 1 / 65535 + 1e-12


def test_pea_prior_comes_from_option_else_schema_else_uniform(tmp_path, capsys):
    _, data = small_data()
    toml, csv = _small_csv(tmp_path, data)
    from graspaff.schema import load_schema
    kw = dict(data=csv, write=False)
    base = B.BuildSettings(networks=("k2",), built_at=1)
    r, _ = B.rebuild("unused", base, schema=load_schema(toml), **kw)
    assert r.table.provenance["params"]["pea_prior"] == "uniform"
    assert r.table.provenance["params"]["unknown"] == DEFAULT_UNKNOWN
    toml.write_text(SMALL.replace('state = "ok"', 'state = "ok"\npea_prior = "design"'))
    r, _ = B.rebuild("unused", base, schema=load_schema(toml), **kw)
    assert r.table.provenance["params"]["pea_prior"] == "design"
    r, _ = B.rebuild("unused", base.replace(pea_prior="uniform"), schema=load_schema(toml), **kw)
    assert r.table.provenance["params"]["pea_prior"] == "uniform"
    out = tmp_path / "t.msgpack"
    assert main(["build", "--schema", str(toml), "--data", str(csv), "--out", str(out),
                 "--networks", "k2", "--default", "k2", "-q"]) == 0
    capsys.readouterr()
    assert main(["query", "--info", "--table", str(out)]) == 0
    info = capsys.readouterr().out
    assert "PEA prior: design" in info and "unknown features: independent" in info
    assert main(["query", "1,1,?", "--table", str(out)]) == 0
    assert "unknown features: independent; PEA prior: design" in capsys.readouterr().out


@pytest.mark.parametrize("goal_line, key, allowed", [
    ('pea_prior = "random"', "goal.pea_prior", '"design" or "uniform"'),
    ("pea_prior = 1", "goal.pea_prior", '"design" or "uniform"'),
    ('prior = "uniform"', "goal.prior", "variable, state, weights, pea_prior"),
])
def test_goal_keys_are_validated(tmp_path, capsys, goal_line, key, allowed):
    text = SMALL.replace('state = "ok"', f'state = "ok"\n{goal_line}')
    with pytest.raises(SchemaError) as exc:
        parse_schema(text, source="s.toml")
    msg = str(exc.value)
    assert "\n" not in msg and repr(key) in msg and allowed in msg
    _, data = small_data()
    _, csv = _small_csv(tmp_path, data)
    (tmp_path / "s.toml").write_text(text)
    code = main(["build", "--schema", str(tmp_path / "s.toml"), "--data", str(csv),
                 "--out", str(tmp_path / "x.msgpack"), "--networks", "k2", "--default", "k2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "x.msgpack").exists()


def test_schema_pea_prior_keeps_the_digest_of_schemas_without_it():
    base = parse_schema(SMALL)
    with_key = parse_schema(SMALL.replace('state = "ok"', 'state = "ok"\npea_prior = "uniform"'))
    assert base.pea_prior is None and with_key.pea_prior == "uniform"
    assert "pea_prior" not in base.to_dict() and base.sha256() != with_key.sha256()
    assert type(base).from_dict(with_key.to_dict()) == with_key


def test_masked_loo_prefers_catalog_where_the_catalog_carries_the_feature():
    """A schema whose goal depends on f2 only, and a catalog in which f2 follows f1: with f2
    masked, the objects sharing f1 say what f2 is, the network's marginal does not."""
    schema = parse_schema(schema_toml("corr", [
        ("f1", "object", ["a", "b", "c"]), ("f2", "object", ["x", "y", "z"]),
        ("act", "action", ["l", "r"]), ("out", "effect", ["ok", "bad"])],
        goal="out", state="ok", weights={"ok": 1, "bad": -1}))
    rng = np.random.default_rng(4)
    rows, names = [], []
    p_ok = {0: 0.95, 1: 0.5, 2: 0.05}
    for k in range(12):
        f1 = k % 3
        f2 = f1 if k < 11 else (f1 + 1) % 3      # f2 = f1 but for one object
        for _ in range(20):
            rows.append([f1, f2, rng.integers(2), int(rng.random() > p_ok[f2])])
            names.append(f"o{k}")
    data = dataset_from(schema, rows, names)
    parents = [()] * schema.n
    parents[schema.goal_index] = (schema.index("f2"), schema.index("act"))
    net = fit_network(data, parents, name="f2", method="hand")
    res = masked_loo(data, {"f2": net})
    assert res.by_feature["f2"]["catalog"]["f2"] < res.by_feature["f2"]["independent"]["f2"] - 0.1
    assert res.by_feature["f2"]["catalog"]["f1"] == pytest.approx(res.by_feature["f2"]["independent"]["f1"])
    assert res.better() == "catalog" and res.matched.all()
    row = res.rows()[0]
    assert row[0] == "f2" and row[2] > row[3]


def test_build_options_offer_exactly_the_meanings_and_priors(capsys):
    import argparse

    from graspaff.compiler.commands import cmd_build
    from graspaff.compiler.infer.unknowns import PEA_PRIORS as PRIORS
    from graspaff.compiler.infer.unknowns import UNKNOWN_MEANINGS
    p = argparse.ArgumentParser()
    cmd_build.configure(p)
    acts = {a.dest: a for a in p._actions}
    assert set(acts["unknown"].choices) == set(UNKNOWN_MEANINGS)
    assert set(acts["pea_prior"].choices) == set(PRIORS)
    assert f"default {DEFAULT_UNKNOWN}" in acts["unknown"].help
    assert f"else {DEFAULT_PEA_PRIOR}" in acts["pea_prior"].help
    with pytest.raises(B.BuildError, match="--unknown 'maybe': allowed: independent, catalog"):
        B.rebuild("unused", B.DEFAULT_BUILD.replace(unknown="maybe"), write=False)
    with pytest.raises(SystemExit) as exc:     # the parser's own refusal, before any work
        main(["build", "--unknown", "maybe", "--dry-run"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1
    assert "graspaff build: --unknown: 'maybe' is not one of independent, catalog" in err


def test_pda_rows_over_the_limit_refuse_the_catalog_too():
    """Few goal-relevant action axes but many actions: the stability block would fit, the
    PDA/PEA rows (every object point × every action) would not."""
    schema = parse_schema(schema_toml("acts", [
        *[(f"f{k}", "object", ["a", "b", "c"]) for k in range(8)],
        *[(f"a{k}", "action", ["x", "y", "z"]) for k in range(5)],
        ("out", "effect", ["ok", "bad"])]))
    rng = np.random.default_rng(1)
    data = dataset_from(schema, rng.integers(0, 2, size=(40, schema.n)), "o")
    parents = [()] * schema.n
    parents[schema.goal_index] = (schema.index("f0"), schema.index("a0"))
    net = fit_network(data, parents, name="few", method="hand")
    assert catalog_budget(schema, (8,), 2) is None              # 4^8 · 4 · 2 cells
    assert catalog_budget(schema, (), 3 ** 5) is not None       # 4^8 · 243 cells
    rec = answers(net, data, unknown="catalog").record
    assert rec["unknown"] == "independent" and "the catalog PDA and PEA needs" in rec["fallback"]


def test_a_bad_pea_prior_is_refused_before_learning(monkeypatch):
    def never(*a, **k):
        raise AssertionError("learned before checking the PEA prior")
    monkeypatch.setattr(B.learning, "learn_models", never)
    with pytest.raises(B.BuildError, match="--pea-prior: PEA prior must be one of design, "
                                           "uniform, got 'flat'"):
        B.rebuild("unused", B.DEFAULT_BUILD.replace(pea_prior="flat"), write=False)
