"""Terminal output: rich progress bars and tables on a terminal, plain text everywhere else
(pipes, logs, a runtime-only install without rich)."""

from __future__ import annotations

import io
import sys

import pytest

from graspaff.cli import main
from graspaff.console import print_table, progress, use_rich


class Tty(io.StringIO):
    """A terminal as far as the program can tell."""

    def isatty(self) -> bool:
        return True


def test_plain_off_a_terminal_and_without_rich(monkeypatch):
    out = io.StringIO()
    print_table(["name", "n"], [["dvd", 3], ["cube", 12]], stream=out)
    assert out.getvalue() == "name   n\ndvd    3\ncube  12\n"
    with progress("x", stream=out) as bar:  # not a terminal: no progress at all
        bar("stage", 1, 2)
    assert out.getvalue().count("\n") == 3
    monkeypatch.setitem(sys.modules, "rich", None)  # the runtime-only install
    assert use_rich(Tty()) is False
    tty = Tty()
    print_table(["name", "n"], [["dvd", 3]], stream=tty)
    assert tty.getvalue() == "name  n\ndvd   3\n"


def test_rich_table_on_a_terminal():
    pytest.importorskip("rich")
    tty = Tty()
    print_table(["action", "p"], [["pinch", "0.5000"]], stream=tty)
    assert "┃" in tty.getvalue() or "│" in tty.getvalue()
    assert "pinch" in tty.getvalue()


def test_learn_shows_a_progress_bar_on_a_terminal_only(bundled_csv, monkeypatch, capsys):
    pytest.importorskip("pgmpy")
    pytest.importorskip("rich")
    argv = ["learn", "--data", str(bundled_csv), "--method", "dpmcmc", "--samples", "200",
            "--burn-in", "20", "--json"]
    tty = Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(argv) == 0
    assert "learn dpmcmc" in tty.getvalue() and "880/880" in tty.getvalue()
    tty2 = Tty()
    monkeypatch.setattr(sys, "stderr", tty2)
    assert main([*argv, "--quiet"]) == 0
    assert tty2.getvalue() == ""


def test_build_shows_its_stages_on_a_terminal(tmp_path, monkeypatch):
    pytest.importorskip("pgmpy")
    pytest.importorskip("rich")
    tty = Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    monkeypatch.setenv("COLUMNS", "250")  # room for the long temporary path
    assert main(["build", "--networks", "k2", "--default", "k2", "--table",
                 str(tmp_path / "t.msgpack")]) == 0
    text = tty.getvalue()
    # One bar over the data, the k2 structure, inference, encoding and writing: 5 steps.
    assert "build" in text and "5/5" in text and "wrote" in text
