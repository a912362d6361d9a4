"""PDA (eq. 4 with the shift), PEA (eq. 5), grasp-level aggregation and Table 7."""

from __future__ import annotations

import numpy as np
import pytest

from graspaff.compiler.infer.affordances import (action_codes, action_label, best_actions,
                                           influential_actions, object_affordance,
                                           outcome_summary, pda, pea, reduce_pea, tied_label)
from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.infer.inference import stability_table
from graspaff.compiler.learn.params import Network, fit_network
from graspaff.schema import parse_schema
from helpers import schema_toml

W = (3.0, -1.0, -4.0)

MINI = schema_toml("mini", [("obj", "object", ["o1", "o2"]),
                           ("grasp", "action", ["g1", "g2", "g3"]),
                           ("probe", "action", ["p1", "p2"]),
                           ("s", "effect", ["stable", "unstable", "lost"])],
                   goal="s", state="stable", weights={"stable": 3, "unstable": -1, "lost": -4})


def test_pda_hand_values():
    stab = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    # scores 3 and -4; shifted 7 and 0
    np.testing.assert_allclose(pda(stab, W), [1.0, 0.0])
    stab = np.array([[0.5, 0.0, 0.5], [0.5, 0.0, 0.5], [0.5, 0.5, 0.0]])
    # the thesis's second example: scores -0.5, -0.5, 1.0 → shifted 0, 0, 1.5
    np.testing.assert_allclose(pda(stab, W), [0.0, 0.0, 1.0])
    stab = np.array([[0.6, 0.3, 0.1], [0.2, 0.5, 0.3], [0.3, 0.3, 0.4]])
    s = np.array([1.8 - 0.3 - 0.4, 0.6 - 0.5 - 1.2, 0.9 - 0.3 - 1.6])  # 1.1, -1.1, -1.0
    np.testing.assert_allclose(pda(stab, W), (s - s.min()) / (s - s.min()).sum(), atol=1e-15)
    np.testing.assert_allclose(pda(stab, W), [2.2 / 2.3, 0.0, 0.1 / 2.3], atol=1e-15)


def test_pda_all_equal_is_uniform_and_broadcasts():
    same = np.tile([0.2, 0.3, 0.5], (8, 1))
    np.testing.assert_allclose(pda(same, W), [1 / 8] * 8)
    batch = np.stack([same, np.array([[1, 0, 0]] + [[0, 0, 1]] * 7, dtype=float)])
    out = pda(batch, W)
    assert out.shape == (2, 8)
    np.testing.assert_allclose(out[0], 1 / 8)
    np.testing.assert_allclose(out[1], [1] + [0] * 7)
    with pytest.raises(ValueError):
        pda(same, (1.0, 2.0))


def test_pda_dvd_like_one_action_best_among_bad_ones():
    # every grasp loses the object except one that is mostly unstable (thesis 6.4): 1.0
    stab = np.array([[0.0, 0.8, 0.2], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(pda(stab, W), [1.0, 0.0, 0.0, 0.0])
    # PEA sees no stable outcome anywhere and cannot tell them apart
    assert best_actions(stab[:, 0]) == [0, 1, 2, 3]


def _mini_network(stab_by_action: np.ndarray, p_action: np.ndarray) -> Network:
    """obj → nothing; grasp, probe roots; s | obj, grasp, probe given explicitly."""
    sch = parse_schema(MINI)
    cpt_s = np.empty((2, 3, 2, 3))
    cpt_s[0] = stab_by_action.reshape(3, 2, 3)
    cpt_s[1] = 1 / 3
    pg = p_action.reshape(3, 2).sum(axis=1)
    pp = (p_action.reshape(3, 2) / pg[:, None])
    assert np.allclose(pp, pp[0])  # independent roots
    return Network("m", "hand", sch, ((), (), (), (0, 1, 2)),
                   (np.array([0.5, 0.5]), pg, pp[0], cpt_s))


def test_pea_is_bayes_rule_with_action_prior():
    stab = np.array([[0.5, 0.3, 0.2], [0.5, 0.3, 0.2], [0.2, 0.2, 0.6],
                     [0.2, 0.2, 0.6], [0.9, 0.1, 0.0], [0.1, 0.1, 0.8]])
    pg = np.array([0.2, 0.4, 0.4])
    pp = np.array([0.5, 0.5])
    pa = (pg[:, None] * pp[None, :]).ravel()
    net = _mini_network(stab, pa)
    probs, best = pea(net)
    want = stab[:, 0] * pa / (stab[:, 0] * pa).sum()
    np.testing.assert_allclose(probs[0], want, atol=1e-12)
    assert best[0] == 4 and action_codes(net.schema, 4) == (2, 0) and action_label(net.schema, 4) == "3,1"
    # unknown object: P(a | S=stable) mixes both objects by P(obj)
    num = 0.5 * stab[:, 0] * pa + 0.5 * (1 / 3) * pa
    np.testing.assert_allclose(probs[2], num / num.sum(), atol=1e-12)


def test_grasp_level_aggregation_when_probe_has_no_influence():
    stab = np.repeat(np.array([[0.7, 0.2, 0.1], [0.2, 0.3, 0.5], [0.1, 0.1, 0.8]]), 2, axis=0)
    pg = np.array([0.3, 0.3, 0.4])
    pa = (pg[:, None] * np.array([0.5, 0.5])).ravel()
    net = _mini_network(stab, pa)
    tab = stability_table(net)
    assert influential_actions(tab, net.schema) == (1,)  # grasp only
    aff = object_affordance(net, (0,))
    assert aff["keep"] == (1,)
    np.testing.assert_allclose(aff["pda"], pda(stab[::2], W))
    want = stab[::2, 0] * pg / (stab[::2, 0] * pg).sum()
    np.testing.assert_allclose(aff["pea"], want, atol=1e-12)
    assert aff["pea_label"] == "1" and aff["pda_label"] == "1"
    # object o2 has the flat prior for every action: PDA is "ALL"
    aff2 = object_affordance(net, (1,))
    assert aff2["pda_label"] == "ALL" and aff2["pda_uniform"]
    np.testing.assert_allclose(aff2["pda"], 1 / 3)
    # the full action space is kept when asked
    full = object_affordance(net, (0,), keep=(1, 2))
    assert len(full["pda"]) == 6 and full["pda_label"] == "1,1; 1,2"


def test_reduce_pea_and_tie_labels():
    sch = parse_schema(MINI)
    p = np.array([0.1, 0.2, 0.3, 0.1, 0.15, 0.15])
    np.testing.assert_allclose(reduce_pea(p, sch, (1,)), [0.3, 0.4, 0.3])
    np.testing.assert_allclose(reduce_pea(p, sch, (2,)), [0.55, 0.45])
    assert tied_label(sch, np.array([0.3, 0.4, 0.3]), (1,)) == "2"
    assert tied_label(sch, np.array([0.4, 0.2, 0.4]), (1,)) == "1; 3"
    assert tied_label(sch, np.full(6, 1 / 6)) == "ALL"


def test_outcome_summary_table7():
    stab = np.array([[0.2, 0.3, 0.5], [0.3, 0.1, 0.6], [0.25, 0.45, 0.30], [0.9, 0.1, 0.0]])
    mean, std = outcome_summary(stab, [0, 1, 2])
    np.testing.assert_allclose(mean, [0.25, 0.85 / 3, 1.4 / 3])
    # sample STD by hand for 'stable': values .2 .3 .25, mean .25, squares .0025 .0025 0
    assert std[0] == pytest.approx(np.sqrt(0.005 / 2))
    _, pop = outcome_summary(stab, [0, 1, 2], ddof=0)
    assert pop[0] == pytest.approx(np.sqrt(0.005 / 3))


def test_bundled_data_dp_like_network_reports_grasps(schema, bundled_csv):
    data = load_dataset(bundled_csv, schema)
    pa = [()] * schema.n
    pa[schema.goal_index] = tuple(schema.index(n) for n in ("height", "rigidity", "texture", "grasp"))
    net = fit_network(data, pa, name="DP", method="dp")
    tab = stability_table(net)
    assert influential_actions(tab, schema) == (schema.index("grasp"),)
    en = list(pa)
    en[schema.goal_index] = tuple(schema.index(n) for n in schema.engineered_parents()["stability"])
    net_en = fit_network(data, en, name="EN", method="en")
    assert influential_actions(stability_table(net_en), schema) == (5, 6)
    spindle = schema.catalog_object("spindle").features
    aff = object_affordance(net, spindle)
    assert len(aff["pda"]) == 4 and aff["pda"].sum() == pytest.approx(1.0)
    # PDA over grasps equals eq. 4 applied to the (probe-invariant) grasp rows
    rows = tab[spindle + (slice(0, 4), 0)]
    np.testing.assert_allclose(aff["pda"], pda(rows, schema.weights), atol=1e-12)
