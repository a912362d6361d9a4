"""The intervals beyond the tried cells (issue 33): the saturated family with the structure's
answer as its prior (compiler/infer/extrapolation.py), the population prior of trial-less
goal rows and their shared draws (compiler/infer/uncertainty.py). Checked against
independent computations (scipy's beta-binomial, counts by hand), never against the code
itself; the coverage they buy is measured in tests/bench/infer/bench_intervals.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from graspaff.compiler.infer import posterior_draws as U
from graspaff.compiler.infer.extrapolation import STRENGTH_GRID, fit_hierarchy
from graspaff.compiler.learn.bootstrap import saturated_network
from graspaff.compiler.learn.params import fit_network


def _net(data, *names, name="t"):
    s = data.schema
    parents = [()] * s.n
    parents[s.goal_index] = tuple(sorted(s.index(n) for n in names))
    return fit_network(data, parents, name=name, method="hand")


def _median(h):
    return float(np.exp(np.interp(0.5, np.cumsum(h.weights), np.log(h.strengths))))


def test_the_strength_is_large_for_the_true_parents_and_small_without_the_action(bundled_dataset):
    """The simulator's truth: stability given height, rigidity, texture and grasp. Held-out
    objects agree with that structure (bundled trials: m's median 15, 90 % range 3.5–5 864)
    and not with one that ignores the grasp or the height (medians below 1)."""
    data = bundled_dataset
    right = _net(data, "height", "rigidity", "texture", "grasp")
    wrong = _net(data, "rigidity", "texture")
    h_right = fit_hierarchy(data, right, saturated_network(data, right))
    h_wrong = fit_hierarchy(data, wrong, saturated_network(data, wrong))
    assert h_right.held_out == h_wrong.held_out == len({o.features for o in data.schema.catalog})
    assert h_right.cells > 50 and h_wrong.cells > 50
    assert _median(h_right) > 5 > 1.5 > h_wrong.settings()["strength_90"][1]
    assert h_right.settings()["strength_90"][0] > h_wrong.settings()["strength_90"][1]
    no_height = _net(data, "rigidity", "texture", "grasp")
    assert fit_hierarchy(data, no_height, saturated_network(data, no_height)).settings()[
        "strength_90"][1] < h_right.settings()["strength_90"][0]
    assert np.isclose(h_right.weights.sum(), 1.0) and (h_right.weights >= 0).all()
    st = h_right.settings()
    assert st["strength_90"][0] <= st["strength_median"] <= st["strength_90"][1]


def test_the_strength_posterior_is_the_beta_binomial_likelihood_of_the_held_out_cells(bundled_dataset):
    """One object held out by hand: its cells' beta-binomial log-likelihood (scipy), summed
    with the others', gives the posterior's shape on the grid."""
    data = bundled_dataset
    s = data.schema
    net = _net(data, "rigidity", "grasp")
    h = fit_hierarchy(data, net, saturated_network(data, net))
    from graspaff.compiler.infer.held_out import loo_cells as _loo_cells
    every = _loo_cells(data, net, 0.5)
    cells = every[every[:, 4] == 0]
    assert len(cells) == h.cells

    def posterior(cells):
        ll = np.zeros(STRENGTH_GRID.size)
        for n, k, p, v, *_ in cells:
            mu = min(max(p, 1e-4), 1 - 1e-4)
            for j, m in enumerate(STRENGTH_GRID):
                eff = max(mu * (1 - mu) / (mu * (1 - mu) / (m + 1) + v) - 1, 0.1)
                ll[j] += stats.betabinom.logpmf(int(k), int(n), mu * eff, (1 - mu) * eff)
        w = np.exp(ll - ll.max())
        return w / w.sum()
    np.testing.assert_allclose(h.weights, posterior(cells), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(h.untried_weights, posterior(every[every[:, 4] == 1]),
                               rtol=1e-6, atol=1e-12)
    # the held-out answer of one cell, refitted by hand without its object
    obj = data.values[0, list(s.object_vars)]
    keep = np.flatnonzero((data.values[:, list(s.object_vars)] != obj).any(axis=1))
    rest = data.subset(keep)
    v = data.values
    mine = (v[:, list(s.object_vars)] == obj).all(axis=1)
    g = v[0, s.index("grasp")]
    r = obj[s.object_vars.index(s.index("rigidity"))]
    rows = (rest.values[:, s.index("rigidity")] == r) & (rest.values[:, s.index("grasp")] == g)
    counts = np.bincount(rest.values[rows, s.goal_index], minlength=3)
    ess = 0.1 * data.n_rows          # the network's own ESS, not the held-out fit's rows
    r_goal = s.cards[s.goal_index]
    alpha = ess / (s.cards[s.index("rigidity")] * s.cards[s.index("grasp")] * r_goal)
    counts = np.bincount(rest.values[rows, s.goal_index], minlength=r_goal)
    p_by_hand = (counts[s.goal_state] + alpha) / (counts.sum() + r_goal * alpha)
    acts = list(s.action_vars)       # the cell: the object with row 0's action
    n_cell = int((mine & (v[:, acts] == v[0, acts]).all(axis=1)).sum())
    assert any(np.isclose(p, p_by_hand) and int(n) == n_cell for n, k, p, *_ in cells)


def test_no_hierarchy_where_the_goal_already_has_the_saturated_parents(bundled_dataset):
    data = bundled_dataset
    s = data.schema
    from graspaff.compiler.learn.bootstrap import saturated_parents
    full = _net(data, *[s.names[i] for i in saturated_parents(s)])
    assert saturated_network(data, full) is None
    assert fit_hierarchy(data, full, None) is None


def test_trial_less_goal_rows_get_the_tried_rows_population(bundled_dataset):
    """μ is the pooled desired share; c maximises the beta-binomial likelihood of the tried
    rows (scipy, independently) on the grid; the other states share 1 − μ as they are
    pooled."""
    data = bundled_dataset
    s = data.schema
    net = _net(data, "height", "rigidity", "texture", "grasp")
    prior = U._population_prior(net, 0.5)[s.goal_index]
    v = data.values
    cols = [s.index(n) for n in ("height", "rigidity", "texture", "grasp")]
    keys, inv = np.unique(v[:, cols], axis=0, return_inverse=True)
    inv = np.asarray(inv).ravel()
    n = np.bincount(inv)
    k = np.bincount(inv, weights=(v[:, s.goal_index] == s.goal_state))
    mu = k.sum() / n.sum()
    ll = [stats.betabinom.logpmf(k.astype(int), n, mu * c, (1 - mu) * c).sum()
          for c in U.POPULATION_GRID]
    c = U.POPULATION_GRID[int(np.argmax(ll))]
    assert prior[s.goal_state] == pytest.approx(mu * c, rel=1e-9)
    assert prior.sum() == pytest.approx(c, rel=1e-9)
    other = np.bincount(v[:, s.goal_index], minlength=3).astype(float)
    other[s.goal_state] = 0
    np.testing.assert_allclose(np.delete(prior, s.goal_state),
                               np.delete((1 - mu) * c * other / other.sum(), s.goal_state))


def test_trial_less_rows_share_one_draw_in_about_half_of_the_draws(bundled_dataset):
    """Some goal rows of the true parents have no trials; in a draw they are either all the
    same (shared) or all different, and both happen."""
    data = bundled_dataset
    s = data.schema
    net = _net(data, "height", "rigidity", "texture", "grasp")
    g = s.goal_index
    counts = U._interval_posterior(net, g, 0.5) - U._pseudo_counts(net, g, 0.5)
    empty = np.flatnonzero(counts.reshape(-1, 3).sum(axis=1) == 0)
    assert len(empty) >= 2
    rng = np.random.default_rng(7)
    pop = U._population_prior(net, 0.5)
    shared = 0
    for _ in range(200):
        cpt = U._draw_network(net, rng, [g], 0.5, empty=pop).cpts[g].reshape(-1, 3)[empty]
        same = np.allclose(cpt, cpt[0])
        assert same or len({tuple(np.round(r, 12)) for r in cpt}) == len(cpt)
        shared += same
    assert 60 < shared < 140


def test_rows_no_other_object_tried_are_scored_under_the_population_prior(bundled_dataset):
    """A held-out cell whose row of the structure only its own object tried is scored under
    what the draws give such a row: the population prior of the fit without the object
    (its mean μ and variance μ(1 − μ)/(c + 1), recomputed here with scipy's MLE over the
    grid); and the saturated cells marked untried are exactly the rows without trials."""
    data = bundled_dataset
    s = data.schema
    net = _net(data, "height", "rigidity", "texture", "grasp")
    from graspaff.compiler.infer.held_out import loo_cells as _loo_cells
    every = _loo_cells(data, net, 0.5)
    untried = every[every[:, 4] == 1]
    assert len(untried) > 0
    mus = np.unique(np.round(untried[:, 2], 12))
    assert ((mus > 0.05) & (mus < 0.95)).all()
    h = fit_hierarchy(data, net, saturated_network(data, net))
    cols = [s.index(n) for n in ("height", "rigidity", "texture", "grasp")]
    tried_rows = {tuple(r) for r in data.values[:, cols]}
    sat_pa = h.saturated.parents[s.goal_index]
    import itertools
    for cell in itertools.product(*[range(s.cards[p]) for p in sat_pa]):
        row = tuple(cell[sat_pa.index(c)] for c in cols)
        marked = h.untried is not None and bool(h.untried[cell])
        assert marked == (row not in tried_rows)


def test_every_structure_gets_its_own_strength_and_fits_are_shared(bundled_dataset):
    """fit_hierarchies: aligned with the structures, one fit per distinct structure (the
    cache is filled once, and the nested folds once for both), the right structure's m above
    the wrong one's."""
    data = bundled_dataset
    from graspaff.compiler.infer.extrapolation import fit_hierarchies
    right = _net(data, "height", "rigidity", "texture", "grasp")
    wrong = _net(data, "rigidity", "texture")
    sat = saturated_network(data, wrong)
    cache = {}
    hs = fit_hierarchies(data, [(0.5, wrong), (0.3, right), (0.2, wrong)], sat, cache=cache)
    nested = [k for k in cache if k[0] == "nested"]
    assert len(hs) == 3 and len(cache) == 3 and len(nested) == 1 and hs[0] is hs[2]
    assert all(h.saturated is sat for h in hs)
    assert _median(hs[1]) > 5 > 1.5 > _median(hs[0])
    again = fit_hierarchies(data, [(1.0, right)], sat, cache=cache)
    assert len(cache) == 3 and np.array_equal(again[0].weights, hs[1].weights)


def test_structures_are_reweighted_by_their_goal_familys_marginal_likelihood(bundled_dataset):
    """evidence_weights: the prior weights times the K2 marginal likelihood of each goal
    family (every row Dirichlet(1, ..., 1)), recomputed here from the trials' own counts
    (scipy); the held-out evidence recorded beside it is the log of the mean over the grid of
    the held-out cells' beta-binomial likelihood (scipy); the right structure outweighs the
    wrong one even at a tenth of its prior."""
    data = bundled_dataset
    from graspaff.compiler.infer.extrapolation import evidence_weights, fit_hierarchies
    from graspaff.compiler.infer.held_out import loo_cells as _loo_cells
    from scipy.special import logsumexp
    right = _net(data, "height", "rigidity", "texture", "grasp")
    wrong = _net(data, "rigidity", "texture")
    sat = saturated_network(data, wrong)
    members = [(0.9, wrong), (0.1, right)]
    hs = fit_hierarchies(data, members, sat)
    assert hs[0].scored == hs[1].scored > 50

    def evidence(net):
        every = _loo_cells(data, net, 0.5)
        total = 0.0
        for kind in (0, 1):
            ll = np.zeros(STRENGTH_GRID.size)
            for n, k, p, v, *_ in every[every[:, 4] == kind]:
                mu = min(max(p, 1e-4), 1 - 1e-4)
                eff = np.maximum(mu * (1 - mu) / (mu * (1 - mu) / (STRENGTH_GRID + 1) + v) - 1,
                                 0.1)
                ll += stats.betabinom.logpmf(int(k), int(n), mu * eff, (1 - mu) * eff)
            total += logsumexp(ll) - np.log(STRENGTH_GRID.size)
        return total
    e = np.array([evidence(wrong), evidence(right)])
    np.testing.assert_allclose([h.evidence for h in hs], e, rtol=1e-9)
    from graspaff.compiler.learn.params import rows_for_node
    from scipy.special import gammaln
    g = data.schema.goal_index

    def k2(net):
        v = data.values[rows_for_node(data, g)]
        card = data.schema.cards[g]
        total = 0.0
        for key in {tuple(r) for r in v[:, list(net.parents[g])]}:
            y = v[(v[:, list(net.parents[g])] == key).all(axis=1), g]
            c = np.bincount(y, minlength=card)
            total += gammaln(card) - gammaln(card + c.sum()) + gammaln(1 + c).sum()
        return total
    f = np.array([k2(wrong), k2(right)])
    want = np.array([0.9, 0.1]) * np.exp(f - f.max())
    np.testing.assert_allclose(evidence_weights(members, hs), want / want.sum(), rtol=1e-9)
    assert evidence_weights(members, hs)[1] > 0.9


def test_a_network_without_a_saturated_family_gets_no_hierarchy_from_the_shared_cache(bundled_dataset):
    """The cache is shared by the networks of a build: one whose goal already has the
    saturated parents (no saturated family) gets None, and does not spoil the fit of
    another network with the same structure among its draws."""
    data = bundled_dataset
    from graspaff.compiler.infer.extrapolation import fit_hierarchies
    right = _net(data, "height", "rigidity", "texture", "grasp")
    cache = {}
    assert fit_hierarchies(data, [(1.0, right)], None, cache=cache) is None
    sat = saturated_network(data, right)
    hs = fit_hierarchies(data, [(1.0, right)], sat, cache=cache)
    assert hs is not None and hs[0].saturated is sat
    assert fit_hierarchies(data, [(1.0, right)], None, cache=cache) is None


def test_a_point_outside_the_draws_interval_ends_a_window_of_as_many_draws():
    """_draws_interval with the stored point: inside the equal-tailed interval, unchanged;
    below (above) it, the interval starts (ends) at the point and holds ceil(level · d) of
    the draws — counted here directly — never more than the hull's."""
    rng = np.random.default_rng(3)
    d = 400
    draws = rng.beta(8, 4, size=(d, 3))
    plain = U_draws(draws.copy(), None)
    point = np.array([np.median(draws[:, 0]), 0.05, 0.999])
    held = U_draws(draws.copy(), point)
    np.testing.assert_allclose(held[0], plain[0])
    k = int(np.ceil(0.9 * d))
    for j in (1, 2):
        lo, hi = held[j]
        assert lo <= point[j] <= hi
        assert ((draws[:, j] >= lo) & (draws[:, j] <= hi)).sum() == k
        assert plain[j, 0] - 1e-12 <= hi if j == 1 else lo <= plain[j, 1] + 1e-12
        hull = (min(plain[j, 0], point[j]), max(plain[j, 1], point[j]))
        assert hull[0] <= lo and hi <= hull[1]


def U_draws(samples, point):
    from graspaff.compiler.infer.uncertainty import _draws_interval
    return _draws_interval(samples, 0.9, point)
