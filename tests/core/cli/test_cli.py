"""The command line: one console script, subcommands, extras named when missing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from graspaff.cli import COMMANDS


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_help_lists_every_command():
    r = subprocess.run([sys.executable, "-m", "graspaff", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0
    for name in COMMANDS:
        assert name in r.stdout


@pytest.mark.parametrize("command, extra, module", [
    ("tui", "tui", "textual"), ("learn", "compiler", "pgmpy"), ("report", "compiler", "numpy"),
    ("build", "compiler", "scipy")])
def test_missing_extra_is_named(command, extra, module):
    # sys.modules[name] = None makes the module unimportable, as if it were not installed.
    code = ("import sys; sys.modules[%r] = None\n"
            "from graspaff.cli import main\n"
            "sys.exit(main([%r, '--help']))" % (module, command))
    r = _run(code)
    assert r.returncode == 0  # --help itself needs no extra
    args = {"tui": [], "learn": ["--data", "x.csv", "--method", "dp"],
            "report": ["--data", "x.csv", "--out", "rep"], "build": []}[command]
    code = ("import sys; sys.modules[%r] = None\n"
            "from graspaff.cli import main\n"
            "sys.exit(main(%r))" % (module, [command, *args]))
    r = _run(code)
    assert r.returncode == 2, r.stderr
    assert f"pip install 'graspaff[{extra}]'" in r.stderr and module in r.stderr
    assert "Traceback" not in r.stderr


def test_no_command_prints_a_short_usage():
    r = subprocess.run([sys.executable, "-m", "graspaff"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "usage: graspaff" in r.stderr and "graspaff --help" in r.stderr
    assert len(r.stderr.splitlines()) <= 3 and r.stdout == ""
