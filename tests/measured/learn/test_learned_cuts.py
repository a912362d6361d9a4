"""Measured features, layer 3: cut points learned at build (deterministic, recorded with
the data they came from), the peers' cut points, the simulator's hidden truth, the plan."""

import numpy as np
import pytest

from graspaff.compiler.measure.cuts import (bdeu_cuts, candidates, equal_frequency_cuts,
                                            equal_width_cuts, mdlp_cuts)
from graspaff.compiler.plan import plan_build
from graspaff.simulate_measured import fresh_objects, measured_truth, simulate_measured

from tests.measured.conftest import build
from tests.measured.schemas import LEARNED, learned


def _step(n=600, seed=0):
    """A goal that flips at x = 70 (and again at 140), exactly: the cuts must find both."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 200, n)
    y = ((x >= 70) & (x < 140)).astype(np.int64)
    y = np.where(rng.random(n) < 0.05, 1 - y, y)
    return x, y, np.zeros(n, dtype=np.int64)


def test_bdeu_finds_a_step_and_is_deterministic():
    x, y, z = _step()
    cuts = bdeu_cuts(x, y, z, r=2, q0=1, n_states=3, max_states=3, ess=10.0)
    assert len(cuts) == 2 and abs(cuts[0] - 70) < 2 and abs(cuts[1] - 140) < 2
    assert cuts == bdeu_cuts(x, y, z, r=2, q0=1, n_states=3, max_states=3, ess=10.0)
    # no signal: no cut (the score pays for every bin it adds)
    flat = np.random.default_rng(1).integers(0, 2, len(x))
    assert bdeu_cuts(x, flat, z, r=2, q0=1, n_states=3, max_states=3, ess=10.0) == ()


def test_peers_and_candidates():
    x, y, z = _step()
    assert len(equal_width_cuts(x, max_states=4)) == 3
    assert len(equal_frequency_cuts(x, max_states=4)) == 3
    m = mdlp_cuts(x, y, r=2, max_states=3)
    assert len(m) == 2 and abs(m[0] - 70) < 2
    mids, pos = candidates(np.repeat([1.0, 2.0, 3.0], 5))
    assert list(mids) == [1.5, 2.5] and list(pos) == [5, 10]
    # a cut never lands on a training value
    assert not set(bdeu_cuts(x, y, z, r=2, q0=1, n_states=3, max_states=3, ess=10.0)) & set(x)


def test_learned_build_is_byte_identical_and_records_its_data(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = build(learned(), tmp_path / "a", n=300, seed=5)
    b = build(learned(), tmp_path / "b", n=300, seed=5)
    assert a[0].read_bytes() == b[0].read_bytes()
    meta = a[1].payload["measured"]["height"]
    assert meta["origin"] == "learned:held-out" and meta["learned_on"]["method"] == "held-out"
    assert meta["learned_on"]["conditioned_on"] == ["texture", "grip"]
    assert meta["learned_on"]["cuts_by_held_out_loss"]["folds"] == 30


def test_learned_cuts_refuse_trials_without_values(tmp_path, capsys):
    from graspaff.cli import main
    (tmp_path / "s.toml").write_text(LEARNED)
    (tmp_path / "t.csv").write_text("trial,height,texture,grip,outcome\n1,50,smooth,pinch,held\n"
                                    "2,tall,smooth,pinch,held\n")
    rc = main(["build", "--data", str(tmp_path / "t.csv"), "--schema", str(tmp_path / "s.toml"),
               "--table", str(tmp_path / "t.msgpack")])
    err = capsys.readouterr().err
    assert rc == 2 and "trial 2 has no measured height" in err and "Traceback" not in err
    assert not (tmp_path / "t.msgpack").exists()


def test_simulator_hides_its_thresholds_and_measures_with_noise(tmp_path, capsys):
    from graspaff.cli import main
    s = learned()
    truth = measured_truth(s, seed=4)
    th = truth.thresholds[0]
    assert len(th) == 2 and 0.0 < th[0] < th[1] < 200.0
    trials = simulate_measured(truth, seed=4, n_trials=200)
    assert all(t.values[0] is not None and 0.0 <= t.values[0] <= 200.0 for t in trials)
    # the same object measures differently from trial to trial (noise), about its true value
    by_obj = {}
    for t in trials:
        by_obj.setdefault(t.object, []).append(t.values[0])
    spread = [np.std(v) for v in by_obj.values() if len(v) > 3]
    assert 0.5 < np.median(spread) < 4.0                       # 1 % of a 200 mm range
    assert simulate_measured(truth, seed=4, n_trials=200) == trials
    new = fresh_objects(truth, seed=4, n_objects=5)
    assert new.thresholds == truth.thresholds and new.objects[0][0] == "obj31"
    (tmp_path / "s.toml").write_text(LEARNED)
    assert main(["simulate", "--schema", str(tmp_path / "s.toml"), "--print-truth", "--seed", "4"]) == 0
    assert f"{th[0]:.3f}" in capsys.readouterr().out
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:   # argparse's range check: exit 2, one line
        main(["simulate", "--schema", str(tmp_path / "s.toml"), "--out", str(tmp_path / "t.csv"),
              "--trials", "50", "--noise", "2"])
    assert stop.value.code == 2 and "--noise" in capsys.readouterr().err
    assert not (tmp_path / "t.csv").exists()


def test_plan_prices_the_cut_search():
    plan = plan_build(learned(), ["en"], 1500)
    stage = [st for st in plan.stages if st.name.startswith("cut points")]
    assert len(stage) == 1 and "held-out" in stage[0].detail and stage[0].cost.seconds > 0
    assert not [st for st in plan_build(learned().__class__.from_dict(
        {**learned().to_dict(), "variables": [
            {k: v for k, v in var.items() if k != "measured"} for var in learned().to_dict()["variables"]]}),
        ["en"], 1500).stages if st.name.startswith("cut points")]



def test_plan_prices_the_search_the_build_ran():
    """build bins the trials before it plans: the plan prices the candidates and passes the
    search took (29 between 30 objects), not the bounds (96, 1 + SWEEPS), which refused a
    50 000-trial build that takes seconds."""
    def stage(**kw):
        plan = plan_build(learned(), ["en"], 50000, **kw)
        return plan, next(st for st in plan.stages if st.name.startswith("cut points"))
    _, bound = stage()
    plan, ran = stage(searched={"height": (29, 1)})
    assert "29 candidates" in ran.detail and "at most" not in ran.detail
    assert ran.cost.seconds < bound.cost.seconds / 5 and plan.refusal() is None
    # the recorded search never prices above the bounds
    _, over = stage(searched={"height": (500, 9)})
    assert over.cost.seconds == bound.cost.seconds


def test_build_plans_with_its_own_cut_search(tmp_path):
    from graspaff.compiler.tabulate import BuildSettings, rebuild
    from graspaff.schema import parse_schema
    from graspaff.trials import write_trials_csv
    schema = parse_schema(LEARNED)
    trials = simulate_measured(measured_truth(schema, seed=3), seed=3, n_trials=400)
    write_trials_csv(tmp_path / "m.csv", trials, schema)
    plan = rebuild(tmp_path / "t.msgpack", BuildSettings(built_at=0, networks=("en",)),
                   data=tmp_path / "m.csv", schema=schema, plan_only=True)
    st = next(s for s in plan.stages if s.name.startswith("cut points"))
    assert "at most" not in st.detail and " 1 pass(es)" in st.detail

def test_follow_serves_the_cut_points_and_bins_new_labels(tmp_path):
    from graspaff.runtime.table.lookup import load_table
    from graspaff.store import TrialStore
    from tests.measured.conftest import started_follower
    s = learned()
    truth = measured_truth(s, seed=2)
    trials = simulate_measured(truth, seed=2, n_trials=300)
    with started_follower(tmp_path, s, trials) as f:
        t = load_table(tmp_path / "t.msgpack")
        cuts = t.measured["height"].cuts
        assert t.measured_meta["height"]["origin"] == "learned:held-out"
        x = 199.0
        with TrialStore(tmp_path / "s.sqlite") as store:
            v = s.variables[0]
            store.add_trial((v.bin(x), 0, 0, 0), values=(x, None, None, None))
        assert f.step() is not None
        t2 = load_table(tmp_path / "t.msgpack")
        assert t2.measured["height"].cuts == cuts        # the start's cut points stay
        assert t2.provenance["n_trials"] == 301


def test_object_candidates_lie_between_objects():
    from graspaff.compiler.measure.cuts import object_candidates
    x = np.array([10.0, 11.0, 9.5, 30.0, 31.0, 29.0, 50.0, 52.0])
    g = ["a", "a", "a", "b", "b", "b", "c", "c"]
    mids, pos = object_candidates(x, g)
    assert list(mids) == [20.0, 40.5] and list(pos) == [3, 6]
    assert object_candidates(x, ["a"] * 8) is None and object_candidates(x, [""] * 8) is None
