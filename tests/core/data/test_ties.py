"""Ties are marked one way everywhere a person reads a best action: ``query`` names the
tied actions, ``client`` (and the demo, which prints the client's lines) says
"tied with another action" from the wire's TIE bit; both only when the runtime's
``best_actions`` finds more than one action within one fixed-point unit of the best."""

from __future__ import annotations

import json
import re

from graspaff.cli import main
from graspaff.runtime import load_table
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.table.lookup import default_table_path
from graspaff.runtime.commands.answer_text import describe_answer
from graspaff.runtime.protocol.answer import Answer


def test_query_names_exactly_the_tied_actions(capsys):
    table = load_table(default_table_path())
    for obj in sorted(table.schema.catalog):
        # independent of the runtime's best_actions: the PDA row itself, one unit around the top
        row = table.pda_raw(table.object_index(obj), table.default_network)
        tied = [table.action_label(a) for a, v in enumerate(row) if v >= max(row) - 1]
        assert main(["query", "--table", str(default_table_path()), obj]) == 0
        line = next(ln for ln in capsys.readouterr().out.splitlines()
                    if ln.startswith("best action (PDA):"))
        best = line.split()[3]
        m = re.search(r"\(tied with ([^)]*)\)", line)
        named = m.group(1).split(", ") if m else []
        if len(tied) == len(row):
            assert "(all actions tie: ALL)" in line
        else:
            assert sorted([best, *named]) == sorted(tied), (obj, line)
        assert main(["query", "--table", str(default_table_path()), obj, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert sorted([out["best_action"], *out["tied_with"]]) == sorted(tied)


def test_client_marks_a_tie_when_and_only_when_the_table_has_one():
    table = load_table(default_table_path())
    r = Responder(table)
    layout = r.layout
    seen = set()
    for oid, (obj, _) in enumerate(layout.catalog):
        req = P.BestActionRequest(seq=0, object_id=oid)
        text = describe_answer(Answer(req, tuple(r.answer(req))), layout)
        tied = len(table.best_actions(obj)) > 1
        assert ("(tied with another action)" in text) == tied, (obj, text)
        seen.add(tied)
    assert True in seen
