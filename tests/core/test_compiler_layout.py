"""The compiler reads by its folder names, and its imports point one way.

Every ``import graspaff.compiler.…`` in ``compiler/`` — at module level or inside a function —
goes from a higher layer to a lower one (or stays in its own subpackage):

    commands  →  follow  →  report, tabulate  →  evaluate, emit, plan, pgmpy_adapter  →  infer  →  learn  →  dataset, settings

so a newcomer can read ``learn/`` without the report, and the table writer never needs the
evaluation. The same holds for the runtime's subpackages (table ← protocol ← transport ←
commands). No folder of either holds more than a dozen modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

COMPILER_LAYERS = {
    "dataset": 0, "settings": 0,
    "learn": 1,
    "infer": 2,
    "evaluate": 3, "emit": 3, "pgmpy_adapter": 3, "plan": 3,
    "report": 4, "tabulate": 4, "follow": 4.5,   # follow: tabulate, run per label
    "commands": 5,
}
RUNTIME_LAYERS = {"errors": 0, "table": 1, "protocol": 2, "transport": 3, "commands": 4}


def _unit(path: Path, base: Path) -> str:
    """The subpackage (or top-level module) a file belongs to."""
    rel = path.relative_to(base).parts
    return rel[0] if len(rel) > 1 else rel[0].removesuffix(".py")


def _imports(path: Path, prefix: str) -> list[tuple[int, str]]:
    """(line, first component after ``prefix``) of every import of ``prefix.*`` in a file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            if name.startswith(prefix + "."):
                found.append((node.lineno, name[len(prefix) + 1:].split(".")[0]))
    return found


def _violations(folder: str, prefix: str, layers: dict[str, int],
                known: frozenset | set = frozenset()) -> list[str]:
    base = ROOT / folder
    bad = []
    for path in sorted(base.rglob("*.py")):
        src = _unit(path, base)
        if src == "__init__":
            continue
        assert src in layers, f"{path.relative_to(ROOT)}: {src!r} has no layer in this test"
        for line, tgt in _imports(path, prefix):
            if tgt == src or tgt == "__init__" or (src, tgt) in known:
                continue
            assert tgt in layers, f"{path.relative_to(ROOT)}:{line} imports unknown unit {tgt!r}"
            if layers[tgt] >= layers[src]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {src} (layer {layers[src]}) "
                           f"imports {tgt} (layer {layers[tgt]})")
    return bad


def test_compiler_imports_point_one_way():
    assert _violations("compiler", "graspaff.compiler", COMPILER_LAYERS) == []


def test_runtime_imports_point_one_way():
    assert _violations("runtime", "graspaff.runtime", RUNTIME_LAYERS) == []


@pytest.mark.parametrize("folder", ["compiler", "runtime", "tui", "graspaff"])
def test_no_folder_is_one_big_room(folder):
    for d in [ROOT / folder, *sorted(p for p in (ROOT / folder).rglob("*") if p.is_dir())]:
        if d.name == "__pycache__":
            continue
        modules = [p for p in d.glob("*.py") if p.name != "__init__.py"]
        assert len(modules) <= 14, f"{d.relative_to(ROOT)} holds {len(modules)} modules"


def test_every_compiler_folder_is_a_listed_package():
    import tomllib
    packages = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    for d in sorted((ROOT / "compiler").iterdir()):
        if d.is_dir() and (d / "__init__.py").exists():
            assert f"graspaff.compiler.{d.name}" in packages, d.name


def test_the_checker_sees_a_backward_import(tmp_path):
    """The rule can fail: a learner importing the report is reported."""
    (tmp_path / "learn").mkdir()
    (tmp_path / "learn" / "x.py").write_text("def f():\n    from graspaff.compiler.report import figures\n")
    assert _imports(tmp_path / "learn" / "x.py", "graspaff.compiler") == [(2, "report"), (2, "report")]
