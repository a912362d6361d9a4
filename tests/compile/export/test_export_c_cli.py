"""``graspaff export-c`` on the command line: what it writes and prints, and every bad
input answered with one line and exit status 2, leaving the output folder as it was."""

from __future__ import annotations

import re

import pytest

from conftest import listing
from graspaff.cli import main
from graspaff.compiler.emit import c_toolchain as T
from graspaff.compiler.emit import export_c as E
from graspaff.runtime.table.lookup import default_table_path


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main(["export-c", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_writes_header_and_source_and_reports_flash(tmp_path, capsys):
    code, out, err = run(capsys, "--out", str(tmp_path / "fw"))
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "fw").iterdir()) == ["grasp.c", "grasp.h"]
    assert "5 network(s) (dp, dpmcmc, k2, en, bma; default dp)" in out
    digest = re.search(r"schema 'grasp' sha256 ([0-9a-f]{64})", out).group(1)
    assert f'GRASP_SCHEMA_SHA256_HEX "{digest}"' in (tmp_path / "fw" / "grasp.h").read_text()
    if T.arm() is None and T.host() is None:
        assert "flash not measured" in out
        return
    lines = out.splitlines()
    for name in ("dp", "dpmcmc", "k2", "en", "bma"):
        assert any(re.match(rf"  {name}\s+\d+ B  \(this network alone\)", ln) for ln in lines), out
    total = int(re.search(r"all 5\s+(\d+) B", out).group(1))
    if T.arm() is not None:
        assert "arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -Os" in out
        assert total <= 64 * 1024
    assert re.search(r"RAM: 0 B static; stack of grasp_handle_frame at most \d+ B", out)


def test_without_the_arm_compiler_the_host_measures_and_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(T, "arm", lambda: None)
    if T.host() is not None:
        code, out, _ = run(capsys, "--out", str(tmp_path), "--networks", "k2")
        assert code == 0 and "this machine, not the MCU" in out and "  k2 " in out
    monkeypatch.setattr(T, "host", lambda *a, **k: None)
    code, out, _ = run(capsys, "--out", str(tmp_path), "--networks", "k2")
    assert code == 0
    assert "flash not measured: no C compiler found (apt-get install gcc-arm-none-eabi); " \
           "the table's arrays alone take 160 B" in out


def test_prefix_networks_and_no_measure(tmp_path, capsys):
    code, out, err = run(capsys, "--table", str(default_table_path()), "--out", str(tmp_path),
                         "--prefix", "Hand2", "--networks", "k2, en", "--no-measure")
    assert code == 0, err
    assert "note: the table's default network 'dp' is not exported" in out
    assert "flash" not in out
    h = (tmp_path / "Hand2.h").read_text()
    assert "#define HAND2_N_NETWORKS 2u" in h and "int Hand2_handle_frame(" in h
    assert '"k2",\n    "en"' in (tmp_path / "Hand2.c").read_text()


@pytest.mark.parametrize("argv,words", [
    (["--table", "{tmp}/nope.msgpack"], ["--table", "no such table file"]),
    (["--table", "{tmp}"], ["--table", "not a file"]),
    (["--table", "{tmp}/garbage.msgpack"], ["--table", "garbage.msgpack"]),
    (["--prefix", "9lives"], ["--prefix", "not a C identifier", "'9lives'"]),
    (["--prefix", "a-b"], ["--prefix", "not a C identifier"]),
    (["--prefix", "int"], ["--prefix", "C keyword"]),
    (["--prefix", "x" * 30], ["--prefix", "longer than 24"]),
    (["--networks", "dp,nope"], ["--networks", "no such network", "'nope'", "dp, dpmcmc, k2, en, bma"]),
    (["--networks", "dp,dp"], ["--networks", "listed twice"]),
    (["--networks", ","], ["--networks", "no network given"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, words):
    (tmp_path / "garbage.msgpack").write_bytes(b"\x93not a table")
    out_dir = tmp_path / "out"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, out, err = run(capsys, "--out", str(out_dir), *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, err
    assert not out_dir.exists()                       # nothing was written


def test_out_must_be_a_writable_folder(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    code, _, err = run(capsys, "--out", str(f), "--no-measure")
    assert code == 2 and "--out" in err and "not a folder" in err and len(err.splitlines()) == 1
    code, _, err = run(capsys, "--out", str(f / "sub"), "--no-measure")
    assert code == 2 and "cannot create the folder" in err and len(err.splitlines()) == 1
    assert f.read_text() == "x"


def test_a_failed_write_leaves_the_previous_export(tmp_path, capsys, monkeypatch):
    assert run(capsys, "--out", str(tmp_path), "--no-measure")[0] == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def refuse(path, text):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(E, "atomic_write_text", refuse)
    code, _, err = run(capsys, "--out", str(tmp_path), "--networks", "k2", "--no-measure")
    assert code == 2 and "cannot write: Permission denied" in err and len(err.splitlines()) == 1
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert listing(tmp_path) == ["grasp.c", "grasp.h"]


def test_a_schema_the_protocol_cannot_carry_is_refused(tmp_path):
    """More than 10 object + action variables do not fit a frame: refused, named."""
    import numpy as np

    from graspaff.compiler.emit.tables import NetworkArrays, table_bytes
    from graspaff.runtime.table import format as fmt
    from helpers import schema_from
    variables = [(f"f{k}", "object", ["a", "b"]) for k in range(10)] + [
        ("act", "action", ["x", "y"]), ("out", "effect", ["ok", "bad"])]
    schema = schema_from("wide", variables, goal="out", state="ok")
    ext_o, ext_a = (3,) * 10, (3,)
    rng = np.random.default_rng(0)
    arrays = NetworkArrays(name="n", method="en", stability=rng.dirichlet(np.ones(2), size=ext_o + ext_a),
                           support=np.ones(ext_o + ext_a, dtype=int),
                           pda=rng.dirichlet(np.ones(2), size=ext_o), pea=rng.dirichlet(np.ones(2), size=ext_o))
    data = table_bytes(schema, [arrays], default=0, provenance={
        "built_at": 0, "trials_sha256": "0" * 64, "n_trials": 0, "compiler_version": "t",
        "params": {}, "seed": 0})
    with pytest.raises(E.ExportError, match="does not fit the CAN protocol.*at most 10"):
        E.generate(fmt.decode_table(data))


def test_listed_in_help(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "export-c" in capsys.readouterr().out
