"""Each message a new lab met on its first day says what is wrong and what to do (issue 36):
a store in a missing or read-only folder, an unknown variable in forbidden_edges, a
misspelt state in a CSV or a catalog ("did you mean"), ``recorded_at=yesterday``,
``graspaff`` alone, a CAN client on python-can's one-process virtual bus, and DP+MCMC's
worst edge by name."""

from __future__ import annotations

import numpy as np
import pytest

from graspaff.cli import main
from graspaff.errors import GraspaffError

from helpers import schema_toml

KITCHEN_VARS = [("tool", "action", ["tongs", "spatula"]), ("pan", "object", ["small", "big"]),
                ("result", "effect", ["stable", "slips", "drops"])]


def _kitchen(tmp_path, **extra) -> str:
    text = schema_toml("kitchen", KITCHEN_VARS, goal="result", state="stable",
                       objects=extra.pop("objects", {"omelette": ["small"]}))
    if "forbid" in extra:
        text += f"[structure]\nforbidden_edges = {extra['forbid']}\n"
    p = tmp_path / "kitchen.toml"
    p.write_text(text)
    return str(p)


def _err(capsys, argv) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return rc, err


def test_graspaff_alone_is_a_short_usage_with_where_to_go(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) <= 3 and "graspaff --help" in err and "graspaff demo" in err


def test_a_store_in_a_missing_folder_says_to_create_it(tmp_path, capsys):
    csv = tmp_path / "t.csv"
    csv.write_text("object,tool,pan,result\nomelette,tongs,small,stable\n")
    rc, err = _err(capsys, ["store", "import", str(csv), "--schema", _kitchen(tmp_path),
                            "--store", str(tmp_path / "no" / "such" / "s.sqlite")])
    assert rc == 2 and "does not exist: create it (mkdir -p" in err


def test_a_store_in_a_read_only_folder_says_so(tmp_path, monkeypatch):
    # as root every folder is writable: the check is asked of os.access, so ask it to refuse
    import os
    import sqlite3
    from graspaff.store import core
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    text = core._why_unusable(tmp_path / "s.sqlite", sqlite3.OperationalError("unable to open"))
    assert "is not writable" in text and "folder you can write" in text
    (tmp_path / "s.sqlite").write_bytes(b"")
    assert "no permission to read it" in core._why_unusable(tmp_path / "s.sqlite",
                                                            sqlite3.OperationalError("x"))


def test_an_unknown_variable_in_forbidden_edges_is_named_with_a_guess(tmp_path):
    from graspaff.schema import load_schema
    with pytest.raises(GraspaffError) as exc:
        load_schema(_kitchen(tmp_path, forbid='[["tol", "result"]]'))
    text = str(exc.value)
    assert "forbidden_edges[0]" in text and "unknown variable" in text
    assert "did you mean 'tool'?" in text and "tool, pan, result" in text


def test_a_misspelt_state_in_a_catalog_gets_did_you_mean(tmp_path):
    from graspaff.schema import load_schema
    with pytest.raises(GraspaffError, match=r"not a state of pan; did you mean 'small'\?"):
        load_schema(_kitchen(tmp_path, objects={"omelette": ["smal"]}))


def test_a_misspelt_state_in_a_csv_gets_did_you_mean(tmp_path, capsys):
    csv = tmp_path / "t.csv"
    csv.write_text("object,tool,pan,result\nomelette,tongs,small,stable\nomelette,tongs,small,slisp\n")
    rc, err = _err(capsys, ["store", "import", str(csv), "--schema", _kitchen(tmp_path),
                            "--store", str(tmp_path / "s.sqlite")])
    assert rc == 2 and "line 3" in err and "did you mean 'slips'?" in err


@pytest.mark.parametrize("when, ok", [("yesterday", False), ("2026-13-01", False),
                                      ("2026-01-02T10:00:00Z", True), ("2026-01-02", True),
                                      ("2026-01-02T10:00:00+02:00", True)])
def test_recorded_at_must_be_iso_8601(tmp_path, capsys, when, ok):
    csv = tmp_path / "t.csv"
    csv.write_text(f"object,tool,pan,result,recorded_at\nomelette,tongs,small,stable,{when}\n")
    argv = ["store", "import", str(csv), "--schema", _kitchen(tmp_path),
            "--store", str(tmp_path / "s.sqlite")]
    if ok:
        assert main(argv) == 0
        capsys.readouterr()
        return
    rc, err = _err(capsys, argv)
    assert rc == 2 and "recorded_at" in err and "ISO-8601" in err and "2026-01-02T10:00:00Z" in err


def test_a_can_client_on_the_virtual_bus_hears_that_it_is_one_process(capsys):
    pytest.importorskip("can")
    rc, err = _err(capsys, ["client", "--can-interface", "virtual", "--can-channel",
                            "nobody-serves-this", "--timeout", "0.2", "info"])
    assert rc == 2 and "reaches only the process that opened it" in err and "--tcp" in err


def test_dpmcmc_json_names_its_worst_edge():
    from graspaff.compiler.learn.structure import StructureResult
    names = ("pan", "tool", "result")
    r = StructureResult("dpmcmc", names, np.zeros((3, 3)), ((), (), (0, 1)),
                        {"worst_edge": [1, 2]}, None)
    assert r.to_json()["settings"]["worst_edge"] == ["tool", "result"]
    assert r.settings["worst_edge"] == [1, 2]      # the table's record keeps the indices
