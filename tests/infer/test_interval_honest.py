"""Intervals that follow the stored answer (issue 19) in bounded memory (issue 20).

* the point answer lies inside its own stored interval at every entry, for both meanings of
  unknown, and the build refuses a table where it would not;
* chunked Monte Carlo gives the same intervals as one pass; no warning on any path, even
  with pseudo-counts near 0 on rows of tiny Dirichlet shapes;
* the interval's prior is Jeffreys' whatever BDeu's α; the planner's ``interval_cost`` is a
  pure estimate that grows with the draws, the structures and the catalog meaning.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from graspaff.compiler import tabulate as B
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.infer.uncertainty import interval_compact


def _entries_inside(table) -> tuple[int, int]:
    g = table.schema.goal_state
    inside = total = 0
    for k in range(len(table.networks)):
        for o in range(table.n_object_points):
            for a in range(table.n_action_points):
                lo, hi = table.interval_raw(o, a, k)
                inside += lo <= table.stability_raw(o, a, k)[g] <= hi
                total += 1
    return inside, total


@pytest.mark.parametrize("unknown", ["independent", "catalog"])
def test_point_inside_its_interval_everywhere(bundled_csv, unknown):
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",), unknown=unknown,
                                                    interval_bootstrap=2),
                          data=bundled_csv, write=False)
    inside, total = _entries_inside(result.table)
    assert total == result.table.n_object_points * result.table.n_action_points
    assert inside == total
    settings = result.table.network_info(0)["settings"]["interval"]
    assert settings["unknown"] == unknown and settings["structures"] >= 2


def test_the_build_refuses_a_point_outside_its_interval(bundled_dataset):
    data = bundled_dataset
    models = B.learn_models(data, ("k2",))
    m, st, se = models["k2"]
    arr = B.network_arrays("k2", m, data, structure=st, settings=se, intervals=True)
    g = data.schema.goal_state
    iv = arr.interval
    # move every interval above its point: the stored one no longer holds the answer
    p = arr.stability.on_axes(iv.axes)[..., g]
    bad = np.stack([np.minimum(p + 0.2, 1.0), np.minimum(p + 0.3, 1.0)], axis=-1)
    import dataclasses
    from graspaff.compiler.infer.inference import Compact
    arr = dataclasses.replace(arr, interval=Compact(iv.axes, np.broadcast_to(
        bad, iv.values.shape).copy(), iv.n_axes))
    with pytest.raises(B.TableVerifyError, match="outside its own interval"):
        B.build_table(data, [arr], default="k2", seed=0, params={}, built_at=0)


def test_chunks_give_the_same_intervals_and_nothing_warns(bundled_dataset):
    data = bundled_dataset
    s = data.schema
    ix = s.index
    parents = [()] * s.n
    parents[ix("stability")] = (ix("height"), ix("rigidity"), ix("texture"), ix("grasp"))
    net = fit_network(data, parents, name="t", method="hand", ess=0.05)   # tiny α per cell
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = interval_compact(net, draws=60, prior_count=1e-3)
        many = interval_compact(net, draws=60, prior_count=1e-3, chunk_bytes=60 * 8 * 7)
    assert many.chunks > 1 and one.chunks == 1
    np.testing.assert_array_equal(one.compact.values, many.compact.values)


def test_chunks_over_a_structure_average_keep_small_draws_and_replay_large_ones(
        bundled_dataset, monkeypatch):
    """Over several structures and chunks, the draws of a member with a small answer are
    kept between chunks and a large member's are replayed from their generator state: the
    intervals are bit-for-bit those of one chunk."""
    from graspaff.compiler.infer import uncertainty
    data = bundled_dataset
    s = data.schema
    ix = s.index
    small, large = [()] * s.n, [()] * s.n
    small[ix("stability")] = (ix("grasp"),)
    large[ix("stability")] = (ix("height"), ix("rigidity"), ix("texture"), ix("grasp"))
    mix = [(0.6, fit_network(data, small, name="t", method="hand", ess=1.0)),
           (0.4, fit_network(data, large, name="t", method="hand", ess=1.0))]
    chosen = []
    real = uncertainty.kept_members

    def spy(*a):
        chosen.append(real(*a))
        return chosen[-1]
    monkeypatch.setattr(uncertainty, "kept_members", spy)
    monkeypatch.setattr(uncertainty, "KEEP_FRACTION", 0.5)   # room for the small one only
    one = interval_compact(mix[0][1], structures=mix, draws=60)
    many = interval_compact(mix[0][1], structures=mix, draws=60, chunk_bytes=60 * 8 * 9)
    assert one.chunks == 1 and many.chunks > 1
    assert chosen == [[True, False]]          # the small member kept, the large one replayed
    np.testing.assert_array_equal(one.compact.values, many.compact.values)


def test_the_interval_prior_is_its_own_not_bdeus(bundled_dataset):
    """The interval's posterior is the counts plus Jeffreys' ½ per cell whatever BDeu's α:
    the same structure fitted with ESS 1 and ESS 500 (α 1/12 and 41.7 per cell) gets the same
    intervals, though the point answers differ; a strong α would otherwise pull the interval
    off the trials (a goal with one parent and α = 15 missed its truth at every entry)."""
    data = bundled_dataset
    s = data.schema
    parents = [()] * s.n
    parents[s.index("stability")] = (s.index("grasp"),)
    weak = fit_network(data, parents, name="g", method="hand", ess=1.0)
    strong = fit_network(data, parents, name="g", method="hand", ess=500.0)
    assert not np.allclose(weak.cpts[s.index("stability")], strong.cpts[s.index("stability")])
    a = interval_compact(weak).compact.values
    b = interval_compact(strong).compact.values
    np.testing.assert_allclose(a[:-1], b[:-1], atol=1e-12)     # every known grasp: exact Beta
    with pytest.raises(ValueError, match="must be > 0"):
        interval_compact(weak, prior_count=0.0)


def test_interval_cost_is_an_estimate_that_grows():
    """The planner's estimate of the interval stage (what decides): more draws, more Monte
    Carlo entries and more cells per draw cost more; memory is one chunk of draws (sorted in
    place), not draws x entries."""
    from graspaff.compiler.infer.uncertainty import CHUNK_BYTES
    from graspaff.compiler.plan.costs import Member, interval_cost
    one = [Member(1.0, 300, 3, 900)]
    c1, c2 = interval_cost(360, 300, 100, one), interval_cost(360, 300, 400, one)
    c3 = interval_cost(4680, 4600, 400, [Member(1.0, 4600, 3, 13 * 900)])
    assert 0 < c1.seconds < c2.seconds < c3.seconds and 0 < c1.bytes <= c2.bytes < c3.bytes
    big = interval_cost(360, 300, 10**7, one)     # draws x entries: 24 GB, ~90 chunks
    assert big.seconds > 100 * c2.seconds
    assert big.bytes <= CHUNK_BYTES * 11 // 10 + CHUNK_BYTES // 4 + (300 * 3 + 900) * 8 * 4


def test_interval_cost_replays_only_the_structures_it_cannot_keep():
    """Over several chunks, a structure with a small answer is drawn once (its draws kept),
    a large one once per chunk: the estimate follows the large member's share of the draws,
    as interval_compact does."""
    from graspaff.compiler.plan.costs import Member, interval_cost
    entries, draws = 1_270_080, 400                  # 12 features, 8 axes: 16 chunks
    small = Member(0.833, 42, 3, 129)
    large = Member(0.167, 181_440, 3, 135_039)
    both = interval_cost(entries, entries, draws, [small, large]).seconds
    alone = interval_cost(entries, entries, draws, [Member(1.0, 42, 3, 129)]).seconds
    heavy = interval_cost(entries, entries, draws,
                          [Member(0.5, 42, 3, 129), Member(0.5, 181_440, 3, 135_039)]).seconds
    assert alone < both < heavy
    # measured 39 s CPU for this mixture (gen12 seed 6, 5 resamples); within 2x either way
    assert 20 < both < 80


def test_an_answer_over_no_axes_is_read_without_unravelling():
    """An interval chunk over no axes (one entry) is read as that entry: the reader used to
    unravel its indices into the 0-d shape, which numpy refuses ("multiple indices are not
    supported for 0d arrays": a generated schema's build raised it in the long conformance
    sweep, seed 144, on a loaded machine)."""
    from graspaff.compiler.infer.uncertainty import _Reader
    read = _Reader(np.array([0]), (), ())
    assert read((), np.array(0.25)).tolist() == [0.25]


def test_a_goal_without_parents_gets_one_interval_round_its_share(bundled_dataset):
    """A goal with no parents answers the same everywhere: one interval, holding the share
    of the goal state in the trials."""
    from graspaff.compiler.infer.inference import stability_compact
    data = bundled_dataset
    net = fit_network(data, [()] * data.schema.n, name="t", method="hand")
    iv = interval_compact(net, draws=200, mean=stability_compact(net))
    g = data.schema.goal_index
    share = float(np.mean(data.values[:, g] == data.schema.goal_state))
    lo, hi = np.asarray(iv.compact.values).reshape(-1, 2)[0]
    assert 0.0 < lo < share < hi < 1.0
