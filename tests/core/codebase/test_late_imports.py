"""An import of graspaff's own modules inside a function only where it buys start-up time or
breaks a cycle, and then it says which.

Allowed without a word: the command modules (a ``commands/`` package or a ``cmd_*.py``
module), whose packages' docstrings say why — they import their work when run, so that
``graspaff --help`` and every other command stay fast. Elsewhere the import statement
carries ``# lazy (start-up): ...`` or ``# lazy (cycle): ...``; any other late import hides
what a module depends on and belongs at the top of the module.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
FOLDERS = ("graspaff", "compiler", "runtime", "tui", "tables")
REASON = re.compile(r"#.*\blazy \((start-up|cycle)\)")


def _own(node: ast.AST) -> bool:
    if isinstance(node, ast.Import):
        return any(a.name == "graspaff" or a.name.startswith("graspaff.") for a in node.names)
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "graspaff"
    return False


def late_imports(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every import of graspaff's own modules inside a function of ``path``
    that does not say why it is late."""
    text = path.read_text()
    lines = text.splitlines()
    found = []
    for fn in ast.walk(ast.parse(text, str(path))):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if _own(node):
                span = lines[node.lineno - 1:node.end_lineno]
                before = lines[node.lineno - 2] if node.lineno >= 2 else ""
                if not (any(REASON.search(l) for l in span) or REASON.search(before)):
                    found.append((node.lineno, lines[node.lineno - 1].strip()))
    return sorted(set(found))


def _is_command_module(path: Path) -> bool:
    return "commands" in path.relative_to(ROOT).parts or path.name.startswith("cmd_")


def test_late_imports_say_why():
    bad = [f"{p.relative_to(ROOT)}:{line}: {text}"
           for folder in FOLDERS for p in sorted((ROOT / folder).rglob("*.py"))
           if not _is_command_module(p) for line, text in late_imports(p)]
    assert bad == [], "late imports that neither buy start-up time nor break a cycle:\n" + "\n".join(bad)


def test_the_checker_sees_a_silent_late_import(tmp_path):
    """The rule can fail: a silent late import is reported, one that says why is not."""
    f = tmp_path / "m.py"
    f.write_text("import graspaff.errors\n"
                 "def f():\n    from graspaff.compiler.learn import dp\n"
                 "def g():\n    from graspaff.schema import Schema  # lazy (start-up): tomllib\n"
                 "def h():\n    # lazy (cycle): structure imports this module\n"
                 "    from graspaff.compiler.learn.structure import DP_MAX_VARS\n"
                 "def i():\n    import json\n    from . import sibling\n")
    assert late_imports(f) == [(3, "from graspaff.compiler.learn import dp"), (11, "from . import sibling")]


def test_command_modules_say_why_their_imports_are_late():
    for pkg in ("compiler/commands", "runtime/commands", "graspaff/commands"):
        doc = ast.get_docstring(ast.parse((ROOT / pkg / "__init__.py").read_text())) or ""
        assert "start-up" in doc, pkg
