"""Measured features, layer 1: the schema keys, the trial CSV's numbers, the store's raw
values (migration 4, SQLite and PostgreSQL) and `store export` writing value and code."""

import math
import sqlite3

import pytest

from graspaff.errors import SchemaError, StoreError, TrialDataError
from graspaff.runtime.table.bins import bin_value, check_cuts, parse_measurement
from graspaff.schema import Schema, default_schema, parse_schema
from graspaff.store import STORE_VERSION, TrialStore
from graspaff.trials import parse_trials_csv, read_trials_csv

from tests.measured.schemas import GIVEN, given, learned

CSV = ("trial,height,texture,grip,outcome\n1,61.5,smooth,pinch,held\n2,40mm,2,wrap,dropped\n"
       "3,tall,1,1,1\n4,39.999,rough,pinch,held\n5,200 mm,rough,wrap,held\n")


def test_binning_rule_on_and_around_cuts():
    cuts, lo, hi = (40.0, 80.0), 0.0, 200.0
    assert [bin_value(x, cuts, lo, hi) for x in (0.0, 39.999, 40.0, 79.99, 80.0, 200.0)] == \
        [0, 0, 1, 1, 2, 2]
    for bad in (math.nan, math.inf, -math.inf, -0.001, 200.0001):
        assert bin_value(bad, cuts, lo, hi) is None
    assert bin_value(math.nextafter(40.0, 0), cuts, lo, hi) == 0
    assert check_cuts([80.0, 40.0], lo, hi, 3) and check_cuts([0.0, 40.0], lo, hi, 3)
    assert check_cuts([40.0, math.nan], lo, hi, 3) and check_cuts([40.0, 200.0], lo, hi, 3)
    assert check_cuts([40.0, 80.0], lo, hi, 3) is None
    assert parse_measurement("61.5 mm", "mm") == 61.5 and parse_measurement("61.5cm", "mm") is None
    assert parse_measurement("tall", "mm") is None


def test_schema_keys_roundtrip_and_digest_of_unmeasured_schemas_unchanged():
    s = given()
    m = s.variables[0].measure
    assert (m.unit, m.lo, m.hi, m.cuts) == ("mm", 0.0, 200.0, (40.0, 80.0))
    assert s.variables[0].states[0].label == "short (< 40 mm)"
    assert Schema.from_dict(s.to_dict()) == s
    l = learned().variables[0].measure
    assert (l.learn, l.max_states, l.cuts) == ("held-out", 3, None)
    assert s.measured_vars == (0,) and default_schema().measured_vars == ()
    # the grasp schema's dict has no measured key: its digest (and tables) are as before
    assert all("measured" not in v for v in default_schema().to_dict()["variables"])
    assert default_schema().sha256() == \
        "407a76889c5554989c3b7fd96e9481ffaedc54eb314e78be993df2965bd893e5"


@pytest.mark.parametrize("old,new,says", [
    ("cuts = [40.0, 80.0]", "cuts = [80.0, 40.0]", "strictly increase"),
    ("cuts = [40.0, 80.0]", "cuts = [40.0]", "1 cut points for 3 states"),
    ("cuts = [40.0, 80.0]", "cuts = [40.0, 250.0]", "not below the range"),
    ("cuts = [40.0, 80.0]", 'cuts = ["a", 3]', "list of numbers"),
    ("cuts = [40.0, 80.0]", "cuts = [40.0, nan]", "finite"),
    ("cuts = [40.0, 80.0]", 'learn = { method = "magic" }', "unknown method"),
    ("cuts = [40.0, 80.0]", "learn = { max_states = 9 }", "maximum number of states"),
    ("cuts = [40.0, 80.0]", "", "either cuts"),
    ("range = [0.0, 200.0]", "range = [200.0, 0.0]", "lo < hi"),
    ('unit = "mm"', 'unit = ""', "bad unit"),
    ('unit = "mm"', "", "needs 'unit'"),
])
def test_bad_measured_keys_one_line(old, new, says):
    with pytest.raises(SchemaError) as e:
        parse_schema(GIVEN.replace(old, new, 1))
    assert says in str(e.value) and "\n" not in str(e.value) and "height" in str(e.value)


def test_only_object_features_are_measured():
    bad = GIVEN.replace('states = ["pinch", "wrap"]', 'states = ["pinch", "wrap"]\nunit = "mm"')
    with pytest.raises(SchemaError, match="only an object feature"):
        parse_schema(bad)


def test_csv_numbers_bin_and_keep_the_value():
    t = parse_trials_csv(CSV, given())
    assert [x.codes[0] for x in t] == [1, 1, 2, 0, 2]
    assert [x.values[0] if x.values else None for x in t] == [61.5, 40.0, None, 39.999, 200.0]


@pytest.mark.parametrize("cell,says", [
    ("abc", "not a number"), ("nan", "not a finite"), ("inf", "not a finite"),
    ("-1", "outside the declared range"), ("200.5", "outside"), ("61.5cm", "unit 'cm'"),
    ("", "empty value"),
])
def test_bad_measurement_names_row_and_column(cell, says):
    text = f"height,texture,grip,outcome\n50,smooth,pinch,held\n{cell},smooth,pinch,held\n"
    with pytest.raises(TrialDataError) as e:
        parse_trials_csv(text, given(), source="t.csv")
    msg = str(e.value)
    assert says in msg and "line 3" in msg and "'height'" in msg and "allowed" in msg


def test_cli_import_bad_measurement_is_one_line(tmp_path, capsys):
    from graspaff.cli import main
    (tmp_path / "s.toml").write_text(GIVEN)
    (tmp_path / "t.csv").write_text("height,texture,grip,outcome\n50,smooth,pinch,held\nx,smooth,pinch,held\n")
    rc = main(["store", "import", str(tmp_path / "t.csv"), "--store", str(tmp_path / "s.sqlite"),
               "--schema", str(tmp_path / "s.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "line 3" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s.sqlite").exists() or TrialStore.open(tmp_path / "s.sqlite").count()["trials"] == 0


def test_store_keeps_value_beside_code_and_exports_both(store_where, tmp_path):
    s = given()
    trials = parse_trials_csv(CSV, s)
    with TrialStore(store_where, s) as store:
        assert store.import_trials(trials).new == 5
        assert store.import_trials(trials).present == 5          # idempotent with values
        back = store.effective_trials()
        assert [(x.codes, x.values) for x in back] == [(x.codes, x.values) for x in trials]
        # a value that disagrees with its code is refused, nothing written
        with pytest.raises(StoreError, match="bins to"):
            store.add_trial((0, 0, 0, 0), values=(61.5, None, None, None))
        out = tmp_path / "out.csv"
        store.export_csv(out)
    text = out.read_text()
    assert text.splitlines()[0].endswith("height_code")
    assert ",61.5," in text and text.splitlines()[1].endswith(",2")
    again = read_trials_csv(out, s)
    assert [(x.codes, x.values) for x in again] == [(x.codes, x.values) for x in trials]


def test_learned_variable_codes_provisionally_and_keeps_values():
    t = parse_trials_csv(CSV, learned())
    # equal-width thirds of [0, 200] until a build learns the cuts
    assert [x.codes[0] for x in t] == [0, 0, 2, 0, 2]
    assert t[0].values[0] == 61.5


def test_version_3_store_migrates_to_4(tmp_path):
    s = given()
    path = tmp_path / "v3.sqlite"
    with TrialStore(path, s) as store:
        store.add_trial((1, 0, 0, 0))
    db = sqlite3.connect(path)
    db.executescript("ALTER TABLE trials DROP COLUMN measured; "
                     "UPDATE meta SET value = '3' WHERE key = 'store_version';")
    db.close()
    with TrialStore.open(path) as store:
        assert store.effective_trials()[0].values == ()
        store.add_trial((1, 0, 0, 0), values=(50.0, None, None, None))
        assert store.effective_trials()[1].values[0] == 50.0
    db = sqlite3.connect(path)
    assert db.execute("SELECT value FROM meta WHERE key='store_version'").fetchone()[0] == \
        str(STORE_VERSION) == "4"
