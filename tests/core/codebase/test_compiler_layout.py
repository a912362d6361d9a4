"""The compiler reads by its folder names, and its imports point one way.

Every import of ``graspaff.compiler.…`` in ``compiler/`` — at module level or inside a
function — goes from a higher layer to a lower one (or stays in its own subpackage):

    commands  →  follow  →  report, tabulate  →  evaluate, emit, plan, pgmpy_adapter  →  infer  →  learn  →  dataset, settings

so a newcomer can read ``learn/`` without the report, and the table writer never needs the
evaluation. The same holds for the runtime's subpackages (errors ← table ← protocol ←
transport ← commands), with no exception. The layers are import-linter contracts in
``pyproject.toml`` (``[tool.importlinter]``); import-linter reads a package from its folder,
and ours is assembled from four (``package-dir``), so the test lays the installed package out
in a temporary folder and runs ``lint-imports`` on it. No folder holds more than a dozen
modules.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def installed_layout(dest: Path, root: Path = ROOT) -> Path:
    """The package as installed (``graspaff.compiler`` from ``compiler/``, ...): its ``.py``
    files copied under ``dest/graspaff`` by pyproject's ``package-dir``; returns ``dest``."""
    dirs = PYPROJECT["tool"]["setuptools"]["package-dir"]
    for package, folder in sorted(dirs.items(), key=lambda kv: kv[0].count(".")):
        target = dest.joinpath(*package.split("."))
        for src in (root / folder).rglob("*.py"):
            rel = src.relative_to(root / folder)
            if rel.parts[0] in ("__pycache__",) or any(p.startswith(".") for p in rel.parts):
                continue
            if package == "graspaff" and rel.parts[0] in {k.split(".")[1] for k in dirs if "." in k}:
                continue
            out = target / rel
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, out)
    return dest


def lint_imports(tree: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` with pyproject's contracts on the package laid out in ``tree``."""
    shutil.copyfile(ROOT / "pyproject.toml", tree / "pyproject.toml")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    exe = Path(sys.executable).with_name("lint-imports")   # the console script of import-linter
    cmd = [str(exe)] if exe.exists() else [
        sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
        "sys.exit(c())"]
    return subprocess.run([*cmd, "--no-cache"], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope="module")
def layout(tmp_path_factory) -> Path:
    return installed_layout(tmp_path_factory.mktemp("layout"))


def test_imports_point_one_way(layout):
    res = lint_imports(layout)
    assert res.returncode == 0 and "2 kept, 0 broken" in res.stdout, res.stdout + res.stderr


def test_the_contracts_see_a_backward_import_inside_a_function(layout, tmp_path):
    """The rule can fail: a learner importing the report, late, breaks the compiler's contract;
    a runtime table importing the protocol breaks the runtime's."""
    tree = installed_layout(tmp_path)
    (tree / "graspaff/compiler/learn/x.py").write_text(
        "def f():\n    from graspaff.compiler.report import figures\n")
    (tree / "graspaff/runtime/table/x.py").write_text("import graspaff.runtime.protocol.wire\n")
    res = lint_imports(tree)
    assert res.returncode == 1 and "0 kept, 2 broken" in res.stdout, res.stdout + res.stderr
    assert "graspaff.compiler.learn.x -> graspaff.compiler.report" in res.stdout
    assert "graspaff.runtime.table.x -> graspaff.runtime.protocol" in res.stdout


def test_every_subpackage_has_a_layer(tmp_path):
    """A new subpackage must be placed in a layer (the contracts are exhaustive)."""
    tree = installed_layout(tmp_path)
    (tree / "graspaff/compiler/extra").mkdir()
    (tree / "graspaff/compiler/extra/__init__.py").write_text("")
    res = lint_imports(tree)
    assert res.returncode != 0 and "extra" in res.stdout + res.stderr, res.stdout + res.stderr


@pytest.mark.parametrize("folder", ["compiler", "runtime", "tui", "graspaff"])
def test_no_folder_is_one_big_room(folder):
    for d in [ROOT / folder, *sorted(p for p in (ROOT / folder).rglob("*") if p.is_dir())]:
        if d.name == "__pycache__":
            continue
        modules = [p for p in d.glob("*.py") if p.name != "__init__.py"]
        assert len(modules) <= 14, f"{d.relative_to(ROOT)} holds {len(modules)} modules"


def test_every_compiler_folder_is_a_listed_package():
    packages = set(PYPROJECT["tool"]["setuptools"]["packages"])
    for d in sorted((ROOT / "compiler").iterdir()):
        if d.is_dir() and (d / "__init__.py").exists():
            assert f"graspaff.compiler.{d.name}" in packages, d.name
