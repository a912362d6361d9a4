"""BDeu posterior-mean parameters: hand-computed values, pgmpy's estimator, ensembles."""

from __future__ import annotations

import numpy as np
import pytest

from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.learn.params import Ensemble, Network, fit_ensemble, fit_network, refit
from graspaff.schema import parse_schema
from helpers import dataset_from, schema_toml

TINY = schema_toml("tiny", [("a", "object", ["x", "y", "z"]), ("b", "action", ["p", "q"]),
                           ("e", "effect", ["ok", "bad"])],
                   goal="e", state="ok", weights={"ok": 1, "bad": -1})


def parents_of(schema, spec: dict[str, tuple[str, ...]]):
    return [tuple(schema.index(p) for p in spec.get(n, ())) for n in schema.names]


@pytest.fixture(scope="module")
def data(schema, bundled_csv):
    return load_dataset(bundled_csv, schema)


@pytest.fixture(scope="module")
def tiny():
    return parse_schema(TINY)


def tiny_data(schema, rows):
    return dataset_from(schema, rows, tuple("o%d" % r[0] for r in rows))


def test_hand_computed_bdeu_posterior_mean(tiny):
    # a=x (0) twice with e ok/bad; a=y once ok; a=z never (unobserved parent state).
    d = tiny_data(tiny, [[0, 0, 0], [0, 1, 1], [1, 0, 0], [0, 0, 0]])
    net = fit_network(d, [(), (), (0,)], name="t", method="hand", ess=6.0)
    # q = 3 parent states, r = 2: alpha_ijk = 6 / 6 = 1, alpha_ij = 2.
    cpt = net.cpts[2]
    assert cpt.shape == (3, 2)
    np.testing.assert_allclose(cpt[0], [(2 + 1) / (3 + 2), (1 + 1) / (3 + 2)], rtol=0, atol=1e-15)
    np.testing.assert_allclose(cpt[1], [2 / 3, 1 / 3], atol=1e-15)
    np.testing.assert_allclose(cpt[2], [0.5, 0.5], atol=1e-15)  # never seen: the prior
    # Roots intervened in every row: the design policy counts all rows (a: 3x, 1y, 0z).
    np.testing.assert_allclose(net.cpts[0], np.array([3 + 2, 1 + 2, 0 + 2]) / (4 + 6), atol=1e-15)


def test_interventional_policy_leaves_always_set_roots_flat(tiny):
    d = tiny_data(tiny, [[0, 0, 0], [0, 1, 1], [1, 0, 0]])
    net = fit_network(d, [(), (), (0,)], name="t", method="hand", ess=6.0, counts="interventional")
    np.testing.assert_allclose(net.cpts[0], [1 / 3] * 3, atol=1e-15)
    obs = fit_network(d.observational(), [(), (), (0,)], name="t", method="hand", ess=6.0,
                      counts="interventional")
    np.testing.assert_allclose(obs.cpts[0], np.array([2 + 2, 1 + 2, 2]) / (3 + 6), atol=1e-15)
    # The effect is never intervened: all three policies agree on it.
    for c in ("design", "all"):
        other = fit_network(d, [(), (), (0,)], name="t", method="hand", ess=6.0, counts=c)
        np.testing.assert_array_equal(other.cpts[2], net.cpts[2])


def test_every_state_present_and_rows_sum_to_one(schema, data):
    few = data.subset(np.flatnonzero(np.asarray(data.objects) == "pump"))
    net = fit_network(few, parents_of(schema, {"stability": ("shape", "texture", "grasp")}),
                      name="x", method="hand")
    assert net.cpts[schema.index("stability")].shape == (4, 3, 4, 3)
    for cpt in net.cpts:
        np.testing.assert_allclose(cpt.sum(axis=-1), 1.0, atol=1e-12)
        assert (cpt > 0).all()
    assert net.settings["ess"] == pytest.approx(0.1 * few.n_rows)


@pytest.mark.parametrize("spec", [
    {"stability": ("height", "rigidity", "texture", "grasp")},
    {"stability": ("height", "grasp")},
    {"stability": ("shape", "height", "rigidity", "texture", "grasp", "probe")},
    {"stability": ("texture", "grasp"), "height": ("shape",), "probe": ("grasp",)},
    {"stability": ("height", "grasp"), "color": ("stability", "texture"), "shape": ("color",)},
])
@pytest.mark.parametrize("counts", ["design", "interventional", "all"])
def test_matches_pgmpy_bdeu_estimator(schema, data, spec, counts):
    from graspaff.compiler.pgmpy_adapter import pgmpy_bdeu_cpts
    pa = parents_of(schema, spec)
    net = fit_network(data, pa, name="x", method="hand", counts=counts)
    ref = pgmpy_bdeu_cpts(data, pa, 0.1 * data.n_rows, counts=counts)
    for i, (ours, theirs) in enumerate(zip(net.cpts, ref)):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12, err_msg=schema.names[i])


def test_rejects_bad_structures(schema, data):
    pa = parents_of(schema, {"stability": ("grasp",), "grasp": ("stability",)})
    with pytest.raises(ValueError, match="cycle"):
        fit_network(data, pa, name="x", method="hand")
    with pytest.raises(ValueError, match="parent tuples"):
        fit_network(data, [()] * 3, name="x", method="hand")
    with pytest.raises(ValueError, match="positive"):
        fit_network(data, [()] * schema.n, name="x", method="hand", ess=0)


def test_ensemble_weights_cap_and_determinism(schema, data):
    a = parents_of(schema, {"stability": ("height", "rigidity", "texture", "grasp")})
    b = parents_of(schema, {"stability": ("height", "grasp")})
    c = parents_of(schema, {"stability": ("grasp",)})
    samples = [(a, 60), (b, 30), (c, 9), ([tuple(reversed(p)) for p in a], 1)]
    ens = fit_ensemble(data, samples, mass=0.9)
    # a and its reversed-order duplicate merge (61); b brings the cover to 91 % >= 90 %: stop.
    assert [w for w, _ in ens.members] == pytest.approx([61 / 91, 30 / 91])
    assert ens.settings["covered_mass"] == pytest.approx(0.91)
    assert ens.map_member.parents[schema.index("stability")] == (1, 2, 3, 5)
    assert ens.settings["distinct_dags"] == 3
    again = fit_ensemble(data, list(reversed(samples)), mass=0.9)
    assert [m.parents for _, m in again.members] == [m.parents for _, m in ens.members]
    full = fit_ensemble(data, samples, mass=1.0)
    assert sum(w for w, _ in full.members) == pytest.approx(1.0)
    assert len(full.members) == 3
    with pytest.raises(ValueError):
        Ensemble("x", "bma", schema, ((0.5, ens.map_member),))


def test_refit_keeps_structure_and_changes_counts(schema, data):
    pa = parents_of(schema, {"stability": ("height", "grasp")})
    net = fit_network(data, pa, name="K2", method="k2")
    half = data.subset(np.arange(data.n_rows) % 2 == 0)
    again = refit(net, half)
    assert isinstance(again, Network) and again.parents == net.parents
    direct = fit_network(half, pa, name="K2", method="k2")
    for x, y in zip(again.cpts, direct.cpts):
        np.testing.assert_array_equal(x, y)
    assert again.settings["n_rows"] == half.n_rows


def test_design_cpt_ignores_observed_parents_of_chosen_variables(schema, data):
    """stability → color: the experimenter chose the color, so the trials cannot say how
    stability would change it; the edge is inert and P(color | texture) is the catalog's."""
    from graspaff.compiler.infer.inference import stability_table
    spec = {"stability": ("height", "grasp"), "color": ("stability", "texture")}
    net = fit_network(data, parents_of(schema, spec), name="x", method="hand")
    cpt = net.cpts[schema.index("color")]
    assert cpt.shape == (3, 3, 3)
    for s_ in range(3):
        np.testing.assert_array_equal(cpt[s_], cpt[0])
    ess = 0.1 * data.n_rows
    t, c = data.values[:, 3], data.values[:, 4]
    for tex in range(3):
        counts = np.bincount(c[t == tex], minlength=3)
        np.testing.assert_allclose(cpt[0, tex], (counts + ess / 9) / (counts.sum() + ess / 3))
    # so full-evidence predictions do not depend on color at all
    tab = stability_table(net)
    for col in range(3):
        np.testing.assert_allclose(tab[:4, :2, :3, :3, col], tab[:4, :2, :3, :3, 0], atol=1e-15)
    # without interventions the same edge is an ordinary observational CPT
    obs = fit_network(data.observational(), parents_of(schema, spec), name="x", method="hand")
    assert np.abs(obs.cpts[schema.index("color")][0] - obs.cpts[schema.index("color")][2]).max() > 0.01
