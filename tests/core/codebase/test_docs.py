"""The documentation is self-contained: every relative link resolves inside the repository,
nothing points outside it, and the pages a user needs exist and are linked from README."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
LINK = re.compile(r"\]\(([^)\s]+)\)")
# Names of things outside the repository that must never be referred to. Spelled in pieces
# so that this file, which must name them, does not itself refer to them.
OUTSIDE = tuple("".join(parts) for parts in (
    ("DESIGN", ".md"), ("..", "/", "shared"), ("/", "work", "/"), ("seed", "/thesis"),
    ("shared", " design folder")))


def tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             timeout=60, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / f for f in out if (ROOT / f).is_file()]


def test_no_file_refers_outside_the_repository():
    hits = []
    for path in tracked():
        if path.suffix in (".msgpack", ".png", ".sqlite"):
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        hits += [f"{path.relative_to(ROOT)}: {w}" for w in OUTSIDE if w in text]
    assert hits == []


def test_markdown_links_resolve_inside_the_repository():
    bad = []
    for md in [p for p in tracked() if p.suffix == ".md"]:
        for target in LINK.findall(md.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+://|mailto:|#", target):
                continue
            dest = (md.parent / target.split("#")[0]).resolve()
            if ROOT not in dest.parents and dest != ROOT or not dest.exists():
                bad.append(f"{md.relative_to(ROOT)} -> {target}")
    assert bad == []


def test_readme_links_every_user_page():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for page in ("docs/tutorial.md", "docs/schema.md", "docs/method.md", "docs/cli.md",
                 "docs/tui.md", "docs/stations.md", "runtime/FORMAT.md", "runtime/PROTOCOL.md"):
        assert f"({page})" in readme, page


def test_schema_doc_names_every_key_the_loader_accepts():
    """docs/schema.md documents every key graspaff/schema/parse.py reads (read from the code)."""
    src = (ROOT / "graspaff" / "schema" / "parse.py").read_text(encoding="utf-8")
    doc = (ROOT / "docs" / "schema.md").read_text(encoding="utf-8")
    keys = set(re.findall(r'(?:rv|head|goal_t|st)\.get\("(\w+)"', src))
    keys |= {"name", "role", "states", "labels", "layer", "intervened"}
    assert {"k2_order", "forbidden_edges", "within_layer_edges", "weights"} <= keys
    missing = [k for k in sorted(keys) if f"`{k}`" not in doc and f".{k}]" not in doc]
    assert missing == []
    for table in ("[schema]", "[goal]", "[structure]", "[structure.engineered]", "[objects]",
                  "[[variable]]"):
        assert table in doc
