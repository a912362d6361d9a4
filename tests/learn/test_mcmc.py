"""DP+MCMC against the exact uniform-prior posterior from enumerating every DAG."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from graspaff.compiler.learn.bdeu import build_family_table
from graspaff.compiler.learn.dp import exact_dp
from graspaff.compiler.learn.mcmc import legal_moves, run_mcmc


def _data(seed, n, N):
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 2, (N, n))
    X[:, 1] = np.where(rng.random(N) < 0.75, X[:, 0], X[:, 1])
    X[:, 2] = np.where(rng.random(N) < 0.6, X[:, 1], X[:, 2])
    X[:, 3] = np.where(rng.random(N) < 0.5, X[:, 0] ^ X[:, 2], X[:, 3])
    for j in range(n):
        X[:2, j] = [0, 1]
    return X


def _all_dags(n, allowed, max_parents):
    """Every DAG as parent-index tuples: the union over orders of order-consistent graphs."""
    dags = set()
    for order in itertools.permutations(range(n)):
        pairs = [(order[a], order[b]) for a in range(n) for b in range(a + 1, n)
                 if allowed[order[a], order[b]]]
        for pick in itertools.product((0, 1), repeat=len(pairs)):
            pa = [[] for _ in range(n)]
            for (j, i), on in zip(pairs, pick):
                if on:
                    pa[i].append(j)
            if all(len(p) <= max_parents for p in pa):
                dags.add(tuple(tuple(sorted(p)) for p in pa))
    return sorted(dags)


def _exact_uniform(X, allowed, max_parents, ess):
    """Edge marginals under a uniform DAG prior, with every family scored by pgmpy."""
    pd = pytest.importorskip("pandas")
    from pgmpy.structure_score import BDeu
    n = X.shape[1]
    names = [f"v{j}" for j in range(n)]
    scorer = BDeu(pd.DataFrame(X, columns=names), equivalent_sample_size=ess,
                  state_names={nm: [0, 1] for nm in names})
    cache = {}
    def local(i, pa):
        if (i, pa) not in cache:
            cache[i, pa] = scorer.local_score(names[i], tuple(names[j] for j in pa))
        return cache[i, pa]
    dags = _all_dags(n, allowed, max_parents)
    logp = np.array([sum(local(i, pa) for i, pa in enumerate(d)) for d in dags])
    w = np.exp(logp - logp.max())
    w /= w.sum()
    edges = np.zeros((n, n))
    for d, p in zip(dags, w):
        for i, pa in enumerate(d):
            edges[list(pa), i] += p
    return edges, len(dags)


def _chains(table, dp_edges, n_chains, **kw):
    freqs = []
    for seed in range(n_chains):
        r = run_mcmc(table.lookup(), table.allowed, table.max_parents, dp_edges, seed=seed, **kw)
        freqs.append(r.edges)
    return np.array(freqs)


def _assert_close(freqs, exact):
    mean = freqs.mean(axis=0)
    se = freqs.std(axis=0, ddof=1) / np.sqrt(freqs.shape[0])
    # within 4 standard errors of the between-chain spread (a small floor for edges whose
    # chains all agree), and never far off in absolute terms
    assert np.all(np.abs(mean - exact) <= 4 * se + 0.01), np.round(mean - exact, 3)
    assert np.abs(mean - exact).max() < 0.08


@pytest.fixture(scope="module")
def four():
    X = _data(0, 4, 40)
    allowed = ~np.eye(4, dtype=bool)
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2,) * 4, ess=2.0,
                               max_parents=3, allowed=allowed)
    exact, count = _exact_uniform(X, allowed, 3, 2.0)
    assert count == 543                            # all labelled DAGs on 4 nodes
    return table, exact_dp(table), exact


@pytest.mark.parametrize("global_fraction", [0.1, 0.0, 1.0])
def test_four_variables_converge_to_uniform_prior_posterior(four, global_fraction):
    table, dp, exact = four
    assert np.any((exact > 0.15) & (exact < 0.85))     # a posterior worth sampling
    # 6 chains (was 12) where the kernel mixes well: the bound below is 4 standard errors of
    # these chains (issue 24: fast MCMC tests); global-only proposals keep 12
    freqs = _chains(table, dp.edges, 12 if global_fraction == 1.0 else 6, samples=2000, burn_in=200,
                    global_fraction=global_fraction, init=dp.map_parents)
    _assert_close(freqs, exact)


def test_sampler_removes_the_order_modular_bias(four):
    table, dp, exact = four
    # the DP's prior biases some marginal by more than the sampler's error ...
    assert np.abs(dp.edges - exact).max() > 0.05
    freqs = _chains(table, dp.edges, 4, samples=2500, burn_in=250, global_fraction=0.1)
    # ... and the sampler lands on the uniform-prior answer, not on the DP's
    mean = freqs.mean(axis=0)
    worst = np.unravel_index(np.abs(dp.edges - exact).argmax(), exact.shape)
    assert abs(mean[worst] - exact[worst]) < abs(mean[worst] - dp.edges[worst])


def test_five_variables_with_mask_and_fan_in():
    X = _data(1, 5, 50)
    allowed = ~np.eye(5, dtype=bool)
    allowed[4, :] = False                           # 4 is a sink
    allowed[0, 3] = False
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2,) * 5, ess=2.0,
                               max_parents=2, allowed=allowed)
    exact, count = _exact_uniform(X, allowed, 2, 2.0)
    assert count > 1000
    dp = exact_dp(table)
    freqs = _chains(table, dp.edges, 6, samples=2000, burn_in=200, global_fraction=0.2)
    _assert_close(freqs, exact)
    assert np.all(freqs[:, ~allowed] == 0)


def test_seeded_and_reproducible(four):
    table, dp, _ = four
    a = run_mcmc(table.lookup(), table.allowed, 3, dp.edges, samples=300, burn_in=50, seed=7)
    b = run_mcmc(table.lookup(), table.allowed, 3, dp.edges, samples=300, burn_in=50, seed=7)
    c = run_mcmc(table.lookup(), table.allowed, 3, dp.edges, samples=300, burn_in=50, seed=8)
    assert a.samples == b.samples and np.array_equal(a.edges, b.edges) and a.stats == b.stats
    assert a.samples != c.samples
    assert sum(cnt for _, cnt in a.samples) == 300
    counts = [cnt for _, cnt in a.samples]
    assert counts == sorted(counts, reverse=True)
    # the best DAG seen scores at least as well as every kept sample
    look = table.lookup()
    def score(pa):
        return sum(look[i][sum(1 << j for j in p)] for i, p in enumerate(pa))
    assert all(score(d) <= a.best_score + 1e-12 for d, _ in a.samples)
    assert score(a.best_parents) == pytest.approx(a.best_score)


def test_legal_moves_match_brute_force():
    # every add / delete / reverse, checked by building the graph and testing acyclicity
    rng = np.random.default_rng(3)
    n = 5
    allowed = rng.random((n, n)) < 0.8
    np.fill_diagonal(allowed, False)
    for _ in range(30):
        order = rng.permutation(n)
        A = np.zeros((n, n), dtype=bool)
        for a in range(n):
            for b in range(a + 1, n):
                if allowed[order[a], order[b]] and rng.random() < 0.35:
                    A[order[a], order[b]] = True
        k = 2
        if (A.sum(axis=0) > k).any():
            continue
        add, dele, rev = (set(map(tuple, m.tolist())) for m in legal_moves(A, allowed, k))
        def ok(B):
            if (B.sum(axis=0) > k).any() or (B & ~allowed).any():
                return False
            M = B.astype(int)
            P = np.eye(n, dtype=int)
            for _ in range(n):
                P = P @ M
            return not P.any()  # nilpotent adjacency ⇔ acyclic
        for j in range(n):
            for i in range(n):
                if j == i:
                    continue
                B = A.copy()
                if not A[j, i]:
                    B[j, i] = True
                    assert ((j, i) in add) == ok(B)
                else:
                    assert (j, i) in dele
                    B[j, i] = False
                    B[i, j] = True
                    assert ((j, i) in rev) == ok(B)


def test_chains_sample_until_the_spread_is_below_tol(four):
    from graspaff.compiler.learn.chains import chain_spread, run_chains
    table, dp, exact = four
    r = run_chains(table.lookup(), table.allowed, 3, dp.edges, chains=4, samples=1000,
                   max_samples=64000, tol=0.06, burn_in=200, seed=11, init=dp.map_parents)
    assert r.converged and r.spread.max() < 0.06
    assert r.chain_edges.shape == (4, 4, 4)
    np.testing.assert_allclose(r.spread, chain_spread(r.chain_edges))
    np.testing.assert_allclose(r.edges, r.chain_edges.mean(axis=0))
    # more than one round was needed (1000 samples leave a larger spread) ...
    assert len(r.rounds) > 1 and r.rounds[0][1] >= 0.06 and r.rounds[-1][1] < 0.06
    assert r.samples_per_chain == r.rounds[-1][0]
    assert sum(c for _, c in r.samples) == 4 * r.samples_per_chain
    # ... and the pooled frequencies are near the exact uniform-prior posterior
    assert np.abs(r.edges - exact).max() < 0.06


def test_chains_are_deterministic_and_say_when_the_bound_is_hit(four):
    from graspaff.compiler.learn.chains import run_chains
    table, dp, _ = four
    kw = dict(chains=3, samples=200, max_samples=400, tol=1e-9, burn_in=20, seed=5)
    a = run_chains(table.lookup(), table.allowed, 3, dp.edges, **kw)
    b = run_chains(table.lookup(), table.allowed, 3, dp.edges, **kw)
    assert not a.converged and a.samples_per_chain == 400 and [x for x, *_ in a.rounds] == [200, 400]
    assert a.samples == b.samples and np.array_equal(a.chain_edges, b.chain_edges)
    c = run_chains(table.lookup(), table.allowed, 3, dp.edges, **{**kw, "seed": 6})
    assert not np.array_equal(a.chain_edges, c.chain_edges)
    # tol = 0: exactly the samples asked for, one round
    d = run_chains(table.lookup(), table.allowed, 3, dp.edges, **{**kw, "tol": 0.0})
    assert d.samples_per_chain == 200 and len(d.rounds) == 1
