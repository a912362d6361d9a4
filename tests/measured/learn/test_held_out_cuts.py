"""Cut points of least held-out loss (compiler/measure/held_out.py) against independent
references: the closed-form leave-one-fold-out segment losses against an explicit refit per
fold (dictionaries of counts, one row at a time), the DP's optimum against brute force over
every placement of the cuts on the candidates, and the method on worlds whose answer is
known (a step: a cut at the step; no effect: mostly no cut)."""

import itertools
import math

import numpy as np
import pytest

from graspaff.compiler.measure.cuts import candidates, object_candidates
from graspaff.compiler.measure.held_out import held_out_cuts
from graspaff.compiler.measure.select import folds_of_rows


def _refit_fold_losses(cuts, x, y, zf, fold, r, n_states, q_other):
    """Independent, per fold: count the other folds' rows cell by cell, then score the
    fold's rows; prior ESS 10 % of the training rows over n_states · q_other · r cells."""
    out = {}
    for f in sorted(set(fold.tolist())):
        train = [i for i in range(len(x)) if fold[i] != f]
        alpha = 0.1 * len(train) / (n_states * q_other * r)
        counts = {}
        for i in train:
            cell = (sum(1 for c in cuts if c <= x[i]), int(zf[i]))
            counts.setdefault(cell, [0] * r)[int(y[i])] += 1
        out[f] = 0.0
        for i in np.flatnonzero(fold == f):
            n = counts.get((sum(1 for c in cuts if c <= x[i]), int(zf[i])), [0] * r)
            out[f] -= math.log((n[int(y[i])] + alpha) / (sum(n) + alpha * r))
    return out


def _refit_loss(cuts, x, y, zf, fold, r, n_states, q_other):
    """Independent: the total over the folds of :func:`_refit_fold_losses`."""
    return sum(_refit_fold_losses(cuts, x, y, zf, fold, r, n_states, q_other).values())


def _world(step: bool, seed=0, n_obj=10, per=6, r=3, noise=2.0):
    rng = np.random.default_rng(seed)
    true = rng.uniform(0, 100, n_obj)
    x, y, z, g = [], [], [], []
    for k, v in enumerate(true):
        for _ in range(per):
            a = int(rng.integers(3))
            hit = (v > 40) == bool(a % 2) if step else rng.random() < 0.5
            x.append(v + rng.normal(0, noise))
            y.append(0 if (hit and rng.random() < 0.85) else int(rng.integers(1, r)))
            z.append(a)
            g.append(f"o{k:02d}")
    return np.array(x), np.array(y), np.array(z), g


def test_dp_equals_brute_force_over_every_placement_and_the_refit_loss():
    for seed, named in ((0, True), (1, True), (2, False)):
        x, y, z, g = _world(True, seed=seed)
        groups = g if named else None
        kw = dict(r=3, n_states=4, q_other=3.0)
        cuts, info = held_out_cuts(x, y, z, max_states=4, groups=groups, **kw)
        mids = (object_candidates(x, g) if named else candidates(x))[0]
        fold, n_folds = folds_of_rows(x, groups)
        assert n_folds == (10 if named else 10) and info["candidates"] == len(mids)
        if not named:                      # brute force over 3 of ~60 value midpoints: too many
            mids = mids[::6]
            cuts, info = _on_candidates(x, y, z, mids, fold, kw)
        for k in range(1, 5):
            brute = min(_refit_loss(tuple(mids[list(s)]), x, y, z, fold, **kw)
                        for s in itertools.combinations(range(len(mids)), k - 1))
            assert math.isclose(info["loss"][k - 1], brute, rel_tol=1e-6, abs_tol=1e-5), (seed, k)
        # the chosen cuts' own refit loss is the least of all k
        assert math.isclose(_refit_loss(cuts, x, y, z, fold, **kw), min(info["loss"]),
                            rel_tol=1e-6, abs_tol=1e-5)


def _on_candidates(x, y, z, mids, fold, kw):
    """The DP restricted to given candidates (same code path: segment_losses + DP)."""
    from graspaff.compiler.measure.held_out import best_partitions, segment_losses
    order = np.argsort(x, kind="stable")
    pos = np.searchsorted(np.sort(x), mids, side="left")
    bounds = np.concatenate([[0], pos, [len(x)]])
    n_fold = np.bincount(fold)
    alpha = 0.1 * (len(x) - n_fold) / (kw["n_states"] * kw["q_other"] * kw["r"])
    L = segment_losses(fold[order], z[order], y[order], bounds, alpha, kw["r"])
    parts, losses = best_partitions(L, 4)
    k = int(np.argmin(losses))
    return tuple(float(mids[j - 1]) for j in parts[k]), {"loss": losses}


def test_a_step_gets_a_cut_and_a_useless_features_cuts_cost_little_on_fresh_objects():
    kw = dict(r=3, n_states=3, q_other=3.0)
    for seed in range(3, 9):
        x, y, z, g = _world(True, seed=seed, n_obj=20, per=10, noise=0.5)
        cuts, info = held_out_cuts(x, y, z, groups=g, max_states=3, **kw)
        below = np.sort(np.unique(np.round(x[x < 40], 6)))
        above = np.sort(np.unique(np.round(x[x > 40], 6)))
        # a cut in the gap between the objects either side of the step
        assert any(below.max() - 1 < c < above.min() + 1 for c in cuts), (seed, cuts)
        assert held_out_cuts(x, y, z, groups=g, max_states=3, **kw) == (cuts, info)
        # no effect: the least held-out loss has no complexity penalty, so a spurious cut may
        # win — by little (< 2.5 % of the loss), and on 40 fresh objects of the same world
        # it costs < 5 % against no cut
        x, y, z, g = _world(False, seed=seed, n_obj=20, per=10, noise=0.5)
        cuts, info = held_out_cuts(x, y, z, groups=g, max_states=3, **kw)
        assert min(info["loss"]) > 0.975 * info["loss"][0]
        x2, y2, z2, _ = _world(False, seed=seed + 100, n_obj=40, per=10, noise=0.5)
        X, Y, Z = (np.concatenate(p) for p in ((x, x2), (y, y2), (z, z2)))
        train = np.arange(len(X)) < len(x)
        fresh = [_fixed_fit_loss(c, X, Y, Z, train, kw) for c in (cuts, ())]
        assert fresh[0] < 1.05 * fresh[1], (seed, cuts, fresh)


def _fixed_fit_loss(cuts, x, y, z, train, kw):
    """Loss on the rows not in ``train`` of the family fitted on ``train`` (one fold: the
    refit reference with a fold for the training rows that is never scored)."""
    fold = np.where(train, 1, 0)
    r, n_states, q_other = kw["r"], kw["n_states"], kw["q_other"]
    alpha = 0.1 * int(train.sum()) / (n_states * q_other * r)
    counts = {}
    for xi, yi, zi in zip(x[train], y[train], z[train]):
        counts.setdefault((sum(c <= xi for c in cuts), zi), [0] * r)[yi] += 1
    total = 0.0
    for xi, yi, zi in zip(x[fold == 0], y[fold == 0], z[fold == 0]):
        n = counts.get((sum(c <= xi for c in cuts), zi), [0] * r)
        total -= math.log((n[yi] + alpha) / (sum(n) + alpha * r))
    return total


def test_one_value_or_one_object_gives_no_cut():
    x = np.full(30, 5.0)
    y = np.arange(30) % 2
    cuts, info = held_out_cuts(x, y, np.zeros(30, dtype=int), r=2, n_states=3, q_other=1.0,
                               max_states=3, groups=["a"] * 30)
    assert cuts == () and info["bins"] == 1


def test_a_build_without_object_names_uses_row_folds_and_records_the_search():
    from dataclasses import replace

    from graspaff.compiler.measure.resolve import resolve_measured
    from graspaff.simulate_measured import measured_truth, simulate_measured
    from tests.measured.schemas import learned
    s = learned()
    trials = simulate_measured(measured_truth(s, seed=4), seed=4, n_trials=300)
    named = resolve_measured(trials, s).measured["height"]["learned_on"]
    assert named["cuts_by_held_out_loss"]["folds"] == 30
    assert named["conditioned_on"] == ["texture", "grip"]
    # 3 height states × 2 textures keep 5 of 30 objects a cell, but 300 trials fit
    # texture's factor (10 rows in each of 2 textures × 2 grips × 2 outcomes): weighed there
    assert named["cuts_by_held_out_loss"]["placed_on"] == ["grip"]
    assert named["cuts_by_held_out_loss"]["weighed_on"] == ["texture"]
    bare = [replace(t, object="") for t in trials]
    got = resolve_measured(bare, s).measured["height"]["learned_on"]["cuts_by_held_out_loss"]
    assert got["folds"] == 10 and got["placed_on"] == ["grip"]


def test_a_feature_the_trials_can_weigh_is_weighed_not_placed(monkeypatch):
    """placement(): object features whose cells keep their objects are placed with unless
    those cells hold fewer than WEIGH_BELOW_OBJECTS_PER_CELL objects and the trials fit
    every other object feature as the fixed factor (OFFSET_ROWS_PER_CELL rows in each cell
    of their configurations × the actions' × goal states): then the actions alone, all of
    them weighed."""
    from graspaff.compiler.measure import resolve
    from graspaff.schema import parse_schema
    from tests.measured.schemas import learned
    s = learned()
    height, texture, grip = (s.names.index(n) for n in ("height", "texture", "grip"))
    objects = [f"o{k}" for k in range(30)]
    need = resolve.OFFSET_ROWS_PER_CELL * 2 * 2 * 2          # texture × grip × outcome
    assert resolve.placement(s, height, objects, (), int(need)) == [grip]
    assert resolve.placement(s, height, objects, (), int(need) - 1) == [grip, texture]
    assert resolve.placement(s, height, objects[:29], (), int(need) - 1) == [grip]  # 29 < 3·2·5
    # 60 objects keep 10 a cell with texture: placed with, the factor's pooling not needed
    sixty = [f"o{k}" for k in range(60)]
    assert resolve.placement(s, height, sixty, (), 10_000) == [grip, texture]
    assert resolve.placement(s, height, sixty[:59], (), 10_000) == [grip]
    monkeypatch.setattr(resolve, "WEIGH_FIRST", False)
    assert resolve.placement(s, height, objects, (), 10_000) == [grip, texture]
    monkeypatch.setattr(resolve, "WEIGH_FIRST", True)
    # two placeable features: the factor over both needs 2·3 × 2 × 2 × 10 = 240 rows
    two = parse_schema(s.source.replace('[[variable]]\nname = "grip"', '[[variable]]\n'
                                        'name = "colour"\nrole = "object"\n'
                                        'states = ["red", "green", "blue"]\n\n'
                                        '[[variable]]\nname = "grip"'))
    colour, grip = two.names.index("colour"), two.names.index("grip")
    many = [f"o{k}" for k in range(90)]                    # 3 · 2 · 3 · 5 objects
    assert resolve.placement(two, height, many, (), 240) == [grip]
    assert resolve.placement(two, height, many, (), 239) == [grip, texture, colour]
    # colour learned later (left out of this pass): texture's factor alone is enough, while
    # height × texture cells hold fewer than 10 objects (90 objects: 15 a cell, placed)
    assert resolve.placement(two, height, many[:59], (colour,), 80) == [grip]
    assert resolve.placement(two, height, many, (colour,), 10_000) == [grip, texture]


def test_weighted_segment_losses_equal_a_refit_per_row_with_the_others_ratio():
    """The placement's loss with the left-out features as a fixed factor
    (``segment_losses_weighted``) against a loop: per segment and held-out row, the bin's
    counts of the other folds' rows in the row's cell, times the ratio P(t | b, c) / P(t | c)
    counted from the other folds' rows (``other_ratios`` against its own loop too)."""
    from graspaff.compiler.measure.held_out import other_ratios, segment_losses_weighted
    rng = np.random.default_rng(1)
    n, r, nf = 120, 3, 7
    fold = rng.integers(0, nf, n)
    zc, zo, y = rng.integers(0, 3, n), rng.integers(0, 4, n), rng.integers(0, r, n)
    zb = zo * 3 + zc
    bounds = np.array([0, 10, 30, 55, 80, 100, 120])
    alpha = rng.uniform(0.1, 0.5, nf)
    w = other_ratios(fold, zb, y, r, nf, zc)
    for f in range(nf):
        tr = fold != f
        nt = int(tr.sum())
        for b in range(12):
            c = b % 3
            cb = np.array([((zb == b) & tr & (y == t)).sum() for t in range(r)])
            c0 = np.array([((zc == c) & tr & (y == t)).sum() for t in range(r)])
            ab, a0 = 0.1 * nt / (12 * r), 0.1 * nt / (3 * r)
            ref = ((cb + ab) / (cb.sum() + r * ab)) / ((c0 + a0) / (c0.sum() + r * a0))
            assert np.allclose(ref, w[f, b])
    L = segment_losses_weighted(fold, zc, zb, y, bounds, alpha, r, w)
    for a in range(len(bounds) - 1):
        for b in range(a + 1, len(bounds)):
            rows = range(bounds[a], bounds[b])
            total = 0.0
            for i in rows:
                cnt = np.zeros(r)
                for j in rows:
                    if fold[j] != fold[i] and zc[j] == zc[i]:
                        cnt[y[j]] += 1
                m = (cnt + alpha[fold[i]]) * w[fold[i], zb[i]]
                total -= math.log(m[y[i]] / m.sum())
            assert L[a, b] == pytest.approx(total, rel=1e-9)


def test_the_placement_weighs_the_left_out_features_only_with_enough_trials():
    """A world where the outcome follows a discrete feature the placement cannot afford
    (too few objects per cell) and not the measured one: with enough trials per cell of
    the factor, the placement weighs it in (recorded); with few, it does not."""
    from graspaff.compiler.measure import held_out
    x, y, z, g = _world(False, seed=3, n_obj=10, per=60)
    other = np.array([int(name[1:]) % 2 for name in g])
    kw = dict(r=3, n_states=3, q_other=6.0, max_states=3, groups=g, place=(z, 3.0))
    assert len(x) >= held_out.OFFSET_ROWS_PER_CELL * 2 * 3 * 3 > 60
    _, many = held_out_cuts(x, y, z * 2 + other, offset=(other, 2.0), **kw)
    assert many["weighed"] is True
    _, none = held_out_cuts(x[:60], y[:60], (z * 2 + other)[:60], offset=(other[:60], 2.0),
                            **{**kw, "groups": g[:60], "place": (z[:60], 3.0)})
    assert none["weighed"] is False


def test_the_nested_loss_equals_brute_force_with_a_refit_per_fold():
    """nested_losses against an independent reference: for every fold o and k, the
    placement of least refit held-out loss over the *other* folds (brute force over every
    placement), scored by fold o's refit loss; summed over the folds."""
    x, y, z, g = _world(True, seed=5)
    kw = dict(r=3, n_states=3, q_other=3.0)
    cuts, info = held_out_cuts(x, y, z, max_states=3, groups=g, **kw)
    mids = object_candidates(x, g)[0]
    fold, _ = folds_of_rows(x, g)
    per = {s: _refit_fold_losses(tuple(mids[list(s)]), x, y, z, fold, **kw)
           for k in range(3) for s in itertools.combinations(range(len(mids)), k)}
    for k in range(3):
        want = 0.0
        for o in sorted(set(fold.tolist())):
            pick = min((s for s in per if len(s) == k),
                       key=lambda s: sum(v for f, v in per[s].items() if f != o))
            want += per[pick][o]
        assert info["nested_loss"][k] == pytest.approx(want, rel=1e-6, abs=1e-5), k
    assert info["nested_loss"][0] == info["loss"][0]          # one bin: nothing to place
    assert info["bins"] == 1 + int(np.argmin(info["nested_loss"]))


def test_the_number_of_bins_is_chosen_by_the_nested_loss(monkeypatch):
    """A feature without effect: the plain held-out loss of the placement it picked favours
    more bins (the placement fitted the held-out objects' own noise) and keeps a spurious
    cut in most worlds; the nested loss, each object scored under cuts placed without it,
    keeps none in most, and never more bins than the plain loss. A step still gets its
    cut (test_a_step_gets_a_cut...)."""
    from graspaff.compiler.measure import held_out
    kw = dict(r=3, n_states=3, q_other=3.0, max_states=3)
    bins = {True: [], False: []}
    for nested in (True, False):
        monkeypatch.setattr(held_out, "NESTED_BINS", nested)
        for seed in range(30):
            x, y, z, g = _world(False, seed=seed, n_obj=20, per=10, noise=0.5)
            _, info = held_out_cuts(x, y, z, groups=g, **kw)
            bins[nested].append(info["bins"])
            assert ("nested_loss" in info) is nested
    assert sum(b == 1 for b in bins[True]) >= 15          # 16 of 30 (plain: 4)
    assert sum(b == 1 for b in bins[False]) <= 5
    assert all(a <= b for a, b in zip(bins[True], bins[False]))
