"""Tables built once per session from simulated measured trials (small: EN and DP only)."""

from contextlib import contextmanager

import pytest

from graspaff.compiler.tabulate import BuildSettings, rebuild
from graspaff.simulate_measured import DEFAULT_OBJECTS, measured_truth, simulate_measured
from graspaff.trials import write_trials_csv

from tests.measured.schemas import given, learned

FAST = BuildSettings(networks=("en", "dp"), intervals=False, next_trial=False, built_at=0)


def build(schema, tmp, n=400, seed=3, settings=FAST, n_objects=DEFAULT_OBJECTS):
    """Simulate ``n`` trials of ``seed``'s truth (``n_objects`` objects), write them and
    build ``tmp/<schema>.msgpack``."""
    truth = measured_truth(schema, seed=seed, n_objects=n_objects)
    trials = simulate_measured(truth, seed=seed, n_trials=n)
    csv = tmp / f"{schema.name}.csv"
    write_trials_csv(csv, trials, schema)
    out = tmp / f"{schema.name}.msgpack"
    result, _ = rebuild(out, settings, data=csv, schema=schema)
    return out, result, truth, trials


@contextmanager
def started_follower(tmp, schema, trials):
    """``trials`` in a new SQLite store ``tmp/s.sqlite`` and an EN follower on it, started
    (its first table in ``tmp/t.msgpack``); closed on leaving."""
    from graspaff.compiler.follow import Follower, FollowSettings
    from graspaff.store import TrialStore
    with TrialStore(tmp / "s.sqlite", schema) as store:
        store.add_trials(trials)
    f = Follower(tmp / "s.sqlite", tmp / "t.msgpack",
                 FollowSettings(networks=("en",), default="en", built_at=0))
    try:
        f.start()
        yield f
    finally:
        f.close()


@pytest.fixture(scope="session")
def given_table(tmp_path_factory):
    return build(given(), tmp_path_factory.mktemp("given"))


@pytest.fixture(scope="session")
def learned_table(tmp_path_factory):
    return build(learned(), tmp_path_factory.mktemp("learned"))
