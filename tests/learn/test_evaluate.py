"""Leave-one-object-out evaluation, KL, Friedman, Table 5 counts, uniform share, Table 12."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import entropy, friedmanchisquare

from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.evaluate.loo import (affordance_table, friedman, kl_bits, loo, medians,
                                        pea_pda_differences, rank_counts, uniform_share)
from graspaff.compiler.infer.inference import stability_table
from graspaff.compiler.evaluate.linkstrength import link_strengths, uncertainty_reduction
from graspaff.compiler.learn.params import fit_network

SPECS = {"DP": ("height", "rigidity", "texture", "grasp"), "K2": ("height", "grasp"),
         "EN": ("shape", "height", "rigidity", "texture", "grasp", "probe")}


@pytest.fixture(scope="module")
def data(schema, bundled_csv):
    return load_dataset(bundled_csv, schema)


def net_for(schema, data, name):
    pa = [()] * schema.n
    pa[schema.goal_index] = tuple(schema.index(p) for p in SPECS[name])
    return fit_network(data, pa, name=name, method=name.lower())


@pytest.fixture(scope="module")
def models(schema, data):
    return {k: net_for(schema, data, k) for k in SPECS}


@pytest.fixture(scope="module")
def cv(data, models):
    return loo(data, models)


def test_kl_bits_matches_scipy_and_zero_terms():
    p = np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.2, 0.3, 0.5]])
    q = np.array([[0.25, 0.25, 0.5], [0.5, 0.25, 0.25], [0.2, 0.3, 0.5]])
    got = kl_bits(p, q)
    np.testing.assert_allclose(got, [entropy(a, b, base=2) for a, b in zip(p, q)], atol=1e-12)
    np.testing.assert_allclose(got, [1.0, 1.0, 0.0], atol=1e-12)


def test_rank_counts_table5():
    kl = np.array([[1.0, 2.0, 3.0],    # A strictly
                   [2.0, 2.0, 3.0],    # A, B tie
                   [3.0, 1.0, 1.0],    # B, C tie
                   [5.0, 4.0, 0.5],    # C strictly
                   [1.0, 1.0, 1.0]])   # all tie
    smaller, equal = rank_counts(kl)
    assert smaller.tolist() == [1, 0, 1]
    assert equal.tolist() == [2, 3, 2]


def test_friedman_is_scipys_and_degenerate_cases():
    rng = np.random.default_rng(0)
    kl = rng.random((21, 3))
    stat, p = friedman(kl)
    ref = friedmanchisquare(kl[:, 0], kl[:, 1], kl[:, 2])
    assert (stat, p) == pytest.approx((ref.statistic, ref.pvalue))
    assert np.isnan(friedman(kl[:, :2])[1])
    np.testing.assert_allclose(medians(kl), np.median(kl, axis=0))


def test_loo_folds_are_independent_refits(schema, data, models, cv):
    objs = sorted(set(data.objects))
    assert [f.object for f in cv.folds] == objs and len(objs) == 21
    fold = next(f for f in cv.folds if f.object == "spindle")
    rows = np.asarray(data.objects) == "spindle"
    train = data.subset(~rows)
    # the fold prediction is an independent fit on the other objects' trials
    direct = stability_table(net_for(schema, train, "DP"))
    g, p = np.divmod(fold.actions, 2)
    q = np.array([direct[fold.features + (gi, pi)] for gi, pi in zip(g, p)])
    np.testing.assert_allclose(fold.q["DP"], q, atol=1e-15)
    # P is the held-out MLE, counted by hand
    vals = data.values[rows]
    for k, a in enumerate(fold.actions):
        sel = (vals[:, 5] * 2 + vals[:, 6]) == a
        want = np.bincount(vals[sel, 7], minlength=3) / sel.sum()
        np.testing.assert_allclose(fold.p[k], want)
        assert fold.n[k] == sel.sum()
    assert fold.kl["DP"] == pytest.approx(float(kl_bits(fold.p, q).sum()))
    assert len(fold.actions) == 8


def test_uniform_predictions_are_exactly_the_unsupported_ones(cv):
    for f in cv.folds:
        for m in cv.names:
            assert f.uniform[m] == bool((f.support[m] == 0).all()), (f.object, m)
    share = {m: uniform_share(cv, m) for m in cv.names}
    # more parents, more held-out objects with no similar training object
    assert share["K2"] <= share["DP"] <= share["EN"]
    assert share["EN"] > 0


def test_cv_summary_shapes_and_results(cv):
    kl = cv.kl_matrix()
    assert kl.shape == (21, 3) and (kl >= 0).all()
    smaller, _ = rank_counts(kl)
    best = kl.min(axis=1, keepdims=True)
    tied_objects = int(((kl <= best + 1e-9).sum(axis=1) > 1).sum())
    # every object has either one strictly best network or a tie for the best
    assert smaller.sum() + tied_objects == 21
    # and the strict winners are those of a plain loop over the objects
    for j in range(3):
        want = sum(1 for row in kl if all(row[j] < row[k] - 1e-9 for k in range(3) if k != j))
        assert smaller[j] == want


def test_affordance_table_and_table12(schema, models):
    rows = affordance_table(models["DP"], schema)
    assert [n for n, _ in rows] == [o.name for o in schema.catalog]
    for _, a in rows:
        assert a["pda"].sum() == pytest.approx(1.0) and a["pea"].sum() == pytest.approx(1.0)
    fake = [
        {"pea": np.full(4, 0.25), "pea_best": [0], "pda_best": [0], "pea_prob": 0.4, "pda_prob": 0.5,
         "pda_uniform": False},
        {"pea": np.full(4, 0.25), "pea_best": [1], "pda_best": [0, 1], "pea_prob": 0.3,
         "pda_prob": 0.25, "pda_uniform": True},
        {"pea": np.full(4, 0.25), "pea_best": [2], "pda_best": [0], "pea_prob": 0.9, "pda_prob": 0.1,
         "pda_uniform": False},
    ]
    t12 = pea_pda_differences(fake)
    assert t12["n"] == 2
    assert t12["mean"] == pytest.approx(-0.025)
    assert t12["std"] == pytest.approx(np.std([-0.1, 0.05], ddof=1))
    assert t12["mean_pea"] == pytest.approx(0.4) and t12["baseline"] == 0.25


def test_link_strengths_by_hand(schema, data, models):
    from graspaff.compiler.infer.inference import joint
    net = models["K2"]
    p = joint(net)
    # stability | height, grasp: I(height; S | grasp) from the joint by explicit sums
    pm = p.sum(axis=(0, 2, 3, 4, 6))  # height, grasp, stability
    pyz = pm.sum(axis=0)              # grasp, stability
    pz = pyz.sum(axis=1)
    pxz = pm.sum(axis=2)
    mi = sum(pm[x, z, y] * np.log2(pm[x, z, y] * pz[z] / (pxz[x, z] * pyz[z, y]))
             for x in range(2) for z in range(4) for y in range(3))
    hyz = -sum(pyz[z, y] * np.log2(pyz[z, y] / pz[z]) for z in range(4) for y in range(3))
    ls = {schema.names[l.parent]: l for l in link_strengths(net)}
    assert ls["height"].bits == pytest.approx(mi, abs=1e-12)
    assert ls["height"].percent == pytest.approx(100 * mi / hyz, abs=1e-9)
    red = uncertainty_reduction(net)
    ps = p.sum(axis=tuple(range(7)))
    hy = -(ps * np.log2(ps)).sum()
    pj = p.sum(axis=(0, 2, 3, 4, 6))
    hyg = -(pj * np.log2(pj / pj.sum(axis=2, keepdims=True))).sum()
    assert red == pytest.approx(100 * (1 - hyg / hy), abs=1e-9)
    # adding parents the data supports reduces more uncertainty
    assert uncertainty_reduction(models["DP"]) > red > 0
