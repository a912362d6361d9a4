"""DP+MCMC's convergence rule (issue 21): dispersed starts, the exact target where it exists,
rounds in the open, a wall-clock budget, and a worst edge that is an edge."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from graspaff.compiler.learn.bdeu import build_family_table
from graspaff.compiler.learn.chains import exact_edge_marginals, run_chains, worst_edge
from graspaff.compiler.learn.dp import exact_dp


def _layered(seed=0, N=60):
    """Three parents and one child, edges only into the child (an acyclic mask)."""
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 2, (N, 4))
    X[:, 3] = np.where(rng.random(N) < 0.8, X[:, 0] ^ X[:, 1], X[:, 3])
    allowed = np.zeros((4, 4), dtype=bool)
    allowed[:3, 3] = True
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2,) * 4, ess=2.0,
                               max_parents=3, allowed=allowed)
    return table, exact_dp(table), allowed


def _brute_force(lookup, allowed):
    """Edge marginals by listing every combination of scored families (all are DAGs here)."""
    n = len(lookup)
    combos = list(itertools.product(*[list(lk.items()) for lk in lookup]))
    logp = np.array([sum(s for _, s in c) for c in combos])
    w = np.exp(logp - logp.max())
    w /= w.sum()
    out = np.zeros((n, n))
    for c, p in zip(combos, w):
        for i, (m, _) in enumerate(c):
            for j in range(n):
                if m >> j & 1:
                    out[j, i] += p
    return out


def test_exact_marginals_match_brute_force_and_need_an_acyclic_mask():
    table, _, allowed = _layered()
    got = exact_edge_marginals(table.lookup(), allowed)
    np.testing.assert_allclose(got, _brute_force(table.lookup(), allowed), atol=1e-12)
    assert got[0, 3] > 0.9 and got[1, 3] > 0.9        # the true parents
    assert exact_edge_marginals(table.lookup(), ~np.eye(4, dtype=bool)) is None


def test_chains_start_apart_so_disagreement_shows():
    table, dp, allowed = _layered()
    # DP is sure here; chains all at the DP's DAG would agree at once (spread 0) even if stuck
    r = run_chains(table.lookup(), allowed, 3, dp.edges, chains=3, samples=3, max_samples=3,
                   burn_in=0, tol=0.01, seed=1, init=dp.map_parents)
    assert r.starts == ("dp-map", "empty", "random")
    assert r.rounds[0][1] > 0.01 and not r.converged and r.stopped_by == "max_samples"
    assert r.rounds[0][2] is not None                  # compared with the exact marginals


def test_converged_means_close_to_the_exact_target():
    table, dp, allowed = _layered()
    rounds = []
    r = run_chains(table.lookup(), allowed, 3, dp.edges, chains=3, samples=500,
                   max_samples=8000, burn_in=20, tol=0.03, seed=2, init=dp.map_parents,
                   on_round=lambda *a: rounds.append(a))
    assert r.converged and r.stopped_by == "converged"
    assert np.abs(r.edges - r.exact).max() < 0.03
    assert [a[0] for a in rounds] == list(range(1, len(r.rounds) + 1))
    assert [a[1] for a in rounds] == [x for x, *_ in r.rounds]


def test_the_budget_stops_before_a_round_that_would_overrun():
    table, dp, allowed = _layered()
    t = iter(range(0, 10**6, 10))                      # a clock: 10 s per call
    r = run_chains(table.lookup(), allowed, 3, dp.edges, chains=2, samples=50,
                   max_samples=800, burn_in=0, tol=1e-9, seed=3, init=dp.map_parents,
                   budget=15.0, clock=lambda: next(t))
    assert r.stopped_by == "budget" and len(r.rounds) == 1 and not r.converged
    with pytest.raises(ValueError, match="budget"):
        run_chains(table.lookup(), allowed, 3, dp.edges, budget=0.0)


def test_worst_edge_is_never_a_self_loop_or_forbidden():
    allowed = np.zeros((3, 3), dtype=bool)
    allowed[0, 2] = allowed[1, 2] = True
    assert worst_edge(np.zeros((3, 3)), allowed) in {(0, 2), (1, 2)}
    spread = np.full((3, 3), 0.5)
    spread[1, 2] = 0.7
    assert worst_edge(spread, allowed) == (1, 2)
    assert worst_edge(spread, np.zeros((3, 3), dtype=bool)) is None


def test_learn_structure_honours_test_sized_settings(bundled_dataset):
    trials = bundled_dataset
    from graspaff.compiler.learn.structure import MCMC_DOUBLINGS_BOUND, learn_structure
    r = learn_structure(trials, "dpmcmc", layering=True, seed=5, samples=100, burn_in=10,
                        chains=2, tol=1e-9)
    st = r.settings
    assert st["max_samples"] == 100 * MCMC_DOUBLINGS_BOUND
    assert st["samples_per_chain"] <= st["max_samples"] and st["stopped_by"] == "max_samples"
    assert st["starts"] == ["dp-map", "empty"] and st["worst_edge"][0] != st["worst_edge"][1]
    assert st["exact_max_error"] is not None           # layered: the target is known exactly
