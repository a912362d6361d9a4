"""Exact DP against an explicit sum over all n! node orders (the independent reference)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from graspaff.compiler.learn.bdeu import build_family_table
from graspaff.compiler.learn.dp import exact_dp, map_dag


def _data(seed, n, N, cards=None):
    """Data from a random sparse chain-ish BN so that the posterior is neither flat nor a point."""
    rng = np.random.default_rng(seed)
    cards = cards or [2 + (j % 2) for j in range(n)]
    X = np.zeros((N, n), dtype=np.int64)
    for j in range(n):
        X[:, j] = rng.integers(0, cards[j], N)
        if j >= 1:
            src = int(rng.integers(0, j))
            copy = rng.random(N) < 0.6
            X[copy, j] = X[copy, src] % cards[j]
    return X, tuple(cards)


def _by_orders(table, prior=True):
    """ln p(D), edge marginals and the best decomposable score by summing over all orders.

    α_i(U) = Σ_{G ⊆ U} β_i(G) is summed family by family here (no zeta transform), and every
    order's contribution Π_i α_i(U_i) is formed explicitly.
    """
    n = table.n
    full = np.arange(1 << n)
    a = np.full((n, 1 << n), -np.inf)            # ln α_i(U), U a full bitmask
    au = np.full((n, n, 1 << n), -np.inf)        # ln Σ_{G ⊆ U, u ∈ G} β_i(G)
    b = np.full((n, 1 << n), -np.inf)            # max_{G ⊆ U} ln β_i(G)
    for i in range(n):
        for mask, ll in zip(table.masks[i].tolist(), table.loglik[i].tolist()):
            lb = ll - (math.log(math.comb(n - 1, bin(mask).count("1"))) if prior else 0.0)
            sup = (full & mask) == mask
            a[i, sup] = np.logaddexp(a[i, sup], lb)
            b[i, sup] = np.maximum(b[i, sup], lb)
            for u in range(n):
                if mask >> u & 1:
                    au[i, u, sup] = np.logaddexp(au[i, u, sup], lb)
    perms = np.array(list(itertools.permutations(range(n))), dtype=np.int64)
    P = perms.shape[0]
    pre = np.zeros((P, n), dtype=np.int64)
    for k in range(1, n):
        pre[:, k] = pre[:, k - 1] | (1 << perms[:, k - 1])
    la = a[perms, pre]
    tot = la.sum(axis=1)
    logz = np.logaddexp.reduce(tot)
    edges = np.zeros((n, n))
    for k in range(n):
        v = perms[:, k]
        for u in range(n):
            w = np.exp(tot - la[:, k] + au[v, u, pre[:, k]] - logz)
            np.add.at(edges[u], v, w)
    best_per_order = b[perms, pre].sum(axis=1)
    best = best_per_order.max()
    optimal = set()
    for o in np.flatnonzero(best_per_order > best - 1e-9):
        dag = [None] * n
        for k, v in enumerate(perms[o]):
            # every best parent set among the predecessors (ties give several DAGs)
            opts = [m for m, ll in zip(table.masks[v].tolist(), table.loglik[v].tolist())
                    if m & ~int(pre[o, k]) == 0 and
                    ll - (math.log(math.comb(n - 1, bin(m).count("1"))) if prior else 0.0)
                    > b[v, pre[o, k]] - 1e-9]
            dag[v] = opts
        for choice in itertools.product(*dag):
            optimal.add(tuple(tuple(j for j in range(n) if m >> j & 1) for m in choice))
    return logz, edges, best, optimal


def _dag_score(table, parents):
    n = table.n
    total = 0.0
    for i, pa in enumerate(parents):
        m = sum(1 << j for j in pa)
        idx = np.flatnonzero(table.masks[i] == m)
        assert idx.size == 1, f"family {pa} of node {i} was not scored"
        total += table.loglik[i][idx[0]] - math.log(math.comb(n - 1, len(pa)))
    return total


def _is_acyclic(parents):
    n, seen, order = len(parents), set(), []
    while len(order) < n:
        free = [i for i in range(n) if i not in seen and all(p in seen for p in parents[i])]
        if not free:
            return False
        seen.add(free[0])
        order.append(free[0])
    return True


def _check(table):
    res = exact_dp(table)
    logz, edges, best, optimal = _by_orders(table)
    assert res.log_evidence == pytest.approx(logz, abs=1e-9)
    np.testing.assert_allclose(res.edges, edges, rtol=0, atol=1e-9)
    assert res.map_score == pytest.approx(best, abs=1e-9)
    assert _dag_score(table, res.map_parents) == pytest.approx(best, abs=1e-9)
    assert _is_acyclic(res.map_parents)
    assert res.map_parents in optimal
    return res


@pytest.mark.parametrize("n,max_parents,seed", [(5, 4, 0), (6, 2, 1), (7, 3, 2)])
def test_marginals_and_map_match_all_orders(n, max_parents, seed):
    X, cards = _data(seed, n, 60)
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=3.0,
                               max_parents=max_parents, allowed=~np.eye(n, dtype=bool))
    res = _check(table)
    # the data leave real uncertainty, so the comparison is not one of zeros and ones
    assert np.any((res.edges > 0.05) & (res.edges < 0.95))


def test_eight_variables_with_mask_and_interventions():
    n = 8
    X, cards = _data(4, n, 120)
    inter = np.zeros_like(X, dtype=bool)
    inter[:, 0] = True                          # a variable set in every row
    inter[:40, 3] = True                        # and one set in a third of the rows
    allowed = ~np.eye(n, dtype=bool)
    allowed[7, :] = False                       # 7 is a sink
    allowed[2, 5] = allowed[5, 2] = False       # no edge between 2 and 5
    table = build_family_table(X, inter, cards, ess=10.0, max_parents=3, allowed=allowed)
    res = _check(table)
    assert np.all(res.edges[~allowed] == 0.0)


def test_layered_mask_gives_certain_absence_and_sensible_presence():
    # Two causes of an effect with layering: the marginals of forbidden edges are exactly 0
    # and the real causes are found.
    rng = np.random.default_rng(9)
    N = 400
    a, b = rng.integers(0, 2, N), rng.integers(0, 3, N)
    c = rng.integers(0, 2, N)
    y = np.where(rng.random(N) < 0.9, (a + b) % 2, rng.integers(0, 2, N))
    X = np.stack([a, b, c, y], axis=1)
    allowed = np.zeros((4, 4), dtype=bool)
    allowed[:3, 3] = True
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2, 3, 2, 2), ess=10.0,
                               max_parents=3, allowed=allowed)
    res = _check(table)
    assert res.edges[0, 3] > 0.99 and res.edges[1, 3] > 0.99 and res.edges[2, 3] < 0.2
    assert res.map_parents == ((), (), (), (0, 1))


def test_map_without_prior_is_the_best_bdeu_dag():
    n = 6
    X, cards = _data(8, n, 90)
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=10.0, max_parents=3,
                               allowed=~np.eye(n, dtype=bool))
    _, _, best, optimal = _by_orders(table, prior=False)
    parents, score = map_dag(table, prior=False)
    assert score == pytest.approx(best, abs=1e-9)
    assert parents in optimal
    # the prior's MAP DAG is never better in likelihood alone
    with_prior, _ = map_dag(table)
    loglik = sum(table.loglik[i][np.flatnonzero(table.masks[i] == sum(1 << j for j in pa))[0]]
                 for i, pa in enumerate(with_prior))
    assert loglik <= best + 1e-9
