"""Credible intervals per entry (issue 11), against references computed here independently:

* entries that are one CPT row: the equal-tailed 90 % Beta interval (one end at the bound
  where no trial, or every trial, reached the desired state) from counts taken with numpy in
  the test;
* entries that marginalise (an unknown feature, an effect in between): a Monte Carlo written
  here — Dirichlet draws with numpy, the answer by brute force over the dense joint;
* widths shrink with support; the table stores the interval outwards; tables stay
  byte-reproducible; the runtime answers them and refuses where a table has none.
"""

from __future__ import annotations

import numpy as np
import pytest

from graspaff.compiler import tabulate as B
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.infer.uncertainty import interval_compact
from graspaff.runtime import loads_table
from graspaff.schema import parse_schema
from helpers import random_dataset, schema_toml

scipy_stats = pytest.importorskip("scipy.stats")


@pytest.mark.parametrize("prior_count", [0.05, 0.5, 3.0])
def test_exact_entries_are_beta_quantiles_of_the_goal_row(bundled_dataset, prior_count):
    """The Beta of the goal row's interval posterior — its counts plus ``prior_count``
    pseudo-counts on the desired state and as many spread over the other two, BDeu's α (here
    1/6) taken out: Beta(k + c, n − k + c), 0.5 is Jeffreys' —, equal-tailed, with an end at
    0 (1) where the desired state's count (the others') is 0."""
    data = bundled_dataset
    s = data.schema
    ix = s.index
    parents = [()] * s.n
    parents[ix("stability")] = (ix("rigidity"), ix("grasp"))
    net = fit_network(data, parents, name="two", method="hand", ess=6.0)
    iv = interval_compact(net, level=0.9, prior_count=prior_count)
    assert iv.method == "exact+monte-carlo" and iv.settings()["prior_count"] == prior_count
    # counts by hand: rows where stability was observed (all of them)
    v = data.values
    for r in range(3):
        for g in range(4):
            rows = (v[:, ix("rigidity")] == r) & (v[:, ix("grasp")] == g)
            counts = [int((v[rows, ix("stability")] == k).sum()) for k in range(3)]
            a, b = counts[0] + prior_count, counts[1] + counts[2] + prior_count
            lo, hi = scipy_stats.beta.ppf([0.05, 0.95], a, b)
            if a <= 1 < b:
                lo = 0.0
            if b <= 1 < a:
                hi = 1.0
            got = iv.compact.values[r, g]
            np.testing.assert_allclose(got, [lo, hi], atol=1e-9)
            assert scipy_stats.beta.cdf(got[1], a, b) - scipy_stats.beta.cdf(got[0], a, b) >= 0.9 - 1e-9


def test_monte_carlo_interval_is_equal_tailed_and_reaches_a_bound_the_draws_rise_to():
    """The draws' interval: the 5 % and 95 % quantiles; at 1 (0) when the draws pile up
    against 1 (0) — a probability of exactly 1 is then covered, as in the exact rule."""
    from graspaff.compiler.infer.uncertainty import _draws_interval
    rng = np.random.default_rng(3)
    mid = rng.beta(20, 20, 400)
    up = rng.beta(30, 0.6, 400)      # density rising to 1
    down = rng.beta(0.6, 30, 400)    # density rising to 0
    got = _draws_interval(np.stack([mid, up, down], axis=1), 0.9)
    np.testing.assert_allclose(got[0], np.quantile(mid, [0.05, 0.95]))
    assert got[1, 1] == 1.0 and got[1, 0] == pytest.approx(np.quantile(up, 0.05))
    assert got[2, 0] == 0.0 and got[2, 1] == pytest.approx(np.quantile(down, 0.95))
    from graspaff.compiler.infer.uncertainty import _beta_interval
    ex = _beta_interval(np.array([0.5, 5.5, 3.0]), np.array([5.5, 0.5, 3.0]), 0.9)
    q = scipy_stats.beta.ppf
    np.testing.assert_allclose(ex, [[0.0, q(0.95, 0.5, 5.5)], [q(0.05, 5.5, 0.5), 1.0],
                                    [q(0.05, 3, 3), q(0.95, 3, 3)]])


def test_draws_that_never_come_near_a_bound_do_not_reach_it():
    """The window rule's slack alone put the lower end at 0 for draws of a well-supported
    small probability (11 of 245 trials: 3–6 % of entries at 400 draws, 4 of 240: ~half):
    an end goes to the bound only where the draws reach it, as the exact rule's a <= 1 does;
    densities that rise to the bound still get it, mirrored at 1."""
    from graspaff.compiler.infer.uncertainty import _draws_interval
    rng = np.random.default_rng(7)
    far = rng.beta(11.5, 234.5, (400, 300))
    iv = _draws_interval(far.copy(), 0.9)
    assert (iv[:, 0] > 0).all() and (iv[:, 1] < 1).all()
    np.testing.assert_allclose(iv[:, 0], np.quantile(far, 0.05, axis=0))
    mirrored = _draws_interval(1.0 - far, 0.9)
    assert (mirrored[:, 1] < 1).all()
    for a in (0.6, 1.0, 1.5):                      # rising to (or flat at) the bound: reached
        near = rng.beta(a, 234.5, (400, 300))
        assert (_draws_interval(near.copy(), 0.9)[:, 0] == 0).all()
        assert (_draws_interval(1.0 - near, 0.9)[:, 1] == 1).all()


OTHER = schema_toml("chain", [
    ("f1", "object", ["a", "b", "c"]), ("f2", "object", ["x", "y"]),
    ("act", "action", ["push", "pull", "lift"]),
    ("moved", "effect", ["yes", "no"]), ("goal", "effect", ["ok", "meh", "bad"])],
    goal="goal", state="ok", weights={"ok": 2, "meh": 0, "bad": -1})


def _dense_answer(cpts, parents, cards, goal, goal_state, evidence):
    """P(goal = goal_state | evidence) by summing the dense joint (the test's own code)."""
    n = len(cards)
    letters = "abcdefghij"[:n]
    subs = ",".join("".join(letters[p] for p in parents[i]) + letters[i] for i in range(n))
    j = np.einsum(subs + "->" + letters, *cpts)
    idx = tuple(evidence.get(v, slice(None)) for v in range(n))
    sub = j[idx]
    keep = [v for v in range(n) if v not in evidence]
    axes = tuple(k for k, v in enumerate(keep) if v != goal)
    marg = sub.sum(axis=axes)
    return marg[goal_state] / marg.sum()


def test_marginalised_entries_match_an_independent_monte_carlo():
    schema = parse_schema(OTHER)
    data = random_dataset(schema, 300, seed=3)
    names = schema.names
    parents = [()] * schema.n
    parents[names.index("moved")] = (names.index("f1"), names.index("act"))
    parents[names.index("goal")] = (names.index("moved"), names.index("f2"))
    net = fit_network(data, parents, name="chain", method="hand", ess=3.0)
    iv = interval_compact(net, level=0.9, draws=3000, seed=1)
    assert iv.method == "monte-carlo"        # the goal's parent is an effect: no entry is one row
    rng = np.random.default_rng(99)
    f1, f2, act = names.index("f1"), names.index("f2"), names.index("act")
    points = [{f1: 0, f2: 1, act: 2}, {f1: 2, act: 0}, {f2: 0}, {}]
    draws = []
    for _ in range(3000):
        cpts = []
        for i in range(schema.n):
            g = rng.standard_gamma(net.posteriors[i])
            cpts.append(g / g.sum(axis=-1, keepdims=True))
        draws.append([_dense_answer(cpts, net.parents, schema.cards, schema.goal_index, 0, ev)
                      for ev in points])
    arr = np.sort(np.array(draws), axis=0)        # shortest window holding 90 % of the draws
    k = int(np.ceil(0.9 * len(arr)))
    ref = []
    for j in range(arr.shape[1]):
        w = arr[k - 1:, j] - arr[:len(arr) - k + 1, j]
        i = int(np.argmin(w))
        ref.append((arr[i, j], arr[i + k - 1, j]))
    ref = np.array(ref)
    q = [f1, f2, act]
    for k, ev in enumerate(points):
        code = tuple(ev.get(v, schema.cards[v]) for v in q)
        pos = tuple(code[iv.compact.axes.index(a)] if a in iv.compact.axes else None
                    for a in range(3))
        got = iv.compact.values[tuple(c for c in pos if c is not None)]
        np.testing.assert_allclose(got, ref[k], atol=0.02)


def test_intervals_narrow_with_support(bundled_dataset):
    """The same structure fit on nested subsets of the trials (a quarter, half, all): the
    median width over every entry shrinks, and the entries with more support are narrower
    at equal mean (pairs of entries whose means are within 0.05)."""
    data = bundled_dataset
    s = data.schema
    ix = s.index
    parents = [()] * s.n
    parents[ix("stability")] = (ix("height"), ix("rigidity"), ix("grasp"))
    rng = np.random.default_rng(0)
    order = rng.permutation(data.n_rows)
    medians = []
    for frac in (0.25, 0.5, 1.0):
        sub = data.subset(np.sort(order[: int(frac * data.n_rows)]))
        net = fit_network(sub, parents, name="h", method="hand", ess=10.0)
        v = interval_compact(net, draws=300).compact.values
        medians.append(float(np.median(v[..., 1] - v[..., 0])))
    assert medians[0] > medians[1] > medians[2], medians
    assert medians[2] < 0.6 * medians[0]


def test_table_stores_intervals_outwards_and_reproducibly(bundled_dataset):
    r1, _ = B.rebuild("unused", B.BuildSettings(networks=("k2", "en")), write=False)
    r2, _ = B.rebuild("unused", B.BuildSettings(networks=("k2", "en")), write=False)
    assert r1.data == r2.data
    t = r1.table
    assert t.has_intervals and t.format_version == 2
    arr = r1.arrays[1]
    comp = arr.interval
    pts = np.argwhere(np.ones(comp.values.shape[:-1], dtype=bool))
    for p in pts[:: max(1, len(pts) // 500)]:
        full = [0] * 7
        for k, a in enumerate(comp.axes):
            full[a] = int(p[k])
        o = sum(c * st for c, st in zip(full[:5], t.object_strides))
        a = sum(c * st for c, st in zip(full[5:], t.action_strides))
        lo, hi = t.interval_raw(o, a, 1)
        exact = comp.values[tuple(p)]
        assert lo / t.scale <= exact[0] + 1e-12 and hi / t.scale >= exact[1] - 1e-12
        # outwards by less than one unit at each end: no wider than it must be
        assert (hi - lo) / t.scale <= exact[1] - exact[0] + 2 / t.scale + 1e-12


def test_a_table_without_intervals_says_so(bundled_dataset):
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",), intervals=False), write=False)
    t = loads_table(result.data)
    assert not t.has_intervals and t.interval("dvd", 0) is None
    from graspaff.runtime.errors import QueryError
    with pytest.raises(QueryError, match="no credible intervals"):
        t.interval_raw(0, 0, 0)


def test_a_bad_credible_level_is_one_line(tmp_path, capsys):
    from graspaff.cli import main
    for level in ("1.5", "0", "-0.2"):
        # the range check is argparse's (graspaff.argtypes): exit 2 with one line
        with pytest.raises(SystemExit) as stop:
            main(["build", "--table", str(tmp_path / "t.msgpack"), "--interval-level", level,
                  "-q"])
        assert stop.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--interval-level" in err[0] and "allowed (0, 1)" in err[0], err
    assert not (tmp_path / "t.msgpack").exists()
