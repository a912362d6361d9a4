"""BDeu local scores: against pgmpy, a hand computation, and BDeu's own invariants."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from graspaff.compiler.learn import bdeu
from graspaff.compiler.learn.bdeu import bdeu_local, build_family_table, compress, expand, family_count


def _data(seed, cards, N):
    """Random data in which every state of every variable occurs (pgmpy's precondition)."""
    rng = np.random.default_rng(seed)
    X = np.stack([rng.integers(0, c, N) for c in cards], axis=1)
    X[:, 1] = np.where(rng.random(N) < 0.7, X[:, 0] % cards[1], X[:, 1])   # some dependence
    for j, c in enumerate(cards):
        X[:c, j] = np.arange(c)
    return X


def _pgmpy_scorer(X, cards, ess):
    pd = pytest.importorskip("pandas")
    from pgmpy.structure_score import BDeu
    names = [f"v{j}" for j in range(len(cards))]
    df = pd.DataFrame(X, columns=names)
    return names, BDeu(df, equivalent_sample_size=ess,
                       state_names={nm: list(range(c)) for nm, c in zip(names, cards)})


@pytest.mark.parametrize("ess", [1.0, 10.0, 75.8])
@pytest.mark.parametrize("force_sparse", [False, True])
def test_every_family_equals_pgmpy(ess, force_sparse, monkeypatch):
    if force_sparse:  # exercise the np.unique counting path on the same families
        monkeypatch.setattr(bdeu, "_DENSE_FACTOR", 0)
        monkeypatch.setattr(bdeu, "_DENSE_MIN", 0)
    cards = (2, 3, 4, 2, 3)
    X = _data(3, cards, 200)
    n = len(cards)
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=ess, max_parents=4,
                               allowed=~np.eye(n, dtype=bool))
    names, scorer = _pgmpy_scorer(X, cards, ess)
    assert table.n_families == family_count(n, 4) == n * 2 ** (n - 1)
    for i in range(n):
        for mask, score in zip(table.masks[i], table.loglik[i]):
            parents = tuple(names[j] for j in range(n) if mask >> j & 1)
            assert score == pytest.approx(scorer.local_score(names[i], parents), abs=1e-9, rel=0)


def test_split_dense_batches_give_the_same_bits_and_bounded_counts(monkeypatch):
    """A dense batch over more than _DENSE_MAX_CELLS cells is split in halves that stay
    dense: every family's score is bit-for-bit the unsplit one, and no bincount is longer
    than the cap (what bounds the scores' peak memory, and the planner's model of it)."""
    cards = (3, 4, 5, 3, 6, 4)
    X = _data(11, cards, 300)
    n = len(cards)
    kw = dict(ess=10.0, max_parents=3, allowed=~np.eye(n, dtype=bool))
    whole = build_family_table(X, np.zeros_like(X, dtype=bool), cards, **kw)
    lengths = []
    real = np.bincount

    def counting(x, weights=None, minlength=0):
        if weights is None:
            lengths.append(max(minlength, int(x.max()) + 1 if x.size else 0))
        return real(x, weights=weights, minlength=minlength)
    monkeypatch.setattr(bdeu, "_DENSE_MAX_CELLS", 2000)
    monkeypatch.setattr(bdeu.np, "bincount", counting)
    split = build_family_table(X, np.zeros_like(X, dtype=bool), cards, **kw)
    monkeypatch.undo()
    assert lengths and max(lengths) <= 2000
    assert len(lengths) > n * 4          # the cap really split batches
    for a, b in zip(whole.loglik, split.loglik):
        assert np.array_equal(a, b)


def test_hand_computed_tiny_table():
    # Child x (2 states), parent y (2 states), ESS 2: α_ij = 2/2 = 1, α_ijk = 2/4 = 0.5.
    # y=0: x counts (2, 1), N=3;  y=1: x counts (0, 1), N=1.
    #   [lnΓ(1) − lnΓ(4)] + [lnΓ(2.5) − lnΓ(.5)] + [lnΓ(1.5) − lnΓ(.5)]
    # + [lnΓ(1) − lnΓ(2)] + [lnΓ(.5) − lnΓ(.5)] + [lnΓ(1.5) − lnΓ(.5)]
    # = −ln 6 + ln(1.5·0.5) + ln 0.5 − ln 1 + 0 + ln 0.5 = ln(0.75 · 0.25 / 6) = ln(1/32)
    X = np.array([[0, 0], [0, 0], [1, 0], [1, 1]])
    assert bdeu_local(X, (2, 2), 0, (1,), 2.0) == pytest.approx(math.log(1 / 32), abs=1e-12)
    # No parents: counts (2, 2), α = 2, α_k = 1: lnΓ(2) − lnΓ(6) + 2[lnΓ(3) − lnΓ(1)] = ln(4/120)
    assert bdeu_local(X, (2, 2), 0, (), 2.0) == pytest.approx(math.log(1 / 30), abs=1e-12)
    # Rows in which x was intervened do not count for x.
    X2 = np.vstack([X, [[1, 1], [0, 1]]])
    use = np.array([True] * 4 + [False] * 2)
    assert bdeu_local(X2, (2, 2), 0, (1,), 2.0, use=use) == pytest.approx(math.log(1 / 32), abs=1e-12)


def test_interventions_leave_rows_out_of_the_child_only():
    cards = (3, 2, 3, 2)
    X = _data(5, cards, 150)
    inter = np.zeros_like(X, dtype=bool)
    inter[:60, 2] = True                     # node 2 set by the experimenter in 60 rows
    inter[:, 3] = True                       # node 3 set in every row
    allowed = ~np.eye(4, dtype=bool)
    table = build_family_table(X, inter, cards, ess=5.0, max_parents=3, allowed=allowed)
    ref = build_family_table(X[60:], np.zeros((90, 4), dtype=bool), cards, ess=5.0,
                             max_parents=3, allowed=allowed)
    full = build_family_table(X, np.zeros_like(inter), cards, ess=5.0, max_parents=3, allowed=allowed)
    np.testing.assert_allclose(table.loglik[2], ref.loglik[2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(table.loglik[0], full.loglik[0], rtol=0, atol=1e-9)
    assert np.all(table.loglik[3] == 0.0)
    assert table.rows_used == (150, 150, 90, 0)


def test_mask_and_fan_in_define_the_families():
    cards = (2, 2, 3, 2, 2, 3)
    X = _data(7, cards, 80)
    n = len(cards)
    allowed = ~np.eye(n, dtype=bool)
    allowed[4, :] = False                    # 4 may be nobody's parent
    allowed[0, 5] = False                    # 0 → 5 forbidden
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=10.0, max_parents=2,
                               allowed=allowed)
    for i in range(n):
        cand = [j for j in range(n) if allowed[j, i]]
        want = {sum(1 << j for j in c) for k in range(3) for c in itertools.combinations(cand, k)}
        assert set(table.masks[i].tolist()) == want
        assert len(table.masks[i]) == len(want)
    assert family_count(n, 2, allowed) == table.n_families


def test_bdeu_is_score_equivalent():
    # BDeu gives Markov-equivalent DAGs the same score: x→y and y→x; a→b→c and a←b←c.
    cards = (3, 2, 4)
    X = _data(11, cards, 120)
    def s(child, pa):
        return bdeu_local(X, cards, child, pa, 7.0)
    assert s(0, ()) + s(1, (0,)) == pytest.approx(s(1, ()) + s(0, (1,)), abs=1e-9)
    chain = s(0, ()) + s(1, (0,)) + s(2, (1,))
    back = s(2, ()) + s(1, (2,)) + s(0, (1,))
    assert chain == pytest.approx(back, abs=1e-9)


def test_compressed_index_round_trip():
    n = 7
    for i in range(n):
        c = np.arange(1 << (n - 1))
        m = expand(c, i)
        assert not np.any((m >> i) & 1)
        np.testing.assert_array_equal(compress(m, i), c)


def test_a_parent_set_past_2_to_the_60_configurations_is_refused():
    cards = (2,) + (16,) * 16
    X = np.zeros((5, len(cards)), dtype=np.int64)
    parents = np.arange(1, 17, dtype=np.int64).reshape(1, 16)     # 16^16 · 2 = 2^65 cells
    with pytest.raises(ValueError, match="too many configurations"):
        bdeu.score_families(X, cards, 0, parents, 1.0)


def test_huge_sparse_batches_split_where_their_keys_would_overflow():
    """Ten families of 2^60 cells each: one batch's keys would pass 2^63 and wrap, so it is
    split; every score equals the family scored alone."""
    rng = np.random.default_rng(4)
    cards = (4,) + (16,) * 16 + (4, 4)
    X = np.stack([rng.integers(0, c, 60) for c in cards], axis=1)
    fams = [list(c) + [e] for c in itertools.islice(itertools.combinations(range(1, 17), 14), 5)
            for e in (17, 18)]
    parents = np.array(fams, dtype=np.int64)
    assert all(math.prod(cards[p] for p in f) * cards[0] == 2 ** 60 for f in fams)
    together = bdeu.score_families(X, cards, 0, parents, 10.0)
    alone = [bdeu_local(X, cards, 0, tuple(f), 10.0) for f in fams]
    np.testing.assert_allclose(together, alone, rtol=0, atol=1e-9)


def test_a_node_is_never_its_own_parent_even_if_the_mask_allows_it():
    cards = (2, 3, 2)
    X = _data(1, cards, 50)
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=1.0, max_parents=2,
                               allowed=np.ones((3, 3), dtype=bool))
    for i in range(3):
        assert not any(int(m) >> i & 1 for m in table.masks[i])
    assert table.n_families == family_count(3, 2)
