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
