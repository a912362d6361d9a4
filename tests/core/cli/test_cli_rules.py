"""The rules every command shares: which table, which schema, networks by name or 1-based
index, one rendering of "built at", help on every option with an example, close names."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from graspaff.cli import COMMANDS, EXAMPLES, _parser, main
from graspaff.runtime.commands.humane import built_at_text, did_you_mean, network_from_arg
from graspaff.runtime.table.location import ENV_VAR, table_for_reading, table_for_writing, user_table_path
from graspaff.runtime.table.lookup import default_table_path

# A small schema that is not the grasp one: 1 feature, 3 actions, 2 outcomes.
MINI_TOML = """
[schema]
name = "mini"

[[variable]]
name = "size"
role = "object"
states = ["small", "large"]

[[variable]]
name = "grip"
role = "action"
states = ["pinch", "wrap", "hook"]

[[variable]]
name = "result"
role = "effect"
states = ["ok", "fail"]
"""


# --- the table location rule ----------------------------------------------------------------

def test_table_rule_order(tmp_path, monkeypatch):
    user = user_table_path()
    assert user == Path(os.environ["XDG_DATA_HOME"]) / "graspaff" / "table.msgpack"
    assert table_for_reading().source == "shipped"
    assert table_for_reading().path == Path(default_table_path())
    w = table_for_writing()
    assert (w.path, w.source) == (user, "user data dir") and user.parent.is_dir()
    user.write_bytes(b"x")
    assert (table_for_reading().path, table_for_reading().source) == (user, "user data dir")
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "env.msgpack"))
    for f in (table_for_reading, table_for_writing):
        assert (f().path, f().source) == (tmp_path / "env.msgpack", ENV_VAR)
        assert f(tmp_path / "x.msgpack").source == "--table"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")  # XDG: relative paths are invalid
    assert user_table_path() == Path.home() / ".local" / "share" / "graspaff" / "table.msgpack"


def _cli(*argv, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "graspaff", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_build_then_query_from_another_directory(tmp_path):
    """The regression of the issue: build wrote ./tables/grasp.msgpack, query read the
    package's table. Now both follow the rule, from anywhere."""
    pytest.importorskip("pgmpy")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "mini.toml").write_text(MINI_TOML)
    trials = tmp_path / "mini.csv"
    rows = ["object,size,grip,result"] + [f"o{s},{s},{g},{1 + (s + g + k) % 2}"
                                          for s in (1, 2) for g in (1, 2, 3) for k in range(4)]
    trials.write_text("\n".join(rows) + "\n")
    r = _cli("store", "import", str(trials), "--store", "m.sqlite", "--schema", "../mini.toml",
             cwd=tmp_path / "a")
    assert r.returncode == 0, r.stderr
    r = _cli("build", "--data", "m.sqlite", "--networks", "en", "--default", "en", "-q",
             cwd=tmp_path / "a")
    assert r.returncode == 0, r.stderr
    assert "(from user data dir)" in r.stdout and not (tmp_path / "a" / "tables").exists()
    r = _cli("query", "size=large", "--json", cwd=tmp_path / "b")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["table"] == str(user_table_path()) and doc["table_rule"] == "user data dir"
    assert [row["action"] for row in doc["rows"]] == ["pinch", "wrap", "hook"]
    r = _cli("query", "--info", "--json", cwd=tmp_path / "b")
    assert json.loads(r.stdout)["schema"] == "mini"
    # GRASPAFF_TABLE beats the user's table; --table beats both.
    env = dict(os.environ, **{ENV_VAR: str(default_table_path())})
    r = _cli("query", "--info", "--json", cwd=tmp_path / "b", env=env)
    assert json.loads(r.stdout)["schema"] == "grasp"
    r = _cli("query", "--info", "--json", "--table", str(user_table_path()), cwd=tmp_path, env=env)
    assert json.loads(r.stdout)["schema"] == "mini"


def test_learn_and_report_use_the_stores_schema(tmp_path, capsys):
    """No --schema with a .sqlite store: the store's schema, not the grasp default (the
    issue's "the store's schema 'mini' is not the schema given ('grasp')")."""
    pytest.importorskip("pgmpy")
    (tmp_path / "mini.toml").write_text(MINI_TOML)
    rows = ["object,size,grip,result"] + [f"o{s}{k % 2},{s},{g},{1 + (s * g + k) % 2}"
                                          for s in (1, 2) for g in (1, 2, 3) for k in range(4)]
    (tmp_path / "t.csv").write_text("\n".join(rows) + "\n")
    store = str(tmp_path / "m.sqlite")
    assert main(["store", "import", str(tmp_path / "t.csv"), "--store", store,
                 "--schema", str(tmp_path / "mini.toml")]) == 0
    assert main(["learn", "--data", store, "--method", "k2"]) == 0
    assert "schema: mini" in capsys.readouterr().out
    assert main(["report", "--data", store, "--out", str(tmp_path / "rep"), "--no-figures",
                 "--samples", "60", "--burn-in", "5", "-q"]) == 0
    assert (tmp_path / "rep" / "report.md").exists()
    # An explicit, different schema is still refused, in one line.
    capsys.readouterr()
    assert main(["learn", "--data", store, "--method", "k2", "--schema", "/nonexistent.toml"]) == 2


# --- networks, built at, names ----------------------------------------------------------------

def test_network_by_name_or_one_based_index(capsys):
    nets = ("dp", "dpmcmc", "k2", "en", "bma")
    assert network_from_arg("en", nets) == 3 and network_from_arg("4", nets) == 3
    assert network_from_arg("1", nets) == 0 and network_from_arg(None, nets) is None
    for bad in ("0", "6", "emm"):
        with pytest.raises(Exception) as e:
            network_from_arg(bad, nets)
        assert "1..5" in str(e.value)
    assert "did you mean 'en'" in str(pytest.raises(Exception, network_from_arg, "enn", nets).value)
    assert main(["query", "dvd", "--network", "4", "--json"]) == 0
    by_index = json.loads(capsys.readouterr().out)
    assert main(["query", "dvd", "--network", "en", "--json"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert by_index["network"] == by_name["network"] == "en" and by_index == by_name
    assert main(["query", "--info", "--json"]) == 0
    assert [n["index"] for n in json.loads(capsys.readouterr().out)["networks"]] == [1, 2, 3, 4, 5]


def test_built_at_has_one_rendering(capsys):
    assert built_at_text(0) == "unrecorded" and built_at_text(None) == "unrecorded"
    assert built_at_text(1767323045) == "2026-01-02T03:04:05Z"
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.commands.answer_text import describe_answer

    info = P.InfoResponse(seq=0, format_version=2, n_networks=5, default_network=0, built_at=0)

    class _Answer:
        responses = [info]
        identity = None
    _Answer.info = info
    text = describe_answer(_Answer(), P.Layout.default())
    assert "build time unrecorded" in text
    assert main(["query", "--info"]) == 0
    out = capsys.readouterr().out
    assert "1970" not in out and "build time unrecorded" in out


def test_query_suggests_close_object_names(capsys):
    assert did_you_mean("Dvd", ["dvd", "cube"]) == "did you mean 'dvd'?"
    assert did_you_mean("zzzz", ["dvd", "cube"]) == ""
    assert main(["query", "Dvd"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'dvd'?" in err and len(err.strip().splitlines()) == 1


def test_client_suggests_close_object_names():
    from graspaff.errors import InputError
    from graspaff.runtime.commands.cmd_client import parse_object
    from graspaff.runtime.protocol.codec import Layout
    with pytest.raises(InputError, match="did you mean 'marker'"):
        parse_object("markr", Layout.default())


# --- help and examples ------------------------------------------------------------------------

def _all_parsers():
    parser, _ = _parser()
    todo, seen = [("graspaff", parser)], []
    while todo:
        name, p = todo.pop()
        seen.append((name, p))
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo += [(f"{name} {k}", sp) for k, sp in a.choices.items()]
    return seen


def test_every_option_has_help_and_every_command_an_example():
    missing = []
    for name, p in _all_parsers():
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            if not a.help or a.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert missing == []
    assert set(EXAMPLES) == set(COMMANDS)
    for name, p in _all_parsers():
        if name.count(" ") >= 1 and not any(isinstance(a, argparse._SubParsersAction)
                                            for a in p._actions):
            assert p.epilog and "example" in p.epilog and "graspaff " in p.epilog, name


def test_global_log_level_reaches_serve():
    parser, _ = _parser()
    args = parser.parse_args(["--log-level", "debug", "serve"])
    assert args.log_level == "DEBUG"  # the subcommand's own option does not override it
    args = parser.parse_args(["serve", "--log-level", "error"])
    assert args.log_level == "ERROR"
    args = parser.parse_args(["-vv", "query", "dvd"])
    assert args.verbose == 2 and args.log_level is None


def test_query_suggests_close_state_and_variable_names(capsys):
    assert main(["query", "dvd", "--action", "large-powr,rotate"]) == 2
    assert "did you mean 'large-power'" in capsys.readouterr().err
    assert main(["query", "shap=long-wide"]) == 2
    assert "did you mean 'shape'?" in capsys.readouterr().err


def test_no_home_and_no_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setattr(Path, "home", classmethod(lambda cls: (_ for _ in ()).throw(RuntimeError())))
    assert user_table_path() is None
    assert table_for_reading().source == "shipped"
    from graspaff.errors import InputError
    with pytest.raises(InputError, match="--table FILE or GRASPAFF_TABLE"):
        table_for_writing()
    assert table_for_writing(tmp_path / "t.msgpack").source == "--table"
