"""No traceback from any command: bad paths, permissions, missing extras, races.

Every subcommand is run with an output it cannot write (a folder without write permission,
or a read-only file system when the tests run as root), a path under a regular file (a
folder that cannot exist), a folder where a file belongs and a missing input; each must
answer with one line on stderr and exit 2, leaving nothing behind. Missing extras are
simulated as in test_cli.py (``sys.modules[name] = None``). Six processes creating one
store at once must all succeed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspaff.cli import main

TRIALS = Path(__file__).resolve().parents[3] / "graspaff" / "data" / "trials.csv"


@pytest.fixture()
def places(tmp_path):
    """Bad places by kind: unwritable, under a file, a folder, missing."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    adir = tmp_path / "adir"
    adir.mkdir()
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        unwritable = locked / "out"
    else:  # root ignores permissions; sysfs refuses new files even to root
        unwritable = Path("/sys/graspaff-test-out")
        if unwritable.exists() or os.access("/sys", os.W_OK) and _can_create(unwritable):
            unwritable = None
    yield {"unwritable": unwritable, "under-a-file": afile / "sub" / "out",
           "a-folder": adir, "missing": tmp_path / "no" / "such"}, tmp_path
    if os.geteuid() != 0:
        (tmp_path / "locked").chmod(0o700)


def _can_create(path: Path) -> bool:
    try:
        path.write_text("")
    except OSError:
        return False
    path.unlink()
    return True


def _store(tmp_path: Path) -> Path:
    s = tmp_path / "good.sqlite"
    if not s.exists():
        assert main(["store", "import", str(TRIALS), "--store", str(s)]) == 0
    return s


# (argv with {p} for the bad path, which kinds apply). Outputs first, then inputs.
CASES = [
    ("simulate --out {p}", "unwritable under-a-file a-folder missing"),
    ("simulate --store {p}", "unwritable under-a-file a-folder"),
    ("simulate --out x.csv --schema {p}", "under-a-file a-folder missing"),
    ("store import {trials} --store {p}", "unwritable under-a-file a-folder"),
    ("store import {p} --store {good}", "under-a-file a-folder missing"),
    ("store export {p}.csv --store {good}", "unwritable under-a-file missing"),
    ("store export {p} --store {good}", "a-folder"),
    ("store export x.csv --store {p}", "under-a-file a-folder missing"),
    ("store info {p}.sqlite", "under-a-file missing"),
    ("store info {p}", "a-folder"),
    ("learn --data {trials} --method en --plot {p}.png", "unwritable under-a-file missing"),
    ("learn --data {trials} --method en --plot {p}", "a-folder"),
    ("learn --data {p}.csv --method en", "under-a-file missing"),
    ("report --out {p}", "unwritable under-a-file"),
    ("report --data {p}.sqlite --out rep", "under-a-file a-folder missing"),
    ("build --networks en --default en -q --table {p}.msgpack", "unwritable under-a-file missing"),
    ("build --networks en --default en -q --table {p}", "a-folder"),
    ("build --data {p}.sqlite --networks en --default en -q --table t.msgpack",
     "under-a-file a-folder missing"),
    ("query dvd --table {p}", "under-a-file a-folder missing"),
    ("query --info --table {p}", "a-folder"),
    ("serve --table {p} --duration 0", "under-a-file a-folder missing"),
    ("client --schema {p} --tcp 127.0.0.1:9 info", "under-a-file a-folder missing"),
    ("demo --workdir {p}", "unwritable under-a-file"),
    ("tui --store {p}.sqlite", "unwritable under-a-file missing"),
    ("tui --store {p}", "a-folder"),
]


def _expand(k: int, case: str, kinds: str):
    for kind in kinds.split():
        yield pytest.param(case, kind, id=f"{k:02d}-{case.split()[0]}-{kind}")


@pytest.mark.parametrize("case, kind", [p for k, (c, kinds) in enumerate(CASES)
                                        for p in _expand(k, c, kinds)])
def test_bad_path_is_one_line_exit_2(case, kind, places, capsys, monkeypatch):
    paths, tmp_path = places
    bad = paths[kind]
    if bad is None:
        pytest.skip("no unwritable place on this machine (root without a read-only sysfs)")
    if case.startswith("tui"):
        pytest.importorskip("textual")
    if case.split()[0] in ("learn", "report", "build"):
        pytest.importorskip("pgmpy")
    monkeypatch.chdir(tmp_path)
    good = _store(tmp_path) if "{good}" in case else None
    capsys.readouterr()
    before = sorted(p.name for p in tmp_path.rglob("*") if "locked" not in str(p))
    argv = case.format(p=bad, trials=TRIALS, good=good).split()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"graspaff {argv[0]}: "), err
    assert "Traceback" not in err
    after = sorted(p.name for p in tmp_path.rglob("*") if "locked" not in str(p))
    assert after == before  # nothing created: no folder, no temporary, no half-written file


def test_store_export_never_creates_a_folder(tmp_path, capsys):
    good = _store(tmp_path)
    assert main(["store", "export", str(tmp_path / "nonexistent" / "dir" / "x.csv"),
                 "--store", str(good)]) == 2
    assert not (tmp_path / "nonexistent").exists()
    assert "the folder does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("module, argv", [
    ("can", ["client", "--can-interface", "virtual", "--can-channel", "sweep", "info"]),
    ("can", ["serve", "--can-interface", "virtual", "--can-channel", "sweep", "--duration", "0"]),
    ("numpy", ["demo", "--rebuild"]),
    ("pgmpy", ["build", "-q"]),
    ("textual", ["tui"]),
])
def test_missing_extra_is_one_line_exit_2(module, argv, tmp_path):
    code = ("import sys; sys.modules[%r] = None\n"
            "from graspaff.cli import main\n"
            "sys.exit(main(%r))" % (module, argv))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path, stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr and "pip install 'graspaff[" in lines[-1]
    assert [x for x in lines if x.startswith("graspaff ")] == [lines[-1]]


def test_simulate_min_reps_above_max_reps_is_named(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "x.csv"), "--min-reps", "10",
                 "--max-reps", "2"]) == 2
    err = capsys.readouterr().err
    assert "--min-reps is larger than --max-reps" in err and "10 > 2" in err
    assert not (tmp_path / "x.csv").exists()


def test_six_processes_create_one_store_at_once(tmp_path):
    """The store's first writer fills its meta table; the others wait and read it (the old
    code lost this race: ``UNIQUE constraint failed: meta.key``)."""
    path = tmp_path / "shared.sqlite"
    start = time.time() + 2.0
    code = ("import sys, time; time.sleep(max(0, %r - time.time()))\n"
            "from graspaff.cli import main\n"
            "sys.exit(main(['store', 'import', %r, '--store', %r]))" % (start, str(TRIALS), str(path)))
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(6)]
    results = [(p.wait(timeout=120), p.stdout.read(), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    assert [rc for rc, _, _ in results] == [0] * 6, [err for _, _, err in results]
    outs = [out for _, out, _ in results]
    # Idempotent by trial id: one process imported the trials, the others found them there.
    assert sum("0 already present, 758 new" in o for o in outs) == 1
    assert sum("758 already present, 0 new" in o for o in outs) == 5
    from graspaff.store import TrialStore
    with TrialStore.open(path) as s:
        assert s.count()["trials"] == 758
