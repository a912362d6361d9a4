"""A second lab's first day, kept as a test (issue 36): an own ``kitchen`` schema (actions
declared before objects, an effect between them, goal ``result`` among stable/slips/drops)
through import, build and query, then well over 100 bad command lines — each must be one
line on stderr, exit 2, no traceback, and say what to do (what is allowed, the closest
name, or the step to take)."""

from __future__ import annotations

import re

import pytest

from graspaff.cli import main

from helpers import schema_toml

KITCHEN = schema_toml(
    "kitchen",
    [("tool", "action", ["tongs", "spatula", "hook"]), ("force", "action", ["soft", "hard"]),
     ("grip", "effect", ["firm", "loose"], {"layer": 2}),
     ("pan", "object", ["small", "big"]), ("food", "object", ["egg", "steak", "soup"]),
     ("result", "effect", ["stable", "slips", "drops"], {"layer": 3})],
    goal="result", state="stable", weights={"stable": 3, "slips": -1, "drops": -4},
    objects={"omelette": ["small", "egg"], "roast": ["big", "steak"], "broth": ["big", "soup"]})


def _trials(n: int = 90) -> str:
    import random
    rng = random.Random(7)
    objs = {"omelette": ("small", "egg"), "roast": ("big", "steak"), "broth": ("big", "soup")}
    lines = ["object,tool,force,grip,pan,food,result,recorded_at"]
    for k in range(n):
        o = rng.choice(list(objs))
        tool, force = rng.choice(["tongs", "spatula", "hook"]), rng.choice(["soft", "hard"])
        grip = "firm" if (tool == "tongs") ^ (rng.random() < 0.2) else "loose"
        p = 0.8 if grip == "firm" else 0.3
        res = "stable" if rng.random() < p else rng.choice(["slips", "drops"])
        lines.append(f"{o},{tool},{force},{grip},{objs[o][0]},{objs[o][1]},{res},"
                     f"2026-01-{1 + k % 28:02d}T10:00:00Z")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    d = tmp_path_factory.mktemp("kitchen")
    (d / "kitchen.toml").write_text(KITCHEN)
    (d / "trials.csv").write_text(_trials())
    store, table = d / "kitchen.sqlite", d / "kitchen.msgpack"
    assert main(["store", "import", str(d / "trials.csv"), "--schema", str(d / "kitchen.toml"),
                 "--store", str(store), "-q"]) == 0
    assert main(["build", "--store", str(store), "--table", str(table), "--networks", "en,k2",
                 "--no-intervals", "-q"]) == 0
    bad_csv = d / "bad.csv"
    bad_csv.write_text("object,tool,force,grip,pan,food,result\nomelette,tongs,soft,firm,small,egg,stabel\n")
    return {"dir": str(d), "schema": str(d / "kitchen.toml"), "csv": str(d / "trials.csv"),
            "store": str(store), "table": str(table), "badcsv": str(bad_csv)}


def test_the_lab_gets_answers(lab, capsys):
    assert main(["query", "--table", lab["table"], "omelette"]) == 0
    out = capsys.readouterr().out
    assert "omelette — network en (goal result)" in out and "best action (PDA):" in out
    assert main(["query", "--table", lab["table"], "roast", "--next", "explore"]) == 0
    assert "try " in capsys.readouterr().out


# {x}: a path of the lab fixture. Each line is one bad input a new user could type.
BAD = [
    # commands, options, choices
    "", "biuld", "qurey omelette", "store", "store imprt {csv}", "--nope",
    "build --netwrok k2", "build --networks dp,xx --store {store}", "build --networks , --store {store}",
    "build --networks k2 --default dp --store {store}", "learn --method k22 --data {csv} --schema {schema}",
    "query --table {table} omelete", "query --table {table} omelette --network nope",
    "query --table {table} omelette --network 9", "query --table {table} omelette --action tong,soft",
    "query --table {table} omelette --action tongs", "query --table {table} pan=smal",
    "query --table {table} size=small", "query --table {table} 1,2,3", "query --table {table} 3,1",
    "query --table {table} omelette --weights stable=x", "query --table {table} omelette --weights stable",
    "query --table {table}", "query --table {table} --next wild omelette",
    "query --table {table} --among omelette", "query --table {table} --next explore --among omelete",
    "query --table {table} roast --next explore --among roast",
    "query --table {dir}/none.msgpack omelette", "query --table {csv} omelette",
    "query --table {dir} omelette",
    # store
    "store import {dir}/none.csv --store {dir}/s1.sqlite --schema {schema}",
    "store import {badcsv} --store {dir}/s2.sqlite --schema {schema}",
    "store import {csv} --store {dir}/no/such/s.sqlite --schema {schema}",
    "store export {dir}/no/such/out.csv --store {store}", "store info {dir}/none.sqlite",
    "store export {dir}/out.csv --store {dir}/none.sqlite", "store info {csv}",
    "store import {csv} --store {dir}/s3.sqlite --schema {dir}/none.toml",
    "store import {csv} --store {dir}/s4.sqlite --schema {csv}",
    # build / learn / report / follow
    "build --store {dir}/none.sqlite", "build --data {dir}/none.csv --schema {schema}",
    "build --store {store} --table {dir}/no/such/t.msgpack", "build --store {store} --unknown sometimes",
    "build --store {store} --pea-prior flat", "build --store {store} --max-time 0",
    "build --store {store} --max-memory -1", "build --store {store} --interval-level 1.5",
    "build --store {store} --interval-bootstrap -1", "build --store {store} --max-parents 0",
    "build --store {store} --seed -1", "build --store {store} --ess 0", "build --store {store} --built-at x",
    "learn --data {store} --method dp --max-parents 0", "learn --data {store} --method k2 --ess -3",
    "learn --data {store} --method dpmcmc --thin 0", "learn --data {store} --method dpmcmc --global-fraction 2",
    "learn --data {store} --method dpmcmc --chains 0", "learn --data {store} --method dpmcmc --samples 0",
    "learn --data {store} --method dpmcmc --mcmc-tol -1", "learn --data {store} --method dpmcmc --burn-in -2",
    "learn --data {store} --method k2 --k2-order tool,pan", "learn --data {store} --method k2 --plot {dir}/no/x.png",
    "learn --data {dir}/none.sqlite --method dp", "report --data {store} --out {dir}/r --bma-mass 0",
    "report --data {store} --out {dir}/r --replicates -1", "report --data {store} --out {dir}/r --ess-grid a,b",
    "report --data {store} --out {dir}/r --networks qq", "follow --store {store} --table {table} --poll 0",
    "follow --store {store} --table {table} --structure-every 0", "follow --store {dir}/none.sqlite --table {table}",
    # serve / client / dbc / export-c / simulate / tui / docs
    "serve --table {table} --tcp 127.0.0.1:99999", "serve --table {table} --tcp nohost",
    "serve --table {table} --max-connections 0", "serve --table {table} --idle-timeout 0",
    "serve --table {table} --reload-interval -1", "serve --table {table} --base-id 0x7F0",
    "serve --table {dir}/none.msgpack --tcp 127.0.0.1:0", "serve --table {table} --can-bitrate 0",
    "client info", "client --tcp 127.0.0.1:1 --count -5 info", "client --tcp 127.0.0.1:1 --pipeline 0 info",
    "client --tcp 127.0.0.1:1 --pipeline 300 info", "client --tcp 127.0.0.1:1 --timeout 0 info",
    "client --tcp 127.0.0.1:1 --network 0 pda cube", "client --tcp 127.0.0.1:1 stabilty cube",
    "client --tcp 127.0.0.1:1 --mode wild next cube", "client --tcp 127.0.0.1:1 --base-id banana info",
    "client --tcp x:y info", "client --tcp 127.0.0.1:1 --udp 127.0.0.1:1 info",
    "client --tcp 127.0.0.1:1 --schema {dir}/none.toml info",
    "client --tcp 127.0.0.1:1 --no-check --schema {schema} next-set omelete",
    "client --tcp 127.0.0.1:1 --no-check --schema {schema} next",
    "client --tcp 127.0.0.1:1 --no-check --schema {schema} stability omelette tongs",
    "dbc --base-id banana", "dbc --base-id 0x7F0", "dbc --schema {dir}/none.toml",
    "dbc --schema {schema} -o {dir}/no/such/x.dbc", "export-c --table {table} --out {dir}/c --networks zz",
    "export-c --table {dir}/none.msgpack --out {dir}/c", "export-c --table {table} --out {dir}/c --prefix 9bad",
    "simulate --out {dir}/x.csv --trials 0", "simulate --out {dir}/x.csv --min-reps 5 --max-reps 2",
    "simulate --out {dir}/no/such/x.csv", "simulate --out {dir}/x.csv --schema {schema}",
    "simulate --out {dir}/x.csv --seed -1", "tui --store {store} --debounce 20",
    "tui --store {store} --warn-below 2", "tui --store {store} --alpha 0", "tui --store {store} --reps-min 0",
    "tui --store {store} --objects omelette,teapot", "tui --store {store} --follow-udp notaport",
    "docs nosuchpage", "demo --objects teapot",
]

# what a message must contain to say what to do: the allowed values, a closest name, a next
# step or the help to read
_WHAT_TO_DO = re.compile(r"allowed|did you mean|expected|give |use |pass |create|choose|"
                         r"--help|graspaff (docs|demo|store|build)|one of|must|needs|is not|"
                         r"no such|no trial store|install|fix |not in|refused|make |leave|ask ",
                         re.I)


@pytest.mark.parametrize("line", BAD, ids=[b or "(nothing)" for b in BAD])
def test_a_bad_input_is_one_line_that_says_what_to_do(lab, line, capsys):
    argv = line.format(**lab).split()
    try:
        rc = main(argv)
    except SystemExit as exc:       # argparse's one-line error()
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2, (line, rc, out[-300:], err)
    assert "Traceback" not in err + out, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 or (line == "" and len(lines) <= 3), err
    assert _WHAT_TO_DO.search(err), f"{line!r}: {err.strip()!r} does not say what to do"


def test_there_are_more_than_100_of_them():
    assert len(BAD) >= 100 and len(set(BAD)) == len(BAD)


@pytest.mark.parametrize("argv", [["store", "info", "{store}", "-q"], ["store", "-q", "info", "{store}"],
                                  ["-q", "store", "info", "{store}"]])
def test_quiet_before_or_after_a_nested_subcommand(lab, argv):
    """``store import CSV ... -q`` once said "-q: no such option; did you mean '-q'?"."""
    from graspaff.cli import _parser
    parser, _ = _parser()
    args, extras = parser.parse_known_args([a.format(**lab) for a in argv])
    assert extras == [] and (args.quiet or args.global_quiet)
    assert main([a.format(**lab) for a in argv]) == 0
