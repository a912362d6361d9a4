"""The documentation's walk-through works as written: files and commands are taken from
docs/tutorial.md verbatim and run in a fresh folder, the way a new user would."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.S | re.M)


def blocks(text: str):
    """``(language, title or None, body)`` of every fenced block, in order."""
    for m in FENCE.finditer(text):
        title = re.search(r'title="([^"]+)"', m.group(2))
        yield m.group(1), title.group(1) if title else None, m.group(3)


def test_the_tutorial_runs_verbatim(tmp_path):
    pytest.importorskip("pgmpy")
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    env = dict(os.environ, XDG_DATA_HOME=str(tmp_path / "xdg"))
    env.pop("GRASPAFF_TABLE", None)
    commands = []
    for lang, title, body in blocks(TUTORIAL.read_text(encoding="utf-8")):
        if title:
            (work / title).write_text(body, encoding="utf-8")
        elif lang == "sh":
            commands += [line for line in body.splitlines() if line.strip()]
    assert (work / "mugs.toml").exists() and (work / "mug-trials.csv").exists()
    assert len(commands) >= 8, commands
    outputs = []
    for line in commands:
        argv = shlex.split(line)
        assert argv[0] == "graspaff", line
        # "From any folder": the queries run elsewhere, and must find the table just built.
        cwd = elsewhere if argv[1] == "query" else work
        r = subprocess.run([sys.executable, "-m", "graspaff", *argv[1:]], cwd=cwd, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{line}\n{r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr
        outputs.append((line, r.stdout))
    text = {line: out for line, out in outputs}
    imports = [out for line, out in outputs if line.startswith("graspaff store import")]
    assert "0 already present, 36 new" in imports[0]
    assert "36 already present, 0 new" in imports[1]  # the re-import adds nothing
    built = tmp_path / "xdg" / "graspaff" / "table.msgpack"
    assert built.is_file()
    mug = text["graspaff query mug"]
    assert f"table: {built}" in mug and "(from user data dir)" in mug
    assert all(g in mug for g in ("pinch", "wrap", "hook")) and "best action (PDA)" in mug
    # The page's claims: outcome <- size, grip under DP; wrap is the mug's best action.
    assert "outcome <- size, grip" in text["graspaff learn --data mugs.sqlite --method dp"]
    assert "best action (PDA): wrap" in mug
    assert "schema 'mugs'" in text["graspaff query --info"]
