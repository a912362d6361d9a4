"""The ``graspaff`` command: a table of subcommands, each in the package that owns it.

Every subcommand module exposes ``configure(parser)`` and ``run(args) -> int`` and imports
its heavy dependencies inside ``run`` only, so ``graspaff --help`` and the runtime's
commands work on a controller that has only the base install. Before ``run``, the extra a
command needs is checked and a missing one is named (``pip install 'graspaff[extra]'``).

Errors graspaff raises on purpose (:class:`~graspaff.errors.GraspaffError`; the runtime's,
compiler's and TUI's exception modules derive from it) are printed as one line on stderr with exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from typing import Sequence

from graspaff import __version__

__all__ = ["COMMANDS", "EXTRAS", "main"]

# name -> (module, extra it needs or None, one-line help)
COMMANDS: dict[str, tuple[str, str | None, str]] = {
    "demo": ("graspaff.cmd_demo", None, "the main job: trials → tables → answers over CAN and socket"),
    "simulate": ("graspaff.cmd_simulate", None, "write a seeded synthetic trial set (thesis-shaped)"),
    "store": ("graspaff.cmd_store", None, "trial store: import / export / info"),
    "learn": ("graspaff.compiler.cmd_learn", "compiler", "learn a network structure (dp, dpmcmc, k2, en)"),
    "report": ("graspaff.compiler.cmd_report", "compiler", "the thesis's evaluation as report.md + figures"),
    "build": ("graspaff.compiler.cmd_build", "compiler", "rebuild the compiled tables (tables/*.msgpack)"),
    "export-c": ("graspaff.compiler.cmd_export_c", None, "a compiled table as C99 for a microcontroller (header + source)"),
    "query": ("graspaff.runtime.cmd_query", None, "ask a compiled table a question"),
    "serve": ("graspaff.runtime.cmd_serve", None, "serve a table over CAN and/or sockets"),
    "client": ("graspaff.runtime.cmd_client", None, "reference client for the CAN and socket protocol"),
    "tui": ("graspaff.tui.cmd_tui", "tui", "the operator's terminal UI for labelling trials"),
}

# extra -> modules that must be importable for it
EXTRAS: dict[str, tuple[str, ...]] = {
    "compiler": ("numpy", "scipy", "pgmpy", "matplotlib"),
    "tui": ("textual",),
    "can": ("can",),
}


def missing_modules(extra: str) -> list[str]:
    """Modules of ``extra`` that are not installed (cheap: find_spec, no import)."""
    out = []
    for m in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(m) is not None
        except (ImportError, ValueError):  # e.g. sys.modules[m] is None: blocked
            found = False
        if not found:
            out.append(m)
    return out


def require_extra(command: str, extra: str) -> None:
    """Raise :class:`MissingExtraError` if ``extra`` is not installed."""
    from graspaff.errors import MissingExtraError
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(command, extra, ", ".join(missing))


def _parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    p = argparse.ArgumentParser(prog="graspaff", description=(
        "Learn which grasp fits which object from robot trials (Bayesian networks), compile "
        "the answers into small tables, and serve them to a robot in constant time."))
    p.add_argument("--version", action="version", version=f"graspaff {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name, (modname, extra, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("graspaff"):
                continue  # command not built in this version
            raise
        mod.configure(sp)
        modules[name] = mod
    return p, modules


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``graspaff`` console script and ``python -m graspaff``."""
    from graspaff.errors import GraspaffError
    parser, modules = _parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    if args.command not in modules:
        print(f"graspaff: '{args.command}' is not available in this build", file=sys.stderr)
        return 2
    _, extra, _ = COMMANDS[args.command]
    try:
        if extra:
            require_extra(args.command, extra)
        return int(modules[args.command].run(args) or 0)
    except GraspaffError as exc:  # the runtime's and compiler's trees derive from it
        print(f"graspaff {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"graspaff {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
