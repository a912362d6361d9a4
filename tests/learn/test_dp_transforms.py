"""The DP's truncated subset transforms against explicit sums over subsets (brute force)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from graspaff.compiler.learn import dp
from graspaff.compiler.learn.bdeu import build_family_table

from test_dp import _by_orders, _check, _data


@pytest.fixture(params=["numpy", "vectorised"])
def lae_path(request, monkeypatch):
    """Run once with the library's choice of log-add-exp per stage and once with the
    vectorised one forced everywhere (small inputs would otherwise never reach it)."""
    if request.param == "vectorised":
        monkeypatch.setattr(dp, "_LAE_SMALL", 0)
    return request.param


def _pc(m):
    return np.array([bin(s).count("1") for s in range(1 << m)])


def _random_log(rng, m, k, holes=0.2):
    """Log weights on the subsets of m bits: −∞ on sets larger than k and on a random share
    of the rest (masked families), a spread of hundreds of nats (like BDeu scores)."""
    a = rng.normal(scale=200.0, size=1 << m)
    a[_pc(m) > k] = -np.inf
    a[rng.random(1 << m) < holes] = -np.inf
    return a


def _brute_down(a):
    S = np.arange(a.size)
    return np.array([np.logaddexp.reduce(a[(S & s) == S]) for s in S])


def _brute_up(a):
    S = np.arange(a.size)
    return np.array([np.logaddexp.reduce(a[(S & s) == s]) for s in S])


def _close(x, y):
    """Equal, with −∞ in the same places."""
    assert np.array_equal(np.isneginf(x), np.isneginf(y))
    f = np.isfinite(y)
    np.testing.assert_allclose(x[f], y[f], rtol=1e-13, atol=1e-9)


@pytest.mark.parametrize("m", [0, 1, 2, 5, 9, 12])
def test_truncated_zeta_down_is_the_subset_sum(m, lae_path):
    rng = np.random.default_rng(m)
    for k in (range(m + 1) if m < 12 else (0, 1, 4, 11)):
        a = _random_log(rng, m, k)
        ref = _brute_down(a)
        got = a.copy()
        dp._zeta_down(got, k)
        _close(got, ref)
        plain = a.copy()
        dp._zeta_down(plain)                    # no bound: every stage on the whole view
        _close(plain, ref)


@pytest.mark.parametrize("m", [0, 1, 2, 5, 9, 12])
def test_truncated_zeta_up_is_the_superset_sum_on_small_sets(m, lae_path):
    rng = np.random.default_rng(100 + m)
    small = _pc(m)
    for k in (range(m + 1) if m < 12 else (0, 1, 4, 11)):
        g = _random_log(rng, m, m, holes=0.1)   # γ is dense; the bound is on the output
        ref = _brute_up(g)
        got = g.copy()
        dp._zeta_up(got, k, np.empty(max(g.size // 2, 1)))
        _close(got[small <= k], ref[small <= k])
    plain = g.copy()
    dp._zeta_up(plain)
    _close(plain, ref)


def test_stage_rows_skip_work_only_when_truncating():
    m, k = 19, 4
    rows = dp._stage_rows(m, k)
    touched = sum((1 << b) * ((1 << (m - 1 - b)) if r is None else r.size)
                  for b, r in enumerate(rows))
    assert touched < 0.6 * m * (1 << (m - 1))   # the O(k·2^m) bound, not m·2^(m−1)
    assert all(r is None for r in dp._stage_rows(m, m - 1))


@pytest.mark.parametrize("m", [1, 4, 8, 12])
def test_truncated_max_transform_is_the_subset_max(m):
    rng = np.random.default_rng(7 + m)
    S = np.arange(1 << m)
    for k in (range(m + 1) if m < 12 else (0, 2, 11)):
        b = rng.normal(scale=100.0, size=1 << m)
        b[_pc(m) > k] = -np.inf
        b[rng.random(1 << m) < 0.2] = -np.inf
        got = b.copy()
        dp._max_down(got, k)
        np.testing.assert_array_equal(got, [b[(S & s) == S].max() for s in S])


def test_best_subset_prefers_fewest_then_smallest():
    idx = np.array([0b0000, 0b0011, 0b0101, 0b0110, 0b1000, 0b0001])
    vals = np.array([-2.0, 1.0, 1.0, 1.0, 1.0, -1.0])
    assert dp._best_subset(idx, vals, 0b1111) == 0b1000      # the one parent beats pairs
    assert dp._best_subset(idx, vals, 0b0111) == 0b0011      # then the smallest bitmask
    assert dp._best_subset(idx, vals, 0b0001) == 0b0001
    assert dp._best_subset(idx, vals, 0b0000) == 0b0000


def test_map_of_an_always_intervened_node_has_no_parents():
    # its families all score 0, so with the prior the empty set ties with the full set:
    # the sparse one is chosen
    rng = np.random.default_rng(2)
    n = 5
    X = rng.integers(0, 2, size=(120, n))
    X[:, 2] = X[:, 1]
    X[:, 4] = np.where(rng.random(120) < 0.9, X[:, 1], 1 - X[:, 1])
    inter = np.zeros_like(X, dtype=bool)
    inter[:, 0] = True
    table = build_family_table(X, inter, (2,) * n, ess=1.0, max_parents=n - 1,
                               allowed=~np.eye(n, dtype=bool))
    parents, _ = dp.map_dag(table)
    optimal = _by_orders(table)[3]
    assert parents[0] == () and parents in optimal
    assert ((1, 2, 3, 4),) + parents[1:] in optimal        # the tie is real
    assert _check(table).map_parents == parents


def test_vectorised_logaddexp_matches_numpy_including_minus_infinity():
    rng = np.random.default_rng(3)
    x = rng.normal(scale=50.0, size=4000)
    y = rng.normal(scale=50.0, size=4000)
    x[::7] = -np.inf
    y[::5] = -np.inf
    y[::11] = x[::11]                           # equal arguments
    ref = np.logaddexp(x, y)
    got = x.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no nan warnings escape
        dp._lae(got, y, np.empty_like(got))
    _close(got, ref)


def test_map_dag_with_explicit_beta_equals_the_default():
    rng = np.random.default_rng(5)
    X = rng.integers(0, 2, size=(80, 6))
    X[:, 3] = np.where(rng.random(80) < 0.8, X[:, 0] ^ X[:, 1], X[:, 3])
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2,) * 6, ess=4.0,
                               max_parents=2, allowed=~np.eye(6, dtype=bool))
    assert dp.map_dag(table, beta=dp.log_beta(table)) == dp.map_dag(table)
    plain = [table.dense(i) for i in range(6)]
    assert dp.map_dag(table, beta=plain) == dp.map_dag(table, prior=False)


def test_single_variable():
    X = np.array([[0], [1], [1]])
    table = build_family_table(X, np.zeros_like(X, dtype=bool), (2,), ess=1.0, max_parents=0,
                               allowed=np.zeros((1, 1), dtype=bool))
    res = dp.exact_dp(table)
    assert res.edges.shape == (1, 1) and res.edges[0, 0] == 0.0
    assert res.log_evidence == pytest.approx(float(table.loglik[0][0]))
    assert res.map_parents == ((),)


@pytest.mark.parametrize("n,max_parents,seed", [(6, 2, 1), (8, 3, 4)])
def test_vectorised_path_matches_all_orders(n, max_parents, seed, monkeypatch):
    # test_dp's inputs are small enough that every stage takes np.logaddexp; force the
    # vectorised path and compare with the same explicit sum over all n! orders
    monkeypatch.setattr(dp, "_LAE_SMALL", 0)
    X, cards = _data(seed, n, 90)
    allowed = ~np.eye(n, dtype=bool)
    allowed[n - 1, :] = False
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=5.0,
                               max_parents=max_parents, allowed=allowed)
    _check(table)
