"""Four stations and an importer on one PostgreSQL through faults: nothing acknowledged is
lost, nothing is stored twice, no plan item is labelled twice, and the table built from
PostgreSQL is byte-identical to the one built from an SQLite copy of the same trials."""

from __future__ import annotations

import os

import pytest

from stations_faults import sweep


def _check(res):
    assert res.lost == 0 and res.duplicates == 0 and res.unknown == 0, res
    assert res.double_items == 0 and not res.count_mismatch and res.import_ok, res
    assert res.acked > 0 and res.labels >= res.acked


def _same_table_and_csv(url, tmp_path, networks, build=True, extra=()):
    from graspaff.cli import main
    from graspaff.store import TrialStore
    pg_csv, lite_csv, lite = tmp_path / "pg.csv", tmp_path / "lite.csv", tmp_path / "copy.sqlite"
    assert main(["store", "export", str(pg_csv), "--store", url]) == 0
    with TrialStore(lite, TrialStore.recorded_schema(url)) as s:
        s.import_csv(pg_csv, keep_ids=True)
    assert main(["store", "export", str(lite_csv), "--store", str(lite)]) == 0
    assert pg_csv.read_bytes() == lite_csv.read_bytes()
    if not build:
        return
    out = {}
    for name, where in (("pg", url), ("lite", str(lite))):
        out[name] = tmp_path / f"{name}.msgpack"
        assert main(["build", "--store", where, "--out", str(out[name]), "--networks", networks,
                     "--default", networks.split(",")[0], "--built-at", "1700000000", "-q",
                     *extra]) == 0
    assert out["pg"].read_bytes() == out["lite"].read_bytes()


def test_a_few_faults_lose_nothing(schema, pg_cluster, tmp_path):
    res = sweep(pg_cluster, tmp_path, schema, objects=("cup", "dvd", "pump"), reps=4,
                kills=1, restarts=1, outages=1, outage_s=1.0, seed=3, pause=0.03,
                gap=(0.2, 0.5))
    _check(res)
    assert res.faults == {"kill": 1, "restart": 1, "outage": 1} and res.journaled_acks > 0
    _same_table_and_csv(res.url, tmp_path, "k2", build=False)


def test_build_from_postgresql_is_byte_identical_to_sqlite(schema, pg_cluster, tmp_path,
                                                           bundled_csv):
    """Compile from either: the same trials give the same table and the same CSV."""
    from graspaff.store import TrialStore
    url = pg_cluster.new_db()
    with TrialStore(url, schema) as s:
        s.import_csv(bundled_csv, keep_ids=True)
        s.retract(7)
        s.add_trial((0,) * schema.n, object="cup")   # an id from the sequence, after the import
    _same_table_and_csv(url, tmp_path, "k2", extra=("--no-intervals",))


@pytest.mark.slow
def test_twenty_faults_over_two_thousand_labels(schema, pg_cluster, tmp_path, request):
    """The judged sweep: 4 stations, 2 016 plan items, 20 faults (SIGKILLs, server restarts,
    a 30 s outage). GRASPAFF_SWEEP_SEED picks the moments."""
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the 20-fault sweep takes minutes: run it with -m slow")
    catalog = tuple(o.name for o in schema.catalog)
    seed = int(os.environ.get("GRASPAFF_SWEEP_SEED", "7"))
    res = sweep(pg_cluster, tmp_path, schema, objects=catalog, reps=12, kills=12,
                restarts=7, outages=1, outage_s=30.0, seed=seed, pause=0.02,
                gap=(0.5, 1.5), timeout=900)
    _check(res)
    assert sum(res.faults.values()) == 20 and res.journaled_acks > 0
    print(f"\nsweep seed {seed}: {res.labels} labels, {res.acked} acknowledged, "
          f"{res.journaled_acks} during outages, faults {dict(res.faults)}, {res.seconds:.0f} s")
    _same_table_and_csv(res.url, tmp_path, "dp,k2")
