"""Bad measured input never ends in a traceback: one line naming where (row, column or key)
and what is allowed, exit 2, nothing written — for the schema, the trial CSV, the store
import, the build and the query."""

import pytest

from graspaff.cli import main

from tests.measured.schemas import GIVEN, LEARNED

BAD_CELLS = ["abc", "nan", "NaN", "inf", "-inf", "1e999", "61.5cm", "61.5 kg", "-0.5",
             "200.01", "1,5", "", "  ", "mm", "0x10", "tall!", "∞", "61.5mmm"]


@pytest.mark.parametrize("cell", BAD_CELLS)
def test_bad_cell_in_import_and_build(cell, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(GIVEN)
    csv = tmp_path / "t.csv"
    csv.write_text(f'height,texture,grip,outcome\n50,smooth,pinch,held\n"{cell}",smooth,pinch,held\n')
    for argv in (["store", "import", str(csv), "--store", str(tmp_path / "s.sqlite"),
                  "--schema", str(tmp_path / "s.toml")],
                 ["build", "--data", str(csv), "--schema", str(tmp_path / "s.toml"),
                  "--table", str(tmp_path / "t.msgpack")]):
        rc = main(argv)
        err = capsys.readouterr().err
        if cell.strip() in ("1,5",):       # a quoted "1,5" is text, refused like any text
            pass
        assert rc == 2, (cell, err)
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert "line 3" in err and "height" in err and "allowed" in err
    assert not (tmp_path / "t.msgpack").exists()


@pytest.mark.parametrize("old,new", [
    ("cuts = [40.0, 80.0]", "cuts = [80.0, 40.0]"),
    ("cuts = [40.0, 80.0]", "cuts = [40.0, 40.0]"),
    ("cuts = [40.0, 80.0]", "cuts = [-10.0, 80.0]"),
    ("cuts = [40.0, 80.0]", 'cuts = "40,80"'),
    ("cuts = [40.0, 80.0]", "cuts = [40.0, inf]"),
    ("range = [0.0, 200.0]", "range = [0.0, nan]"),
    ("range = [0.0, 200.0]", "range = [0.0]"),
    ('unit = "mm"', "unit = 3"),
    ('unit = "mm"', 'unit = "m m,"'),
])
def test_bad_schema_is_one_line(old, new, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(GIVEN.replace(old, new, 1))
    rc = main(["simulate", "--schema", str(tmp_path / "s.toml"), "--print-truth"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "height" in err and "allowed" in err


@pytest.mark.parametrize("spec", ["abc,smooth", "61.5kg,smooth", "height=xyz", "nan,smooth",
                                  "inf,rough", "-1e400,smooth", "61.5", "61.5,smooth,extra"])
def test_bad_query_is_one_line_or_unknown(spec, given_table, capsys):
    rc = main(["query", "--table", str(given_table[0]), "--", spec])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    if rc != 0:
        assert rc == 2 and len(err.strip().splitlines()) == 1
        assert "allowed" in err or "expected 2 comma-separated values" in err
    else:                                        # NaN, ±inf: the documented answer, unknown
        assert "height: unknown" in out


def test_learned_build_of_state_only_trials_is_one_line(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(LEARNED)
    (tmp_path / "t.csv").write_text("height,texture,grip,outcome\nshort,smooth,pinch,held\n")
    rc = main(["build", "--data", str(tmp_path / "t.csv"), "--schema", str(tmp_path / "s.toml"),
               "--table", str(tmp_path / "t.msgpack")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1



@pytest.mark.parametrize("schema", [GIVEN, LEARNED], ids=["given", "learned"])
def test_build_of_a_store_with_a_narrowed_range_is_one_line(schema, tmp_path, capsys):
    """Trials stored under range [0, 200] mm, built with the schema narrowed to [0, 100]:
    one line naming the field that differs and both values (the names alone are equal)."""
    (tmp_path / "wide.toml").write_text(schema)
    (tmp_path / "narrow.toml").write_text(schema.replace("range = [0.0, 200.0]",
                                                         "range = [0.0, 100.0]"))
    rows = [(30, "smooth", "pinch", "held"), (60, "rough", "wrap", "dropped"),
            (90, "smooth", "wrap", "held"), (150.5, "rough", "pinch", "dropped")] * 5
    (tmp_path / "t.csv").write_text("object,height,texture,grip,outcome\n" + "".join(
        f"o{i % 4},{h},{t},{g},{o}\n" for i, (h, t, g, o) in enumerate(rows)))
    store = str(tmp_path / "s.sqlite")
    assert main(["store", "import", str(tmp_path / "t.csv"), "--store", store,
                 "--schema", str(tmp_path / "wide.toml")]) == 0
    capsys.readouterr()
    for argv in (["build", "--store", store, "--networks", "en"],
                 ["learn", "--data", store, "--method", "k2"]):
        rc = main(argv[:1] + ["--schema", str(tmp_path / "narrow.toml")] + argv[1:]
                  + (["--table", str(tmp_path / "t.msgpack")] if argv[0] == "build" else []))
        err = capsys.readouterr().err
        assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert "variables[0] (height).measured.range: [0.0, 200.0] stored, [0.0, 100.0] given" \
            in err, err
    assert not (tmp_path / "t.msgpack").exists()


def test_resolving_a_value_outside_the_range_names_trial_and_range():
    """A trial handed to the build with a value its schema's range does not hold (the API:
    the store and the CSV admit only values that bin) is one line, not a failed bin."""
    from dataclasses import replace

    from graspaff.compiler.measure import MeasuredError, resolve_measured
    from graspaff.simulate_measured import measured_truth, simulate_measured
    from tests.measured.schemas import given, learned

    for s in (given(), learned()):
        trials = simulate_measured(measured_truth(s, seed=4), seed=4, n_trials=120)
        bad = replace(trials[7], trial_id=77, values=(250.0, *trials[7].values[1:]))
        with pytest.raises(MeasuredError) as e:
            resolve_measured(trials[:7] + [bad] + trials[8:], s)
        msg = str(e.value)
        assert "\n" not in msg and "trial 77" in msg
        assert "height = 250 mm is outside the declared range [0, 200] mm" in msg
        resolve_measured(trials, s)                 # the same trials in range resolve
