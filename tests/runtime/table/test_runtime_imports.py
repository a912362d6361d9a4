"""The runtime stays dependency-light: loading a table and answering queries imports neither
numpy, scipy, pgmpy nor textual (nor python-can), in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numpy", "scipy", "pgmpy", "textual", "can", "pandas", "matplotlib", "networkx", "rich")

USE_RUNTIME = r"""
import json, sys
import graspaff.runtime as rt
from graspaff.runtime import errors
from graspaff.runtime.table import format
t = rt.load_table(rt.default_table_path())
assert t.stability("bottle", 0).probs
t.stability([1, None, 0, None, 2], [None, 1], network="en")
t.pda({"shape": "long-wide"}); t.pda("cup", weights=[1, 0, 0]); t.pea("cup")
t.best_action("cup", network="bma"); t.best_actions("cup"); t.novel("cup")
t.stability_raw(0, 0, 0); t.support_raw(0, 0, 0); t.pda_raw(0, 0)
h = rt.TableHolder(rt.default_table_path()); h.maybe_reload()
try:
    t.pda("no-such-object")
except errors.UnknownObject:
    pass
print(json.dumps(sorted(sys.modules)))
"""

USE_CLI = r"""
import contextlib, io, json, sys
from graspaff.cli import main
with contextlib.redirect_stdout(io.StringIO()) as out:
    assert main(["query", "bottle"]) == 0
    assert main(["query", "--info"]) == 0
assert "best action" in out.getvalue()
print(json.dumps(sorted(sys.modules)))
"""


def _modules(code: str) -> list[str]:
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _heavy(mods: list[str]) -> list[str]:
    return [m for m in mods if m.split(".")[0] in HEAVY]


def test_runtime_queries_import_nothing_heavy():
    mods = _modules(USE_RUNTIME)
    assert "msgpack" in mods and "graspaff.runtime.table.lookup" in mods  # the test really ran
    assert _heavy(mods) == []


def test_graspaff_query_imports_nothing_heavy():
    mods = _modules(USE_CLI)
    assert "graspaff.runtime.commands.cmd_query" in mods
    assert _heavy(mods) == []
