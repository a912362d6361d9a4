"""Curiosity: expected information gain under a Dirichlet posterior, checked against scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from graspaff.trials import Trial
from graspaff.tui.plan import action_index
from graspaff.tui.suggest import (Candidate, digamma, dirichlet_entropy,
                                  expected_information_gain,
                                  expected_information_gain_direct, suggest)


@pytest.mark.parametrize("x", [1e-3, 0.3, 1.0, 2.5, 9.99, 10.0, 47.0, 1e4])
def test_digamma_matches_scipy(x):
    assert digamma(x) == pytest.approx(special.digamma(x), abs=1e-12)


@pytest.mark.parametrize("alpha", [(1, 1, 1), (2.5, 0.5, 7), (30, 1, 1), (0.2, 0.3)])
def test_dirichlet_entropy_matches_scipy(alpha):
    assert dirichlet_entropy(alpha) == pytest.approx(stats.dirichlet(alpha).entropy(), abs=1e-10)


@pytest.mark.parametrize("alpha", [(1, 1, 1), (4, 4, 1), (11, 1, 1), (0.5, 2, 3, 1)])
def test_gain_equals_expected_entropy_drop(alpha):
    assert expected_information_gain(alpha) == pytest.approx(
        expected_information_gain_direct(alpha), abs=1e-10)


@pytest.mark.parametrize("a, b", [(1, 1), (3, 1), (0.5, 4)])
def test_gain_against_numerical_integration_beta(a, b):
    # I(s; θ) = H(E θ) − ∫ Beta(θ; a, b) H_bin(θ) dθ, integrated numerically.
    p = a / (a + b)
    h_pred = -(p * math.log(p) + (1 - p) * math.log(1 - p))

    def h(t):
        return -(t * math.log(t) + (1 - t) * math.log(1 - t)) if 0 < t < 1 else 0.0
    e_h, _ = integrate.quad(lambda t: stats.beta.pdf(t, a, b) * h(t), 0, 1, limit=200)
    assert expected_information_gain((a, b)) == pytest.approx(h_pred - e_h, abs=1e-7)


def test_gain_monte_carlo_three_states():
    alpha = np.array([3.0, 2.0, 1.0])
    theta = np.random.default_rng(0).dirichlet(alpha, size=200_000)
    e_h = float(np.mean(-np.sum(theta * np.log(theta), axis=1)))
    p = alpha / alpha.sum()
    mc = float(-(p * np.log(p)).sum()) - e_h
    assert expected_information_gain(tuple(alpha)) == pytest.approx(mc, abs=2e-3)


def test_gain_prefers_fewer_and_disagreeing_labels():
    # Same number of labels: split outcomes teach more than consistent ones.
    assert expected_information_gain((4, 4, 1)) > expected_information_gain((7, 1, 1))
    # More labels of the same kind: less to learn.
    assert expected_information_gain((2, 1, 1)) > expected_information_gain((5, 1, 1))
    assert expected_information_gain((1, 1, 1)) > expected_information_gain((2, 1, 1))


def _trial(schema, obj, action, state, features=None):
    feats = features or schema.catalog_object(obj).features
    codes = [0] * schema.n
    for i, f in zip(schema.object_vars, feats):
        codes[i] = f
    codes[schema.action_vars[0]], codes[schema.action_vars[1]] = action
    codes[schema.goal_index] = state
    return Trial(codes=tuple(codes), object=obj)


def _constructed(schema):
    """Every cup/dvd action has 8 consistent labels, except cup × (2, 1): stable, lost."""
    trials = []
    for obj in ("cup", "dvd"):
        for g in range(4):
            for p in range(2):
                if (obj, g, p) == ("cup", 2, 1):
                    trials += [_trial(schema, obj, (g, p), 0), _trial(schema, obj, (g, p), 2)]
                else:
                    trials += [_trial(schema, obj, (g, p), (g + p) % 3)] * 8
    return trials


def test_suggestion_picks_the_uncertain_cell(schema):
    trials = _constructed(schema)
    cands = [Candidate(o, schema.catalog_object(o).features, a)
             for o in ("cup", "dvd") for a in range(schema.n_actions())]
    ranked = suggest(schema, trials, cands)
    best = ranked[0]
    assert (best.candidate.object, best.candidate.action) == ("cup", action_index(schema, (2, 1)))
    assert best.counts == (1, 0, 1)
    assert best.predictive == pytest.approx((2 / 5, 1 / 5, 2 / 5))
    assert best.gain == pytest.approx(expected_information_gain((2, 1, 2)))
    assert "cup" in best.reason and "large-precision/up-down" in best.reason
    assert "stable 1, lost 1" in best.reason and "least certain of 16 cases" in best.reason
    assert "disagree" in best.reason and "nats" not in best.reason
    assert all(s.gain <= best.gain for s in ranked)
    # An unseen cell beats everything: 0 labels is the least certain.
    ranked = suggest(schema, trials, cands + [Candidate("pump", schema.catalog_object("pump")
                                                        .features, 0)])
    assert ranked[0].candidate.object == "pump" and ranked[0].counts == (0, 0, 0)


def test_pooling_by_goal_parents_shares_labels(schema):
    # brush and drumsticks share features; cube differs from a recoloured cube in colour only.
    cube = schema.catalog_object("cube").features
    dark_cube = cube[:4] + (2,)
    trials = [_trial(schema, "cube", (0, 0), 0)] * 6
    cands = [Candidate("cube", cube, 0), Candidate("darkcube", dark_cube, 0)]
    full = suggest(schema, trials, cands)
    assert full[0].candidate.object == "darkcube"  # its own cell is empty
    no_color = [i for i in schema.object_vars + schema.action_vars
                if schema.names[i] != "color"]
    pooled = suggest(schema, trials, cands, pool=no_color)
    assert pooled[0].counts == pooled[1].counts == (6, 0, 0)
    assert pooled[0].candidate.object == "cube"  # tie → candidate order
    assert "differ only in color)" in pooled[0].reason
    assert "differ only" not in full[0].reason and "never tried" in full[0].reason


def test_ties_follow_candidate_order_and_bad_alpha(schema):
    cands = [Candidate("dvd", schema.catalog_object("dvd").features, a) for a in (5, 2, 7)]
    assert [s.candidate.action for s in suggest(schema, [], cands)] == [5, 2, 7]
    with pytest.raises(ValueError, match="alpha"):
        suggest(schema, [], cands, alpha=0)
