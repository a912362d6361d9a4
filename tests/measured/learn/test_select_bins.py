"""The number of learned bins chosen by leave-one-object-out held-out loss
(compiler/measure/select.py): the loss against a plain loop over the rows, the folds, and
the choice on worlds whose answer is known (a step: two bins; no effect: one)."""

import math

import numpy as np

from graspaff.compiler.measure.select import cv_cuts, family_loss, folds_of_rows


def _loop_loss(cuts, x, y, zf, train, test, r, n_states, q_other):
    """Independent: dictionaries of counts, one row at a time."""
    alpha = 0.1 * sum(train) / (n_states * q_other * r)
    counts = {}
    for xi, yi, zi, tr in zip(x, y, zf, train):
        if tr:
            cell = (sum(1 for c in cuts if c <= xi), zi)
            counts.setdefault(cell, [0] * r)[yi] += 1
    total = 0.0
    for xi, yi, zi, te in zip(x, y, zf, test):
        if te:
            n = counts.get((sum(1 for c in cuts if c <= xi), zi), [0] * r)
            total -= math.log((n[yi] + alpha) / (sum(n) + alpha * r))
    return total


def _world(step: bool, seed=0, n_obj=24, per=12):
    rng = np.random.default_rng(seed)
    true = rng.uniform(0, 100, n_obj)
    x, y, z, g = [], [], [], []
    for k, v in enumerate(true):
        for _ in range(per):
            a = int(rng.integers(2))
            p = (0.85 if v > 50 else 0.15) if step else 0.5
            x.append(v + rng.normal(0, 0.5))
            y.append(int(rng.random() < (p if a else 1 - p)))
            z.append(a)
            g.append(f"o{k:02d}")
    return np.array(x), np.array(y), np.array(z), g


def test_family_loss_matches_a_loop():
    x, y, z, g = _world(True, seed=1)
    fold, n = folds_of_rows(x, g)
    assert n == 24 and all(len(set(fold[np.array(g) == o])) == 1 for o in set(g))
    test = fold == 3
    for cuts in ((), (50.0,), (20.0, 70.0)):
        got = family_loss(cuts, x, y, z, ~test, test, r=2, n_states=3, q_other=2.0)
        want = _loop_loss(cuts, x, y, z, ~test, test, 2, 3, 2.0)
        assert math.isclose(got, want, rel_tol=1e-12)


def test_held_out_choice_finds_the_step_and_mostly_drops_a_useless_feature():
    kw = dict(r=2, q0=2, n_states=3, max_states=3, ess=10.0, q_other=2.0)
    null_cuts = 0
    for seed in range(2, 8):
        x, y, z, g = _world(True, seed=seed)
        cuts, info = cv_cuts(x, y, z, z, groups=g, **kw)
        assert any(abs(c - 50) < 3 for c in cuts) and info["folds"] == 24, (seed, cuts)
        assert min(info["loss"][1:]) < info["loss"][0] - 30          # the step is worth a bin
        assert cv_cuts(x, y, z, z, groups=g, **kw) == (cuts, info)   # deterministic
        x, y, z, g = _world(False, seed=seed)
        cuts, info = cv_cuts(x, y, z, z, groups=g, **kw)
        null_cuts += bool(cuts)
        # held-out selection has no complexity penalty: a spurious bin wins by < 2 nats
        assert info["loss"][info["bins"] - 1] > info["loss"][0] - 2.0
    assert null_cuts <= 2
    cuts, info = cv_cuts(x, y, z, z, groups=None, **kw)                # no object names
    assert info["folds"] == 10


def test_many_objects_are_dealt_into_at_most_max_object_folds():
    """Beyond MAX_OBJECT_FOLDS named objects: that many folds, every object's rows in one
    fold, the objects dealt round-robin by median value (each fold spans the range), the
    same folds whatever order the rows come in; at or below it, one fold per object."""
    from graspaff.compiler.measure.select import MAX_OBJECT_FOLDS
    rng = np.random.default_rng(5)
    n_obj = 3 * MAX_OBJECT_FOLDS + 7
    value = rng.uniform(0, 100, n_obj)
    obj = rng.integers(n_obj, size=20 * n_obj)
    x = value[obj] + rng.normal(0, 0.1, len(obj))
    g = [f"o{k:04d}" for k in obj]
    fold, n = folds_of_rows(x, g)
    assert n == MAX_OBJECT_FOLDS and fold.max() == MAX_OBJECT_FOLDS - 1
    seen = {}
    for k, f in zip(obj, fold):
        assert seen.setdefault(k, f) == f                      # an object never straddles
    present = np.array(sorted(seen))                           # by hand: medians, ranked
    med = np.array([np.median(x[obj == k]) for k in present])
    by_rank = np.argsort(med, kind="stable")
    assert [seen[present[i]] for i in by_rank] == [i % MAX_OBJECT_FOLDS for i in range(len(present))]
    perm = rng.permutation(len(x))
    fold2, _ = folds_of_rows(x[perm], [g[i] for i in perm])
    assert (fold2 == fold[perm]).all()
    few = obj < MAX_OBJECT_FOLDS
    fold3, n3 = folds_of_rows(x[few], [g[i] for i in np.flatnonzero(few)])
    assert n3 == len(set(obj[few]))
