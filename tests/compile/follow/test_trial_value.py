"""The stored choice's value (compiler/infer/choice/trial_value.py) against brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from graspaff.compiler.infer.choice.trial_value import (family_alternatives, predictive_gain,
                                                 relevant_effects, trial_values)


def _log_loss_drop(alpha):
    """E_x [ E_y -log p(y | α) - E_y -log p(y | α + e_x) ] by enumeration (bits): one label
    x's expected reduction of the next label y's log loss (the Bayes risk)."""
    a = np.asarray(alpha, float)
    p = a / a.sum()
    before = -(p * np.log2(p)).sum()
    after = 0.0
    for x in range(len(a)):
        b = a.copy()
        b[x] += 1
        # y drawn from the predictive after x (exchangeability): Bayes risk = its entropy
        q = b / b.sum()
        after += p[x] * -(q * np.log2(q)).sum()
    return before - after


@pytest.mark.parametrize("alpha", [(1.0, 1.0), (0.3, 2.0, 5.0), (10.0, 1.0, 0.1, 4.0), (50.0, 49.0)])
def test_predictive_gain_is_the_expected_log_loss_drop(alpha):
    assert float(predictive_gain(np.array(alpha))) == pytest.approx(_log_loss_drop(alpha), rel=1e-10)


def test_predictive_gain_shrinks_with_counts_and_is_nonnegative():
    g = [float(predictive_gain(np.array([1.0 + n, 1.0 + n]))) for n in range(0, 50, 7)]
    assert all(x >= 0 for x in g) and g == sorted(g, reverse=True)


def test_trial_values_brute_force_on_a_two_feature_schema():
    """Two binary features, a ternary goal; the value of each candidate recomputed by
    hand: the rows it labels, each worth g(row) times the queries that read it."""
    rng = np.random.default_rng(3)
    cards = (2, 2, 3)
    vals = rng.integers(0, 2, size=(40, 3))
    vals[:, 2] = rng.integers(0, 3, size=40)
    fams = {2: [((0,), 0.7), ((0, 1), 0.3)]}
    ess = 4.0
    pts = np.array([[a, b, 0] for a in range(2) for b in range(2)])
    v = trial_values(vals, cards, fams, ess, pts[:, None, :], np.ones((4, 1)),
                     pts[:, None, :], np.ones((4, 1)))
    for k, (a, b, _) in enumerate(pts):
        want = 0.0
        for parents, w in fams[2]:
            q = math.prod(cards[p] for p in parents)
            match = np.all([vals[:, p] == (a, b)[p] for p in parents], axis=0)
            counts = np.bincount(vals[match, 2], minlength=3) + ess / (q * 3)
            reach = sum(all((x, y)[p] == (a, b)[p] for p in parents) for x, y, _ in pts)
            want += w * reach * _log_loss_drop(counts)
        assert v[k] == pytest.approx(want, rel=1e-10)


def test_family_alternatives_are_the_normalised_bdeu_posterior():
    from graspaff.compiler.learn.bdeu import bdeu_local
    rng = np.random.default_rng(1)
    vals = rng.integers(0, 2, size=(60, 3))
    vals[:, 2] = (vals[:, 0] ^ (rng.random(60) < 0.1)).astype(int)   # 2 follows 0
    alts = family_alternatives(vals, (2, 2, 2), 2, [0, 1], structure_ess=10.0, max_parents=2, top=8)
    scores = {s: bdeu_local(vals, (2, 2, 2), 2, s, 10.0) for s in [(), (0,), (1,), (0, 1)]}
    z = np.logaddexp.reduce(list(scores.values()))
    got = dict(alts)
    for s, sc in scores.items():
        assert got[s] == pytest.approx(math.exp(sc - z), rel=1e-9)
    assert alts[0][0] in ((0,), (0, 1))
    assert sum(w for _, w in alts) == pytest.approx(1.0)


def test_relevant_effects_are_the_goal_and_its_effect_ancestors_in_order():
    parents = [(), (), (0,), (2, 1), (2,)]          # 3 <- 2 <- 0; 4 <- 2 (not an ancestor of 3)
    assert relevant_effects((2, 3, 4), 3, parents) == [2, 3]
    assert relevant_effects((2, 3, 4), 2, parents) == [2]


@pytest.mark.parametrize("spec", ["grasp", "gen:3", "gen:11"])
def test_the_benchs_cheap_learner_answers_as_fit_network(spec):
    """tests/bench/learn/exploration_sim.py's incremental learner (counts per label, closed-form
    BDeu) against fit_network + the compiler's variable elimination, on a learned DAG."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "learn"))
    import exploration_sim as S
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.infer.inference import stability_compact
    from graspaff.compiler.learn.params import fit_network
    w = S.world_of(spec)
    labels = S.Labels(w, 0)
    n_pairs = len(w.objects) * len(w.actions)
    learner = S.Learner(w, "k2", 40, 130)
    for t in range(130):
        learner.add(labels.draw(t * 7 % n_pairs))
    sch = w.schema
    flags = np.array([v.intervened for v in sch.variables], dtype=bool)
    ds = Dataset(sch, learner.data.copy(), np.broadcast_to(flags, learner.data.shape).copy(),
                 ("",) * learner.n)
    comp = stability_compact(fit_network(ds, learner.parents, name="k2", method="k2"))
    pts = w.points()
    want = np.array([comp.at(tuple(p[list(sch.object_vars)]) + tuple(p[list(sch.action_vars)]))
                     for p in pts])
    assert np.allclose(learner.predict(pts), want, atol=1e-12)


def test_the_table_stores_the_value_the_bench_chooses_by():
    """The same choice everywhere: the table's value (trial_table.value_compact, from the
    fitted Network) equals the bench's (exploration_sim's counts) at every catalog point."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "learn"))
    import bench_exploration as B
    import exploration_sim as S
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.infer.choice.trial_table import value_compact
    from graspaff.compiler.learn.params import fit_network
    w = S.world_of("grasp")
    labels = S.Labels(w, 1)
    learner = S.Learner(w, "k2", 60, 150)
    n_pairs = len(w.objects) * len(w.actions)
    for t in range(150):
        learner.add(labels.draw(t * 5 % n_pairs))
    chooser = B.Chooser(w, learner)
    got = chooser.values()
    sch = w.schema
    flags = np.array([v.intervened for v in sch.variables], dtype=bool)
    ds = Dataset(sch, learner.data.copy(), np.broadcast_to(flags, learner.data.shape).copy(),
                 ("",) * learner.n)
    comp = value_compact(fit_network(ds, learner.parents, name="k2", method="k2"), ds.values)
    pts = w.points()
    want = np.array([comp.at(tuple(p[list(sch.object_vars)]) + tuple(p[list(sch.action_vars)]))[0]
                     for p in pts])
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)
    assert got.max() > 0 and len(np.unique(np.round(got, 9))) > 1


def test_fluid_values_closed_form_equals_the_loss_recomputed_per_candidate():
    """The goal-only closed form of fluid_values against recomputing the whole held-out
    loss with each candidate's expected counts (the general path)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "learn"))
    import exploration_sim as S
    from graspaff.compiler.infer.choice.trial_value import fluid_values
    w = S.world_of("grasp")
    truth = w.true_goal()
    labels = S.Labels(w, 2)
    learner = S.Learner(w, "k2", 50, 120)
    for t in range(120):
        learner.add(labels.draw(t * 11 % 168))
    codes, prob = w.outcomes()
    args = (learner.counts, learner.parents, learner.order, w.schema.cards, learner.ess(121),
            w.schema.goal_index, codes, prob, w.points(), truth)
    fast, slow = fluid_values(*args), fluid_values(*args, closed_form=False)
    assert learner.order == [w.schema.goal_index]
    assert np.allclose(fast, slow, rtol=1e-9, atol=1e-9) and np.ptp(fast) > 0


def _bench():
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "learn"))
    import bench_exploration as B
    import exploration_sim as S
    return B, S


def test_exact_oracle_losses_equal_a_per_label_recount():
    """bench_exploration.exact_losses (labels grouped by the rows they reach, counts
    overridden) against adding each label to a copy of the learner and recomputing the
    held-out loss, on gen:3 whose goal has an effect parent."""
    import copy
    B, S = _bench()
    w = S.world_of("gen:3")
    labels = S.Labels(w, 2)
    learner = S.Learner(w, "truth", 50, 200)
    n_pairs = len(w.objects) * len(w.actions)
    for t in range(60):
        learner.add(labels.draw(t * 3 % n_pairs))
    pts, truth = w.points(), w.true_goal()
    codes, prob = w.outcomes()
    got = B.exact_losses(learner, pts, codes, prob, truth)
    for p in (0, 7, n_pairs - 1):
        want = 0.0
        for j in np.flatnonzero(prob[p] > 0):
            other = copy.deepcopy(learner)
            other.add(codes[p, j])
            want += prob[p, j] * S.log_loss(other.predict(pts), truth)
        assert got[p] == pytest.approx(want, rel=1e-10)


def test_posterior_draws_are_a_function_of_the_data_and_approach_the_truth():
    """The posterior policy: the same data give the same pick; with many balanced labels
    its drawn network's P(goal | o, a) is close to the truth (the draw is a posterior
    draw, not the learner's own answer)."""
    B, S = _bench()
    w = S.world_of("gen:11")
    labels = S.Labels(w, 3)
    n_pairs = len(w.objects) * len(w.actions)
    learner = S.Learner(w, "truth", 50, 3000)
    for t in range(3000):             # ~56 labels per pair
        learner.add(labels.draw(t % n_pairs))
    a, b = B.Posterior(w, learner, 2), B.Posterior(w, learner, 2)
    assert a.pick() == b.pick()
    rng = np.random.default_rng(0)
    _, _, drawn = a._draw(rng)
    truth = w.true_goal()
    # as close as the learner's own answer, up to the draw's spread (the learner shrinks
    # with ESS 10 % of the trials, so neither is exact)
    err_learner = np.abs(learner.predict(w.points()) - truth).mean()
    assert np.abs(drawn - truth).mean() < 1.5 * err_learner
    assert S.log_loss(drawn, truth) - S.entropy_floor(truth) < 0.05


def test_the_plugin_policy_scores_against_the_shrunk_per_pair_frequencies():
    """bench_exploration.Plugin: its plug-in truth is each pair's goal frequencies (recounted
    here from the learner's data) shrunk toward the learner's answer with ``m`` labels'
    weight; its labels carry that goal distribution; its pick is the exact criterion's
    argmin under it."""
    B, S = _bench()
    w = S.world_of("gen:3")
    labels = S.Labels(w, 4)
    pts = w.points()
    n_pairs = len(pts)
    learner = S.Learner(w, "k2", 50, 200)
    plug = B.Plugin(w, learner, m=3.0)
    for t in range(120):
        p = (t * 7) % n_pairs if t < 80 else t % 5
        lab = labels.draw(p)
        plug.label(p, lab)
        learner.add(lab)
    codes, prob, truth = plug.plugin()
    sch = w.schema
    g, cols = sch.goal_index, list(sch.object_vars) + list(sch.action_vars)
    pred = learner.predict(pts)
    for p in (0, 3, 11, n_pairs - 1):
        rows = learner.data[(learner.data[:, cols] == pts[p, cols]).all(axis=1)]
        freq = np.bincount(rows[:, g], minlength=truth.shape[1])
        assert truth[p] == pytest.approx((freq + 3.0 * pred[p]) / (len(rows) + 3.0), abs=1e-12)
    assert prob.sum(axis=1) == pytest.approx(np.ones(n_pairs), abs=1e-12)
    for k in range(truth.shape[1]):
        assert (prob * (codes[:, :, g] == k)).sum(axis=1) == pytest.approx(truth[:, k], abs=1e-12)
    assert plug.pick() == int(np.argmin(B.exact_losses(learner, pts, codes, prob, truth)))
