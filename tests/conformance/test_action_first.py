"""Issue 19's crash: the tutorial-style four-variable schema with the action declared first."""

from __future__ import annotations

import pytest

from graspaff.cli import main

SCHEMA = """
[schema]
name = "tutorial-action-first"
[[variable]]
name = "gripper"
role = "action"
states = ["parallel", "suction", "soft"]
[[variable]]
name = "size"
role = "object"
states = ["small", "large"]
[[variable]]
name = "material"
role = "object"
states = ["wood", "metal", "foam"]
[[variable]]
name = "outcome"
role = "effect"
states = ["held", "dropped"]
[objects]
block = ["small", "wood"]
can = ["large", "metal"]
"""


def test_tutorial_schema_with_the_action_first_builds_and_answers(tmp_path, capsys):
    import random
    (tmp_path / "s.toml").write_text(SCHEMA)
    rng = random.Random(3)
    rows = ["object,gripper,size,material,outcome"]
    for _ in range(120):
        g, s, m = rng.randrange(3), rng.randrange(2), rng.randrange(3)
        held = rng.random() < 0.2 + 0.3 * g + 0.2 * (m == 2) - 0.1 * s
        rows.append(f",{g + 1},{s + 1},{m + 1},{1 if held else 2}")
    (tmp_path / "t.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "t.msgpack"
    assert main(["build", "--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv"),
                 "--table", str(out), "-q", "--networks", "dp,en", "--interval-bootstrap", "0"]) == 0
    assert main(["query", "--table", str(out), "2,?", "--action", "3"]) == 0
    text = capsys.readouterr().out
    assert "outcome" in text or "held" in text
