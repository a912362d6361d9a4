"""States no measurement reaches: when the learned cut points make fewer bins than the
feature has states, its top states are structural zeros of the parameter fit — an unknown
value (NaN, out of range, ``?``) is averaged over the states a value can reach, the
credible intervals' draws never give the others mass, and the next-trial gain of an unknown
value is not inflated by prior-only rows (docs/method.md, "The number of states")."""

import numpy as np
import pytest

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.choice.next_trial import gain_compact
from graspaff.compiler.infer.posterior_draws import _draw_network
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.measure import reach, resolve_measured
from graspaff.runtime.table.lookup import load_table
from graspaff.simulate_measured import measured_truth, simulate_measured

from tests.measured.conftest import FAST, build, started_follower
from tests.measured.schemas import learned

FIX = 1.0 / 65535 + 1e-12          # the table's fixed point


def _trials(seed, n):
    schema = learned()
    return schema, simulate_measured(measured_truth(schema, seed=seed), seed=seed, n_trials=n)


def _en_parents(schema):
    g = schema.goal_index
    return [tuple(j for j in (*schema.object_vars, *schema.action_vars)) if i == g else ()
            for i in range(schema.n)]


@pytest.mark.parametrize("seed,n,bins", [(5, 758, 1), (4, 400, 2)])
def test_an_unknown_value_is_averaged_over_the_reachable_states_only(tmp_path, seed, n, bins):
    """Independent reference from the trials themselves: the design distribution of the
    reached bins, (N_s + ESS / reach) / (N + ESS), mixes the table's own answers for the
    reached codes; the unreached states carry no weight (before: 3 % of it went to their
    prior-only answers — seed 5: 0.072 for a pinch where every measured height says 0.044)."""
    schema = learned()
    out, res, _, trials = build(schema, tmp_path, n=n, seed=seed, settings=FAST)
    t = load_table(out)
    cuts = t.measured["height"].cuts
    assert len(cuts) + 1 == bins
    codes = [c.codes[0] for c in resolve_measured(trials, schema).trials]
    ess = 0.1 * len(codes)
    w = np.array([codes.count(s) + ess / bins for s in range(bins)]) / (len(codes) + ess)
    for net in ("en", "dp"):
        for tex in (0, 1):
            for a in range(t.n_actions):
                want = sum(w[s] * t.stability([s, tex], a, net).probs[0] for s in range(bins))
                for unknown in (None, float("nan"), 1e9):
                    got = t.stability([unknown, tex], a, net).probs[0]
                    assert got == pytest.approx(want, abs=2 * FIX), (net, tex, a, unknown)
    if bins == 1:     # one bin: an unknown height is that bin, to the last bit
        for a in range(t.n_actions):
            assert (t.stability([None, 0], a, "en").raw == t.stability([50.0, 0], a, "en").raw)


def test_the_fit_gives_unreached_states_probability_zero():
    schema, trials = _trials(5, 758)
    res = resolve_measured(trials, schema)
    assert res.cuts["height"] == ()
    r = reach(schema, res.cuts)
    assert r == (1, 2, 2, 2)
    ds = Dataset.from_trials(res.trials, schema, r)
    net = fit_network(ds, _en_parents(schema), name="EN", method="en")
    h = schema.names.index("height")
    assert net.cpts[h].tolist() == [1.0, 0.0, 0.0]
    assert net.posteriors[h][1:].tolist() == [0.0, 0.0]
    # the reached state's prior is the whole ESS: a variable of `reach` states
    assert net.prior_alphas[h] == pytest.approx(0.1 * len(trials))
    assert net.settings["reach"] == [1, 2, 2, 2]
    # without a reach the old fit: every state a share of the prior
    old = fit_network(Dataset.from_trials(res.trials, schema), _en_parents(schema),
                      name="EN", method="en")
    assert old.cpts[h][1] > 0.02 and old.reach is None


def test_interval_draws_never_give_an_unreached_state_mass():
    schema, trials = _trials(4, 400)
    res = resolve_measured(trials, schema)
    ds = Dataset.from_trials(res.trials, schema, reach(schema, res.cuts))
    net = fit_network(ds, _en_parents(schema), name="EN", method="en")
    h = schema.names.index("height")
    rng = np.random.default_rng(0)
    for _ in range(50):
        d = _draw_network(net, rng, [h, schema.goal_index], 0.5)
        assert d.cpts[h][2] == 0.0 and d.cpts[h][:2].sum() == pytest.approx(1.0)
        assert d.reach == net.reach


def test_the_next_trial_gain_of_an_unknown_value_is_the_reached_bins():
    """One bin reached: the gain of a trial with the height unknown is the gain at that bin
    (before, the prior-only rows of the two unreached states — the largest gains of the
    table — were mixed in)."""
    schema, trials = _trials(5, 758)
    res = resolve_measured(trials, schema)
    ds = Dataset.from_trials(res.trials, schema, reach(schema, res.cuts))
    comp = gain_compact(fit_network(ds, _en_parents(schema), name="EN", method="en"))
    # axes: height (3 + unknown), texture (2 + unknown), grip (2 + unknown); unknown last
    assert comp.axes[0] == schema.names.index("height")
    gain = comp.values
    assert gain[0].max() > 0 and np.allclose(gain[3], gain[0])
    old = gain_compact(fit_network(Dataset.from_trials(res.trials, schema), _en_parents(schema),
                                   name="EN", method="en")).values
    assert (old[3] > old[0] + 1e-3).all()


def test_reach_is_widened_by_the_data_and_kept_by_subsets():
    schema, trials = _trials(5, 758)
    res = resolve_measured(trials, schema)
    ds = Dataset.from_trials(res.trials, schema, (1, 2, 2, 2))
    assert ds.reach == (1, 2, 2, 2)
    assert ds.subset(np.arange(10)).reach == ds.reach
    assert ds.observational().reach == ds.reach
    # a trial that gave a state by name is data: the reach widens to it
    vals = ds.values.copy()
    vals[0, 0] = 2
    assert Dataset.reach_of(vals, (1, 2, 2, 2), schema.cards) is None
    vals[0, 0] = 1
    assert Dataset.reach_of(vals, (1, 2, 2, 2), schema.cards) == (2, 2, 2, 2)
    with pytest.raises(ValueError, match="past its variable's reach"):
        Dataset(schema, vals, ds.intervened, ds.objects, (1, 2, 2, 2))


def test_a_follower_fits_the_same_structural_zeros(tmp_path):
    """`graspaff follow` bins with the start's cut points and fits as the build does: its
    table's answer for an unknown height is the one reached bin's."""
    schema, trials = _trials(5, 758)
    with started_follower(tmp_path, schema, trials):
        t = load_table(tmp_path / "t.msgpack")
        assert t.measured["height"].cuts == ()
        for a in range(t.n_actions):
            assert t.stability([None, 0], a).raw == t.stability([120.0, 0], a).raw


def test_learn_and_report_load_the_same_reach(tmp_path):
    """`learn` and `report` load through resolve.binning: the codes and the reach of the build."""
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.measure.resolve import binning
    from graspaff.trials import write_trials_csv
    schema, trials = _trials(5, 758)
    write_trials_csv(tmp_path / "t.csv", trials, schema)
    ds = load_dataset(tmp_path / "t.csv", schema, transform=binning(schema))
    assert ds.reach == (1, 2, 2, 2) and (ds.values[:, 0] == 0).all()
    net = fit_network(ds, _en_parents(schema), name="EN", method="en")
    assert net.cpts[schema.names.index("height")].tolist() == [1.0, 0.0, 0.0]
