"""Bad input: each case stops with one clear message (file, line, column, value, allowed),
a non-zero exit, and leaves no file behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from graspaff.errors import SchemaError, TrialDataError
from graspaff.schema import load_schema
from graspaff.trials import read_trials_csv

HEADER = "trial,object,shape,height,rigidity,texture,color,grasp,probe,stability"
GOOD = "1,cube,3,1,2,1,1,2,1,stable"

CSV_CASES = {
    # name: (file bytes, words the message must contain)
    "unknown column": (f"{HEADER},weight\n{GOOD},3\n".encode(),
                       ["line 1", "column 'weight'", "unknown column", "allowed:", "stability"]),
    "missing column": ("trial,object,shape,height,rigidity,texture,color,grasp,stability\n"
                       "1,cube,3,1,2,1,1,2,stable\n".encode(),
                       ["line 1", "column 'probe'", "missing column"]),
    "code out of range": (f"{HEADER}\n{GOOD}\n2,cube,3,1,2,1,1,5,1,stable\n".encode(),
                          ["line 3", "column 'grasp'", "got '5'", "codes 1..4", "small-precision"]),
    "unknown state name": (f"{HEADER}\n1,cube,3,1,2,1,1,2,1,wobbly\n".encode(),
                           ["line 2", "column 'stability'", "got 'wobbly'", "stable", "lost"]),
    "empty file": (b"", ["empty"]),
    "duplicate trial id": (f"{HEADER}\n{GOOD}\n1,dvd,2,1,2,1,3,1,1,lost\n".encode(),
                           ["line 3", "column 'trial'", "duplicate trial id", "first on line 2"]),
    "wrong encoding": (f"{HEADER}\n1,w\xfcrfel,3,1,2,1,1,2,1,stable\n".encode("latin-1"),
                       ["not UTF-8", "line 2", "UTF-8"]),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv_message(case, schema, tmp_path):
    data, words = CSV_CASES[case]
    bad = tmp_path / "bad.csv"
    bad.write_bytes(data)
    with pytest.raises(TrialDataError) as err:
        read_trials_csv(bad, schema)
    msg = str(err.value)
    assert str(bad) in msg
    for w in words:
        assert w in msg, (w, msg)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graspaff", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv_cli_writes_nothing(case, tmp_path):
    data, words = CSV_CASES[case]
    (tmp_path / "bad.csv").write_bytes(data)
    before = sorted(p.name for p in tmp_path.iterdir())
    r = _cli("store", "import", "bad.csv", "--store", "trials.sqlite", cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1, r.stderr  # one clear line
    assert words[0] in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


ZERO_STATE = """
[schema]
name = "broken"
[[variable]]
name = "size"
role = "object"
states = ["small", "big"]
[[variable]]
name = "push"
role = "action"
states = []
[[variable]]
name = "moved"
role = "effect"
states = ["yes", "no"]
"""


def test_zero_state_variable(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text(ZERO_STATE)
    with pytest.raises(SchemaError) as err:
        load_schema(p)
    msg = str(err.value)
    assert str(p) in msg and "variable[1] (push).states" in msg and "at least one state" in msg


def test_zero_state_schema_cli_writes_nothing(tmp_path):
    (tmp_path / "broken.toml").write_text(ZERO_STATE)
    r = _cli("simulate", "--schema", "broken.toml", "--out", "x.csv", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "at least one state" in r.stderr
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("text, words", [
    ("[schema\nname='x'", ["invalid TOML", "line 1"]),
    (ZERO_STATE.replace('role = "action"', 'role = "actor"'), ["role", "'actor'", "object, action, effect"]),
    (ZERO_STATE.replace("states = []", 'states = ["a", "a"]'), ["duplicate state names"]),
    (ZERO_STATE.replace("states = []", 'states = ["1", "2"]'), ["bad state name", "'1'"]),
    (ZERO_STATE.replace('name = "moved"', 'name = "object"').replace("states = []", 'states = ["a","b"]'),
     ["reserved"]),
])
def test_other_schema_errors(text, words, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(SchemaError) as err:
        load_schema(p)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_schema_wrong_encoding_and_empty(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes("[schema]\nname = 'gr\xfc'\n".encode("latin-1"))
    with pytest.raises(SchemaError, match="not UTF-8"):
        load_schema(p)
    p.write_bytes(b"  \n")
    with pytest.raises(SchemaError, match="empty"):
        load_schema(p)


def test_catalog_code_out_of_range(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(ZERO_STATE.replace("states = []", 'states = ["a","b"]') + "\n[objects]\nbox = [3]\n")
    with pytest.raises(SchemaError) as err:
        load_schema(p)
    assert "objects.box.size" in str(err.value) and "codes 1..2" in str(err.value)
