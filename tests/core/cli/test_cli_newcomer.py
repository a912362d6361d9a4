"""What a newcomer hits in the second hour (issue 24): which table demo uses, a single
``--networks`` choice, global ``-q``/``-v``, one-line "did you mean" usage errors, a
subcommand whose module fails to import, and the small presentation fixes."""

from __future__ import annotations

import logging
import sys

import pytest

from graspaff.cli import main
from graspaff.runtime.table.location import (ENV_VAR, RULE, table_for_demo, table_for_reading,
                                             user_table_path)
from graspaff.runtime.table.lookup import default_table_path


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# --- which table -----------------------------------------------------------------------------

def test_demo_never_reads_the_users_table_or_the_environment(tmp_path, monkeypatch, capsys):
    """A user's own build (here: a file that is not a table at all) and GRASPAFF_TABLE do
    not change what the demo does: it starts from the shipped table and says where it works."""
    user = user_table_path()
    user.parent.mkdir(parents=True, exist_ok=True)
    user.write_bytes(b"not a table")
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "missing.msgpack"))
    assert table_for_demo() .path == default_table_path() and table_for_demo().source == "shipped"
    assert table_for_reading().source == ENV_VAR       # the other commands keep the rule
    assert main(["demo", "--workdir", str(tmp_path / "work"), "--objects", "dvd"]) == 0
    out = capsys.readouterr().out
    assert f"demo: work folder {tmp_path / 'work'}; nothing is written elsewhere" in out
    assert f"table: {default_table_path()} (from shipped)" in out
    assert "reusing" in out and "building" not in out
    assert user.read_bytes() == b"not a table"
    assert sorted(p.name for p in (tmp_path / "work").iterdir())[0].startswith("demo-trials.sqlite")


def test_demo_explains_its_ties(tmp_path, capsys):
    assert main(["demo", "--workdir", str(tmp_path), "--objects", "pump"]) == 0
    out = capsys.readouterr().out
    assert ("'(tied with another action)' below: network dp's P(stability) does not depend "
            "on probe, so actions that differ only in probe score exactly the same") in out


def test_reading_commands_state_the_rule_in_their_help():
    from graspaff.cli import _parser
    parser, _ = _parser()
    subs = parser.subparsers
    for name in ("query", "serve", "export-c"):
        text = " ".join(subs[name].format_help().split())
        assert " ".join(RULE.split()) in text, name
    assert "never reads $GRASPAFF_TABLE" in " ".join(subs["demo"].format_help().split())


def test_a_single_network_is_its_own_default(tmp_path, capsys):
    out = tmp_path / "k2.msgpack"
    assert main(["-q", "build", "--networks", "k2", "--no-intervals", "--table", str(out)]) == 0
    from graspaff.runtime.table.lookup import load_table
    t = load_table(out)
    assert t.networks == ("k2",) and t.default_network == 0
    capsys.readouterr()
    assert main(["build", "--networks", "k2,en", "--default", "3", "--dry-run"]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "--default 3: allowed 1..2 (the networks k2, en) or a network name" in err
    assert main(["build", "--networks", "k2", "--default", "dp", "--dry-run"]) == 2
    assert "leave it out (the first network is the default)" in capsys.readouterr().err


# --- global -q / -v --------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [["-q", "query", "dvd"], ["query", "-q", "dvd"],
                                  ["query", "dvd", "-q"]])
def test_quiet_goes_before_or_after_the_command(argv, capsys):
    assert main(argv) == 0
    assert "dvd — network dp" in capsys.readouterr().out
    assert logging.getLogger().level == logging.ERROR


def test_verbose_shows_more(capsys, caplog):
    with caplog.at_level(logging.DEBUG):
        assert main(["-vv", "query", "dvd", "--action", "1,1"]) == 0
    said = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("graspaff 0.1.0 query (python ") for m in said), said
    assert any(m.startswith(f"loaded {default_table_path()}: ") and " B in " in m for m in said), said


def test_learn_accepts_the_global_quiet(tmp_path, capsys):
    assert main(["-q", "learn", "--method", "k2", "--data", "nosuch.csv"]) == 2
    assert "nosuch.csv" in _one_line(capsys.readouterr().err)


# --- one-line usage errors with "did you mean" ----------------------------------------------

@pytest.mark.parametrize("argv,want", [
    (["biuld"], "graspaff: command: 'biuld' is not one of demo, "),
    (["querry", "dvd"], "did you mean 'query'?"),
    (["build", "--netwrok", "k2"], "graspaff build: --netwrok: no such option; did you mean '--networks'?"),
    (["learn", "--method", "nosuch", "--data", "x.csv"], "graspaff learn: --method: 'nosuch' is not one of dp, dpmcmc, k2, en"),
    (["learn", "--method", "k22", "--data", "x.csv"], "did you mean 'k2'?"),
    (["store", "improt", "x.csv"], "did you mean 'import'?"),
    (["query", "dvd", "--netwrok", "2"], "did you mean '--network'?"),
    (["query", "dvd", "surplus"], "graspaff query: unexpected argument 'surplus'"),
    (["client", "--tcp", "127.0.0.1:1", "stabilty"], "did you mean 'stability'?"),
    (["build", "--seed"], "graspaff build: argument --seed: expected one argument"),
])
def test_every_usage_mistake_is_one_line(argv, want, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = _one_line(capsys.readouterr().err)
    assert want in err and "usage:" not in err
    assert err.endswith("--help')")


def test_a_subcommand_that_fails_to_import_is_named(monkeypatch, capsys):
    """Never "unrecognized arguments": the command exists, its module did not import."""
    import importlib
    real = importlib.import_module

    def broken(name, *a, **kw):
        if name == "graspaff.runtime.commands.cmd_query":
            raise ModuleNotFoundError("No module named 'graspaff.runtime'", name="graspaff.runtime")
        return real(name, *a, **kw)
    monkeypatch.setattr(importlib, "import_module", broken)
    assert main(["query", "dvd", "--action", "1,1"]) == 2
    err = _one_line(capsys.readouterr().err)
    assert err.startswith("graspaff query: cannot import graspaff.runtime.commands.cmd_query")
    assert "unrecognized" not in err


def test_the_checkout_shadowing_an_install_is_explained(tmp_path, monkeypatch):
    import graspaff
    from graspaff import cli
    fake = tmp_path / "graspaff"
    (tmp_path / "runtime").mkdir()
    fake.mkdir()
    (tmp_path / "pyproject.toml").write_text("")
    monkeypatch.setattr(graspaff, "__file__", str(fake / "__init__.py"))
    text = cli.import_problem("graspaff.runtime.commands.cmd_query", ImportError("boom"))
    assert "shadows the installed package" in text and "pip install -e ." in text


# --- small presentation fixes ----------------------------------------------------------------

def test_query_with_one_action_shows_its_pda_and_pea(capsys):
    from graspaff.runtime.table.lookup import load_table
    t = load_table(default_table_path())
    assert main(["query", "dvd", "--action", "1,1", "--json"]) == 0
    import json
    row = json.loads(capsys.readouterr().out)["rows"][0]
    assert row["pda"] == t.pda("dvd")[0] and row["pea"] == t.pea_probs("dvd")[0]
    assert main(["query", "dvd", "--action", "1,?", "--json"]) == 0   # not one action: none
    row = json.loads(capsys.readouterr().out)["rows"][0]
    assert row["pda"] is None and row["pea"] is None


def test_store_info_does_not_count_unnamed_as_an_object(tmp_path, capsys):
    csv = tmp_path / "t.csv"
    csv.write_text("object,shape,height,rigidity,texture,color,grasp,probe,stability\n"
                   "dvd,3,1,1,1,1,1,1,1\n,3,1,1,1,1,1,1,2\n,2,1,1,1,1,1,1,2\n")
    assert main(["store", "info", str(csv)]) == 0
    out = capsys.readouterr().out
    assert "objects: 1 (and 2 trials without an object name); actions: 8" in out


def test_serve_lists_only_its_transports(capsys):
    assert main(["serve", "--tcp", "127.0.0.1:0", "--duration", "0.1", "--reload-interval", "0"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("listening:"))
    assert line.startswith("listening: tcp 127.0.0.1:") and "udp" not in line and "None" not in out


# --- dbc, docs, licence ----------------------------------------------------------------------

def test_dbc_command_prints_the_shipped_dbc(tmp_path, capsys):
    from graspaff.runtime.protocol.dbc import render_dbc, shipped_dbc_path
    assert main(["dbc"]) == 0
    out = capsys.readouterr().out
    assert out == render_dbc() == shipped_dbc_path().read_text()
    assert main(["dbc", "--base-id", "0x700", "-o", str(tmp_path / "a.dbc")]) == 0
    assert (tmp_path / "a.dbc").read_text() == render_dbc(None, 0x700)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:      # refused by the option's type (argtypes)
        main(["dbc", "--base-id", "0x7F0"])
    assert exc.value.code == 2
    assert "--base-id" in _one_line(capsys.readouterr().err)


def test_docs_command_finds_every_page(capsys):
    from pathlib import Path
    root = Path(__file__).resolve().parents[3]
    assert main(["docs"]) == 0
    out = capsys.readouterr().out
    for page in sorted((root / "docs").glob("*.md")):
        assert str(page) in out, page
    assert main(["docs", "cli"]) == 0
    assert capsys.readouterr().out == (root / "docs" / "cli.md").read_text()
    assert main(["docs", "tutorail"]) == 2
    assert "did you mean 'tutorial'?" in _one_line(capsys.readouterr().err)


def test_the_wheel_ships_docs_and_the_licence():
    import tomllib
    from pathlib import Path
    root = Path(__file__).resolve().parents[3]
    cfg = tomllib.loads((root / "pyproject.toml").read_text())
    st = cfg["tool"]["setuptools"]
    assert st["package-dir"]["graspaff.docs"] == "docs" and "graspaff.docs" in st["packages"]
    assert st["package-data"]["graspaff.docs"] == ["*.md"]
    text = (root / "LICENSE").read_text()
    assert cfg["project"]["license"] == {"text": "MIT"} and text.startswith("MIT License")
    assert "graspaff developers" in text


def _options(name, sp):
    import argparse
    for a in sp._actions:
        if isinstance(a, argparse._SubParsersAction):
            for n, s in a.choices.items():
                yield from _options(f"{name} {n}", s)
        elif a.option_strings and a.nargs != 0 and a.help != argparse.SUPPRESS and not isinstance(
                a, (argparse._HelpAction, argparse._VersionAction, argparse._StoreTrueAction,
                    argparse._StoreFalseAction, argparse._CountAction)):
            yield name, a


def test_every_value_taking_option_shows_its_default():
    from graspaff.cli import _parser
    parser, _ = _parser()
    missing = []
    for cmd, sp in parser.subparsers.items():
        for where, a in _options(cmd, sp):
            h = (a.help or "") % {"default": a.default} if "%(default)" in (a.help or "") else (a.help or "")
            if not a.required and "default" not in h.lower():
                missing.append(f"{where} {'/'.join(a.option_strings)}")
    assert missing == []
