"""Full-space exact inference against pgmpy's junction tree, and support counts by brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.infer.inference import (ext_shape, goal_distribution, joint, pea_table,
                                         stability_table, support_table)
from graspaff.compiler.learn.params import Ensemble, fit_network
from graspaff.schema import iter_points, parse_schema
from helpers import random_dataset, schema_toml

TOPOLOGIES = {
    # ground truth of the simulator, also what DP recovers
    "truth": {"stability": ("height", "rigidity", "texture", "grasp")},
    "k2": {"stability": ("height", "grasp")},
    "en": {"stability": ("shape", "height", "rigidity", "texture", "grasp", "probe")},
    # edges between object / action variables make "unknown" a real marginalisation
    "linked": {"stability": ("height", "texture", "grasp", "probe"), "height": ("shape",),
               "texture": ("shape", "height"), "probe": ("grasp",), "color": ("texture",)},
}


def parents_of(schema, spec):
    return [tuple(schema.index(p) for p in spec.get(n, ())) for n in schema.names]


@pytest.fixture(scope="module")
def data(schema, bundled_csv):
    return load_dataset(bundled_csv, schema)


LEARNED = ("learned-dp", "learned-k2", "learned-dp-observational")


@pytest.fixture(scope="module")
def nets(schema, data):
    # "linked" is fitted on observational rows so that its object-feature CPTs carry the
    # catalog's correlations.
    from graspaff.compiler.learn.structure import learn_structure
    out = {}
    for k, spec in TOPOLOGIES.items():
        d = data.observational() if k == "linked" else data
        out[k] = fit_network(d, parents_of(schema, spec), name=k, method="hand")
    # the structures the learners find on the bundled trials (DP without interventions
    # links object features to each other and to the effect)
    for k in LEARNED:
        method = k.split("-")[1]
        obs = k.endswith("observational")
        res = learn_structure(data, method, observational=obs)
        out[k] = fit_network(data.observational() if obs else data, res.parents, name=k, method=method)
    return out


def full_queries(schema):
    qvars = list(schema.object_vars) + list(schema.action_vars)
    cards = [schema.cards[v] for v in qvars]
    return [dict(zip(qvars, pt)) for pt in iter_points(cards)]


def table_rows(schema, table, queries):
    qvars = list(schema.object_vars) + list(schema.action_vars)
    return np.array([table[tuple(q.get(v, schema.cards[v]) for v in qvars)] for q in queries])


def partial_queries(schema, n, seed):
    rng = np.random.default_rng(seed)
    qvars = list(schema.object_vars) + list(schema.action_vars)
    out = []
    for _ in range(n):
        q = {}
        for v in qvars:
            if rng.random() < 0.55:
                q[v] = int(rng.integers(schema.cards[v]))
        out.append(q)
    # the corners: nothing known; only the grasp; everything but the probe
    out += [{}, {schema.index("grasp"): 2},
            {v: 0 for v in qvars if v != schema.index("probe")}]
    return out


def test_shapes_and_normalisation(schema, nets):
    tab = stability_table(nets["en"])
    assert tab.shape == ext_shape(schema) + (3,) == (5, 3, 4, 4, 4, 5, 3, 3)
    assert tab.dtype == np.float64
    np.testing.assert_allclose(tab.sum(axis=-1), 1.0, atol=1e-12)
    assert joint(nets["en"]).sum() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("topology", [*TOPOLOGIES, *LEARNED])
def test_every_object_point_equals_belief_propagation(schema, nets, topology):
    """Every one of the 216 object points, each with one seeded action of the 8: one pgmpy BP
    query each (the whole 216 x 8 space is the slow test below)."""
    from graspaff.compiler.pgmpy_adapter import reference_goal_queries
    qs = full_queries(schema)
    rng = np.random.default_rng(len(topology))
    qs = [qs[i * 8 + int(a)] for i, a in enumerate(rng.integers(0, 8, size=216))]
    assert len({tuple(q[v] for v in schema.object_vars) for q in qs}) == 216
    ours = table_rows(schema, stability_table(nets[topology]), qs)
    np.testing.assert_allclose(ours, reference_goal_queries(nets[topology], qs), rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("topology", [*TOPOLOGIES, *LEARNED])
def test_full_space_equals_belief_propagation(schema, nets, topology):
    """All 216 x 8 full-evidence queries, one pgmpy BP query each."""
    from graspaff.compiler.pgmpy_adapter import reference_goal_queries
    qs = full_queries(schema)
    assert len(qs) == 216 * 8
    ours = table_rows(schema, stability_table(nets[topology]), qs)
    np.testing.assert_allclose(ours, reference_goal_queries(nets[topology], qs), rtol=0, atol=1e-9)


@pytest.mark.parametrize("topology", [*TOPOLOGIES, *LEARNED])
def test_partial_evidence_equals_belief_propagation(schema, nets, topology):
    from graspaff.compiler.pgmpy_adapter import reference_goal_queries
    qs = partial_queries(schema, 200, seed=len(topology))
    ours = table_rows(schema, stability_table(nets[topology]), qs)
    np.testing.assert_allclose(ours, reference_goal_queries(nets[topology], qs), rtol=0, atol=1e-9)


def test_unknown_is_marginalised_not_averaged(schema, nets):
    """With shape → height, "height unknown" must weigh heights by P(height | shape)."""
    net = nets["linked"]
    tab = stability_table(net)
    s, t, g, p = 1, 0, 2, 0
    cpt_h = net.cpts[schema.index("height")][s]
    # texture depends on (shape, height), so both factors enter; compute by the joint.
    pj = joint(net).sum(axis=(2, 4))  # shape, height, texture, grasp, probe, stability
    w = pj[s, :, t, g, p, :].sum(axis=-1)
    expect = (pj[s, :, t, g, p, :]).sum(axis=0) / w.sum()
    got = tab[s, 2, 3, t, 3, g, p]
    np.testing.assert_allclose(got, expect, atol=1e-12)
    naive = tab[s, :2, 3, t, 3, g, p].mean(axis=0)
    assert np.abs(got - naive).max() > 1e-4, "unknown height was averaged uniformly"
    assert cpt_h.max() - cpt_h.min() > 0.05


def test_goal_distribution_any_target(schema, nets):
    from pgmpy.inference import BeliefPropagation

    from graspaff.compiler.pgmpy_adapter import _goal_component
    net = nets["linked"]
    model, keep = _goal_component(net)  # rigidity is isolated in "linked"
    assert "rigidity" not in keep
    bp = BeliefPropagation(model)
    ev = {schema.index("stability"): 2, schema.index("grasp"): 1}
    got = goal_distribution(net, ev, target=schema.index("texture"))
    f = bp.query(["texture"], evidence={"stability": "lost", "grasp": "small-power"},
                 show_progress=False)
    ref = [f.values[list(f.state_names["texture"]).index(s)]
           for s in schema.variable("texture").state_names]
    np.testing.assert_allclose(got, ref, atol=1e-9)
    with pytest.raises(ValueError):
        goal_distribution(net, {schema.index("stability"): 0})
    with pytest.raises(ValueError):
        goal_distribution(net, {0: 9})


def test_pea_table_is_bayes_rule(schema, nets):
    net = nets["linked"]
    probs = pea_table(net)
    assert probs.shape == (5, 3, 4, 4, 4, 8)
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0, atol=1e-12)
    # P(a | o, stable) by brute force over the joint for one partial object (color unknown)
    pj = joint(net).sum(axis=4)  # drop color
    o = (3, 1, 2, 0)
    num = pj[o][:, :, 0].reshape(-1)
    np.testing.assert_allclose(probs[o + (3,)], num / num.sum(), atol=1e-12)


def test_ensemble_averages_members(schema, data, nets):
    ens = Ensemble("BMA", "bma", schema, ((0.7, nets["truth"]), (0.3, nets["k2"])))
    np.testing.assert_allclose(stability_table(ens),
                               0.7 * stability_table(nets["truth"]) + 0.3 * stability_table(nets["k2"]),
                               atol=1e-15)
    np.testing.assert_array_equal(support_table(ens, data), support_table(nets["truth"], data))


@pytest.mark.parametrize("topology", ["truth", "k2", "en"])
def test_support_counts_by_brute_force(schema, data, nets, topology):
    sup = support_table(nets[topology], data)
    assert sup.shape == ext_shape(schema) and sup.dtype == np.int64
    qvars = list(schema.object_vars) + list(schema.action_vars)
    goal_pa = set(nets[topology].parents[schema.goal_index])
    rng = np.random.default_rng(1)
    for _ in range(150):
        pt = tuple(int(rng.integers(c)) for c in ext_shape(schema))
        match = np.ones(data.n_rows, dtype=bool)
        for v, x in zip(qvars, pt):
            if v in goal_pa and x < schema.cards[v]:
                match &= data.values[:, v] == x
        assert sup[pt] == match.sum(), pt
    assert sup[tuple(c - 1 for c in ext_shape(schema))] == data.n_rows  # all unknown


def test_novel_configuration_has_zero_support_and_prior_prediction(schema, data, nets):
    # (tall, hard, smooth) never occurs among the catalog objects: the truth network has
    # no trials for it and predicts the prior (uniform).
    sup = support_table(nets["truth"], data)
    tab = stability_table(nets["truth"])
    h, r, t = 1, 0, 0
    rows = (data.values[:, 1] == h) & (data.values[:, 2] == r) & (data.values[:, 3] == t)
    assert not rows.any()
    assert (sup[:, h, r, t, :, :4, :2] == 0).all()
    np.testing.assert_allclose(tab[0, h, r, t, 0, 0, 0], [1 / 3] * 3, atol=1e-12)


TWO_EFFECTS = schema_toml(
    "two",
    [("size", "object", ["s", "m", "l"]), ("hand", "action", ["a", "b"]),
     ("speed", "action", ["slow", "mid", "fast"]), ("slip", "effect", ["no", "yes"]),
     ("lift", "effect", ["up", "down"])],
    goal="lift", state="up", weights={"up": 2, "down": -1})


def test_other_schema_with_two_effects_and_three_actions():
    from graspaff.compiler.pgmpy_adapter import reference_goal_queries
    sch = parse_schema(TWO_EFFECTS)
    d = random_dataset(sch, 300, seed=3, objects="o")
    net = fit_network(d, [(), (), (), (0, 1), (3, 2)], name="x", method="hand")
    tab = stability_table(net)
    assert tab.shape == (4, 3, 4, 2)
    qs = [dict(zip((0, 1, 2), pt)) for pt in itertools.product(range(4), range(3), range(4))]
    qs = [{k: v for k, v in q.items() if v < sch.cards[k]} for q in qs]
    ours = table_rows(sch, tab, qs)
    np.testing.assert_allclose(ours, reference_goal_queries(net, qs), rtol=0, atol=1e-9)
