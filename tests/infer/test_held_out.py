"""The nested leave-one-object-out folds and the shared-quantile draws of the intervals
(issue 33; compiler/infer/held_out.py, compiler/infer/extrapolation.py,
compiler/learn/bdeu.py's best_family). Checked against independent computations — the BDeu
formula by hand (scipy's gammaln), an exhaustive search written here, scipy's Beta
quantiles and moments — never against the code itself; the coverage they buy is measured
in tests/bench/infer/bench_intervals.py."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import stats
from scipy.special import gammaln

from graspaff.compiler.infer import extrapolation as X
from graspaff.compiler.infer.extrapolation import comonotone_rows, fit_hierarchy
from graspaff.compiler.infer.held_out import NESTED_MAX_PARENTS, held_out_objects, nested_cells
from graspaff.compiler.infer.inference import stability_compact
from graspaff.compiler.learn.bdeu import best_family
from graspaff.compiler.learn.bootstrap import saturated_network
from graspaff.compiler.learn.params import fit_network

TRUE = ("height", "rigidity", "texture", "grasp")


def _true_parents(data):
    """The goal's true parents (TRUE) fitted on ``data``, and its saturated family."""
    s = data.schema
    parents = [()] * s.n
    parents[s.goal_index] = tuple(sorted(s.index(n) for n in TRUE))
    net = fit_network(data, parents, name="t", method="hand")
    return net, saturated_network(data, net)


def _bdeu_by_hand(values, cards, child, parents, ess):
    """The BDeu log marginal likelihood of one family, from its formula (module docstring
    of compiler/learn/bdeu.py), counting with a dict."""
    r = cards[child]
    q = int(np.prod([cards[p] for p in parents])) if parents else 1
    counts: dict = {}
    for row in values:
        key = tuple(int(row[p]) for p in parents)
        counts.setdefault(key, np.zeros(r))[int(row[child])] += 1
    a_j, a_jk = ess / q, ess / (q * r)
    total = 0.0
    for n_jk in counts.values():
        total += gammaln(a_j) - gammaln(a_j + n_jk.sum())
        total += float(np.sum(gammaln(a_jk + n_jk) - gammaln(a_jk)))
    return total


def _search_by_hand(values, cards, child, candidates, ess, max_parents):
    scored = [(_bdeu_by_hand(values, cards, child, s, ess), -len(s), s)
              for k in range(min(max_parents, len(candidates)) + 1)
              for s in itertools.combinations(sorted(candidates), k)]
    best = max(x[0] for x in scored)
    # ties (within rounding) to the smaller set, then the first in combinations order
    return next(s for sc, _, s in scored if sc > best - 1e-9)


@pytest.mark.parametrize("max_parents", [1, 2, 3])
def test_best_family_is_the_exhaustive_bdeu_search(max_parents):
    """A child that depends on variables 0 and 2 (3 candidates and a noise variable): the
    family found equals the exhaustive search over every subset scored by hand."""
    rng = np.random.default_rng(3)
    cards = (3, 2, 2, 2, 2)
    n = 400
    x = np.stack([rng.integers(0, c, n) for c in cards[:4]], axis=1)
    p = 0.15 + 0.35 * x[:, 0] / 2 + 0.4 * x[:, 2]
    y = (rng.random(n) < p).astype(int)
    values = np.concatenate([x, y[:, None]], axis=1)
    for ess in (1.0, 10.0):
        got = best_family(values, cards, 4, (0, 1, 2, 3), ess, max_parents)
        assert got == _search_by_hand(values, cards, 4, (0, 1, 2, 3), ess, max_parents)
    assert best_family(values, cards, 4, (0, 1, 2, 3), 10.0, 3) == (0, 2)


def test_comonotone_rows_keep_each_rows_beta_marginal():
    """P(state) of every row is its Dirichlet's Beta(α_s, Σα − α_s) quantile at u (scipy),
    the other states share the rest by α, and all rows move up together with u."""
    alpha = np.array([[0.3, 1.2, 4.0], [5.0, 0.5, 0.5], [2.0, 2.0, 2.0], [0.05, 0.9, 0.05]])
    prev = None
    for u in (0.02, 0.3, 0.5, 0.77, 0.99):
        out = comonotone_rows(alpha, 1, u)
        want = stats.beta.ppf(u, alpha[:, 1], alpha.sum(axis=1) - alpha[:, 1])
        np.testing.assert_allclose(out[:, 1], want, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(out.sum(axis=1), 1.0)
        np.testing.assert_allclose(out[:, 0] * alpha[:, 2], out[:, 2] * alpha[:, 0], atol=1e-15)
        if prev is not None:
            assert (out[:, 1] >= prev).all()
        prev = out[:, 1]


def test_nested_folds_re_choose_the_goal_family_without_the_held_out_object(bundled_dataset,
                                                                           monkeypatch):
    """Each fold's structure is the exhaustive search (by hand) on the trials of the other
    objects; on the bundled trials it leaves the true parents in a few folds but keeps them
    in most, so their novel cells keep their own strength; a structure kept in fewer folds
    than NESTED_KEPT takes the nested folds' smaller one."""
    data = bundled_dataset
    s = data.schema
    g = s.goal_index
    net, sat = _true_parents(data)
    parents = net.parents
    pick, group = held_out_objects(data)
    cands = tuple(sorted(set(sat.parents[g]) | set(parents[g])))
    chosen = []
    for o in pick:
        rest = data.values[group != o]
        chosen.append(_search_by_hand(rest, s.cards, g, cands, 10.0, NESTED_MAX_PARENTS))
    assert len(set(chosen)) > 1 and any(c != parents[g] for c in chosen)
    # the held-out answers are those of the hand-chosen structure fitted without the object
    cells, folds = nested_cells(data, net, sat, 0.5, 10.0)
    assert folds == chosen
    o = int(pick[[c != parents[g] for c in chosen].index(True)])
    rest = data.subset(np.flatnonzero(group != o))
    pa = list(parents)
    pa[g] = chosen[list(pick).index(o)]
    fold = fit_network(rest, tuple(pa), name="t", method="hand",
                       ess=net.settings.get("ess"), counts=net.settings.get("counts", "design"))
    mine = cells[cells[:, 5] == o]
    obj = data.values[np.flatnonzero(group == o)[0], list(s.object_vars)]
    answer = stability_compact(fold)
    acts = [tuple(a) for a in np.unique(data.values[group == o][:, list(s.action_vars)], axis=0)]
    want = {round(float(answer.at(tuple(obj) + a)[s.goal_state]), 9) for a in acts}
    got = set(np.round(mine[mine[:, 4] == 0, 2], 9).tolist())
    assert got and got <= want
    own = fit_hierarchy(data, net, sat)
    both = fit_hierarchy(data, net, sat, nested=(cells, folds))
    assert both.strength() == own.strength()          # cells with trials keep their own m
    # the search keeps the true parents in most folds (hand count): their choice does not
    # hinge on single objects, and their novel cells keep their own m ...
    kept = np.mean([c == parents[g] for c in chosen])
    assert kept >= X.NESTED_KEPT
    assert both.novel_strength() == own.strength()
    # ... which the folds that left them would have cut
    monkeypatch.setattr(X, "NESTED_KEPT", 1.01)
    strict = fit_hierarchy(data, net, sat, nested=(cells, folds))
    assert strict.novel_strength() < own.strength() == strict.strength()


def test_cells_without_trials_draw_at_the_novel_strength_and_share_a_quantile(bundled_dataset):
    """Over many draws a cell with no trials of its own (its structure row tried) is
    Beta(m·p, m·(1 − p)) with m the novel strength (scipy's moments; the shared-quantile
    draws keep that marginal), and two such cells that the structure pools into one row sit
    at the same quantile of their own Beta (scipy's cdf) in about half of the draws, two of
    different rows almost never."""
    data = bundled_dataset
    s = data.schema
    g = s.goal_index
    net, sat = _true_parents(data)
    h = fit_hierarchy(data, net, sat, nested=nested_cells(data, net, sat, 0.5, 10.0))
    counts = h.goal_counts()
    free = (counts.sum(axis=-1) == 0)
    if h.untried is not None:
        free &= ~h.untried
    answer = stability_compact(net)
    from graspaff.compiler.infer.extrapolation import _on_parents
    from graspaff.compiler.infer.posterior_draws import _draw_network
    p = _on_parents(answer, h.prior_axes(), sat)
    mid = free & (p[..., s.goal_state] > 0.2) & (p[..., s.goal_state] < 0.8)
    # two cells the structure pools into one row (same answer), one from another row
    idx = [tuple(c) for c in np.argwhere(mid)]
    first = idx[0]
    same = next(c for c in idx[1:] if np.array_equal(p[c], p[first]))
    other = next(c for c in idx[1:] if not np.allclose(p[c], p[first]))
    cells = [first, same, other]
    rng = np.random.default_rng(11)
    draws = []
    for _ in range(2000):
        theta = h.draw(answer, rng, counts, [g], 0.5, _draw_network).cpts[g]
        draws.append([theta[c][s.goal_state] for c in cells])
    draws = np.array(draws)
    m = h.novel_strength()
    u = np.empty_like(draws)
    for j, c in enumerate(cells):
        mu = p[c][s.goal_state]
        a, b = m * mu, m * (1 - mu)
        assert draws[:, j].mean() == pytest.approx(stats.beta.mean(a, b), abs=0.02)
        assert draws[:, j].std() == pytest.approx(stats.beta.std(a, b), rel=0.1)
        u[:, j] = stats.beta.cdf(draws[:, j], a, b)
    # a shared draw puts the cells of one structure row at one quantile of their own
    # Beta; cells of different rows, or an independent draw, almost never
    shared = np.abs(u[:, 0] - u[:, 1]) < 1e-6
    assert 0.4 < shared.mean() < 0.6
    assert (np.abs(u[:, 0] - u[:, 2]) < 1e-6).mean() < 0.01


def test_held_out_answers_through_an_effect_carry_their_fitted_variance(tmp_path):
    """Where the goal's parents include an effect, the answer at an object sums over that
    effect's rows and is not one goal row; the held-out cells still carry the fitted
    answer's posterior variance (gen8 seed 5010, the true parents: goal given the action
    and an effect of one feature), checked against the exact variance of ``Σ_e q_e r_e``
    with ``q`` the effect's Dirichlet row and ``r_e`` the goal rows' Beta marginals (scipy),
    independent of one another: within the Monte Carlo error of the draws."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from conformance.generate import random_schema, random_trials, random_truth
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.infer.held_out import ANSWER_DRAWS, loo_cells
    from graspaff.compiler.infer.posterior_draws import _interval_posterior
    from graspaff.trials import write_trials_csv
    gs = random_schema(8, objects=(2, 4), actions=(1, 2), max_object_points=120, max_actions=12)
    tr = random_truth(gs, 5010)
    trials = random_trials(gs, 5010, 600, truth=tr, off_catalog=0.2)
    csv = tmp_path / "t.csv"
    write_trials_csv(csv, trials, gs)
    data = load_dataset(csv, gs)
    g, st = gs.goal_index, gs.goal_state
    parents = [tuple(tr.parents.get(i, ())) for i in range(gs.n)]
    (eff,) = [p for p in parents[g] if p not in gs.object_vars + gs.action_vars]
    net = fit_network(data, tuple(parents), name="t", method="hand")
    cells = loo_cells(data, net, 0.5)
    assert len(cells) and (cells[:, 3] > 0).all()
    pick, group = held_out_objects(data)
    o = int(pick[0])
    rest = data.subset(np.flatnonzero(group != o))
    fold = fit_network(rest, tuple(parents), name="t", method="hand",
                       ess=net.settings.get("ess"), counts=net.settings.get("counts", "design"))
    q_post = _interval_posterior(fold, eff, 0.5)
    r_post = _interval_posterior(fold, g, 0.5)
    obj = data.values[np.flatnonzero(group == o)[0]]
    q_row = q_post[tuple(int(obj[p]) for p in parents[eff])]
    rs = []
    for e in range(gs.cards[eff]):
        idx = tuple(e if p == eff else int(obj[p]) for p in parents[g])
        row = r_post[idx]
        rs.append(stats.beta(row[st], row.sum() - row[st]))
    a0 = q_row.sum()
    mq = q_row / a0
    cov = (np.diag(mq) - np.outer(mq, mq)) / (a0 + 1.0)
    mr = np.array([b.mean() for b in rs])
    vr = np.array([b.var() for b in rs])
    exact = float(mr @ cov @ mr + np.sum((cov.diagonal() + mq ** 2) * vr))
    act = tuple(int(obj[p]) for p in gs.action_vars)
    mine = cells[(cells[:, 5] == o) & (cells[:, 4] == 0)]
    assert len(mine)
    # 64 draws: the sample variance's relative SD is about sqrt(2 / 63) = 0.18
    tol = 4 * np.sqrt(2.0 / (ANSWER_DRAWS - 1))
    ok = [abs(v / exact - 1.0) < tol for v in mine[:, 3]]
    assert any(ok), (mine[:, 3], exact, act)
