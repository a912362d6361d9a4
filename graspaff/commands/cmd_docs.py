"""``graspaff docs`` — where the documentation is: the installed copy of ``docs/``.

The wheel ships ``docs/*.md`` as package data (``graspaff.docs``) beside the runtime's
``FORMAT.md`` and ``PROTOCOL.md``; this prints their paths, so a user of an installed
package can open them without the repository.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("page", nargs="?", default=None,
                   help="print this page (e.g. cli, tutorial, method) instead of the list "
                        "(default: list the pages)")


def docs_folder() -> Path | None:
    """The folder holding the user documentation (``docs/``), or None in a stripped install."""
    import importlib.util
    try:
        spec = importlib.util.find_spec("graspaff.docs")
    except (ImportError, ValueError):
        spec = None
    import graspaff
    checkout = Path(graspaff.__file__).resolve().parent.parent / "docs"  # editable install
    for loc in [*((spec.submodule_search_locations or []) if spec else []), checkout]:
        if (Path(loc) / "README.md").is_file():
            return Path(loc)
    return None


def pages() -> list[Path]:
    """Every documentation page: docs/*.md, then the runtime's FORMAT.md and PROTOCOL.md."""
    import graspaff.runtime
    folder = docs_folder()
    found = sorted(folder.glob("*.md")) if folder else []
    runtime = Path(graspaff.runtime.__file__).resolve().parent
    return found + [p for p in (runtime / "FORMAT.md", runtime / "PROTOCOL.md") if p.is_file()]


def run(args: argparse.Namespace) -> int:
    from graspaff.errors import InputError
    found = pages()
    if not found:
        raise InputError("no documentation in this install (a stripped wheel?)",
                         allowed="the docs/ folder of the source repository")
    if args.page:
        want = args.page.removesuffix(".md").lower()
        for p in found:
            if p.stem.lower() == want:
                print(p.read_text(encoding="utf-8"), end="")
                return 0
        from graspaff.cli import closest
        hint = closest(want, [p.stem for p in found])
        raise InputError(f"no such page {args.page!r}" + (f"; did you mean {hint!r}?" if hint else ""),
                         allowed=", ".join(p.stem for p in found))
    folder = docs_folder()
    print(f"documentation: {folder / 'README.md' if folder else found[0]}")
    for p in found:
        print(f"  {p}")
    return 0
