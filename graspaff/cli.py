"""The ``graspaff`` command: a table of subcommands, each in the package that owns it.

Every subcommand module exposes ``configure(parser)`` and ``run(args) -> int`` and imports
its heavy dependencies inside ``run`` only, so ``graspaff --help`` and the runtime's
commands work on a controller that has only the base install. Before ``run``, the extra a
command needs is checked and a missing one is named (``pip install 'graspaff[extra]'``).

Errors graspaff raises on purpose (:class:`~graspaff.errors.GraspaffError`; the runtime's,
compiler's and TUI's exception modules derive from it) are printed as one line on stderr with exit status 2; no traceback.
So are the operating system's refusals (a path that cannot be written, a folder where a
file belongs), a SQLite failure and a module of a missing extra imported late.

Global options (before the subcommand, or after it): ``-q`` (warnings and progress off),
``-v`` (INFO: what each command does, step by step; ``-vv`` DEBUG) and ``--log-level``.

Every usage mistake — a mistyped subcommand, option or choice, a missing argument — is one
line on stderr naming the command, what was wrong and the closest valid name ("did you
mean"), exit status 2; never argparse's multi-line usage.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import importlib.util
import logging
import sys
from typing import Sequence

import graspaff
from graspaff import __version__
from graspaff.console import LOG_LEVELS, setup_logging
from graspaff.errors import GraspaffError, MissingExtraError
from graspaff.store.url import secrets_in

__all__ = ["COMMANDS", "EXAMPLES", "EXTRAS", "main"]

# name -> (module, extra it needs or None, one-line help)
COMMANDS: dict[str, tuple[str, str | None, str]] = {
    "demo": ("graspaff.commands.cmd_demo", None, "the main job: trials → tables → answers over CAN and socket"),
    "simulate": ("graspaff.commands.cmd_simulate", None, "write a seeded synthetic trial set (thesis-shaped)"),
    "store": ("graspaff.commands.cmd_store", None, "trial store: import / export / info"),
    "learn": ("graspaff.compiler.commands.cmd_learn", "compiler", "learn a network structure (dp, dpmcmc, k2, en)"),
    "report": ("graspaff.compiler.commands.cmd_report", "compiler", "the thesis's evaluation as report.md + figures"),
    "build": ("graspaff.compiler.commands.cmd_build", "compiler", "compile trials into a table (where query/serve/tui read it)"),
    "follow": ("graspaff.compiler.commands.cmd_follow", "compiler", "keep a table current with a trial store, label by label"),
    "export-c": ("graspaff.compiler.commands.cmd_export_c", None, "a compiled table as C99 for a microcontroller (header + source)"),
    "query": ("graspaff.runtime.commands.cmd_query", None, "ask a compiled table a question"),
    "serve": ("graspaff.runtime.commands.cmd_serve", None, "serve a table over CAN and/or sockets"),
    "client": ("graspaff.runtime.commands.cmd_client", None, "reference client for the CAN and socket protocol"),
    "tui": ("graspaff.tui.cmd_tui", "tui", "the operator's terminal UI for labelling trials"),
    "dbc": ("graspaff.runtime.commands.cmd_dbc", None, "print the protocol's CAN database (DBC) for a base id and schema"),
    "docs": ("graspaff.commands.cmd_docs", None, "where the documentation is (or print one page)"),
}

# name -> examples shown at the end of its --help (the docs use the same commands)
EXAMPLES: dict[str, str] = {
    "demo": "graspaff demo --workdir /tmp/graspaff-demo",
    "simulate": "graspaff simulate --out trials.csv --seed 7 --trials 400",
    "store": ("graspaff store import trials.csv --store trials.sqlite\n"
              "  graspaff store export copy.csv --store trials.sqlite --names\n"
              "  graspaff store info trials.sqlite"),
    "learn": "graspaff learn --data trials.sqlite --method k2 --plot edges.png",
    "report": "graspaff report --data trials.sqlite --out report/ --no-figures",
    "build": "graspaff build --data trials.sqlite --networks dp,en --table my.msgpack",
    "query": ("graspaff query dvd --action large-power,rotate\n"
              "  graspaff query 2,2,?,1,2 --network 2\n  graspaff query --info"),
    "serve": "graspaff serve --tcp 127.0.0.1:7600 --udp 127.0.0.1:7600",
    "follow": "graspaff follow --store trials.sqlite --table live.msgpack --structure-every 50",
    "client": "graspaff client --tcp 127.0.0.1:7600 stability dvd large-power rotate",
    "tui": "graspaff tui --store trials.sqlite --operator ana",
    "export-c": "graspaff export-c --out firmware/graspaff --prefix grasp --networks dp,k2",
    "dbc": "graspaff dbc --base-id 0x700 -o grasp-0x700.dbc",
    "docs": "graspaff docs\n  graspaff docs tutorial",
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
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(command, extra, ", ".join(missing))


def closest(word: str, names) -> str | None:
    """The name in ``names`` closest to ``word`` (a typo), or ``None`` if none is close."""
    names = [str(n) for n in names]
    bare = {n.lstrip("-"): n for n in names}      # options compare without their dashes
    hits = difflib.get_close_matches(word.lstrip("-"), list(bare), n=1, cutoff=0.6)
    if not hits:
        w = word.lstrip("-")
        hits = [b for b in bare if w and len(w) > 1 and (b.startswith(w) or w.startswith(b))][:1]
    return bare[hits[0]] if hits else None


def _hint(word: str, names) -> str:
    best = closest(word, names)
    return f"; did you mean {best!r}?" if best else ""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and "did you mean" for choices (subparsers too)."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: {message} (see '{self.prog} --help')\n")

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            what = "command" if isinstance(action, argparse._SubParsersAction) else \
                f"{'/'.join(action.option_strings) or action.dest}"
            allowed = ", ".join(map(str, action.choices))
            raise argparse.ArgumentError(None, f"{what}: {value!r} is not one of {allowed}"
                                               f"{_hint(str(value), action.choices)}")


def unrecognized(parser: argparse.ArgumentParser, extras: Sequence[str]) -> str:
    """One line for arguments ``parser`` did not take, with the closest option it has."""
    word = extras[0]
    if word.startswith("-"):
        flag = word.split("=", 1)[0]
        options = [o for o in parser._option_string_actions if o.startswith("--") or len(o) == 2]
        return f"{flag}: no such option{_hint(flag, options)}"
    return f"unexpected argument {word!r}" + (f" (and {len(extras) - 1} more)" if len(extras) > 1 else "")


def _parser(only: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The command line's parser and each command's module (or its ImportError). With
    ``only`` (the command about to run) the other commands' modules are neither imported
    nor configured — their subparsers are there with their help line only: importing and
    configuring every command costs ~0.3 s of CPU, most of a ``graspaff serve``'s start
    (a restarted server answers that much sooner; issue 35)."""
    p = Parser(prog="graspaff", description=(
        "Learn which grasp fits which object from robot trials (Bayesian networks), compile "
        "the answers into small tables, and serve them to a robot in constant time."),
        epilog="example:\n  graspaff demo\n\nEvery command has --help with an example; the "
               "documentation is in docs/ (docs/README.md): 'graspaff docs' says where it is "
               "installed.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"graspaff {__version__}")
    p.add_argument("--log-level", type=str.upper, choices=LOG_LEVELS, default=None,
                   help="log level of every command (default WARNING; serve: INFO)")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output: -v INFO (each step a command takes), -vv DEBUG")
    p.add_argument("-q", "--quiet", dest="global_quiet", action="store_true",
                   help="warnings and progress off: only results and errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    modules: dict[str, object] = {}
    for name, (modname, extra, help_) in COMMANDS.items():
        epilog = f"example:\n  {EXAMPLES[name]}" if name in EXAMPLES else None
        sp = sub.add_parser(name, help=help_, description=help_, epilog=epilog,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        if only is not None and name != only:
            continue
        try:
            mod = importlib.import_module(modname)
        except ImportError as exc:   # said when the command is used, never swallowed
            modules[name] = exc
            sp.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            continue
        mod.configure(sp)
        _add_global_flags(sp)
        modules[name] = mod
    p.subparsers = sub.choices  # type: ignore[attr-defined]
    return p, modules


def _add_global_flags(sp: argparse.ArgumentParser, *, nested: bool = False) -> None:
    """``-q`` / ``-v`` after the subcommand too (a command's own ``-q`` is the same flag),
    and after a subcommand's own subcommand (``store import CSV ... -q``). A nested parser's
    flags default to SUPPRESS: its defaults would overwrite what the outer one parsed
    (``store -q import ...``)."""
    for a in sp._actions:
        if isinstance(a, argparse._SubParsersAction):
            for inner in a.choices.values():
                _add_global_flags(inner, nested=True)
    have = sp._option_string_actions
    if "-v" not in have and "--verbose" not in have:
        sp.add_argument("-v", "--verbose", dest="sub_verbose", action="count",
                        default=argparse.SUPPRESS if nested else 0,
                        help="more log output: -v INFO, -vv DEBUG (also before the command)")
    if "-q" not in have and "--quiet" not in have:
        sp.add_argument("-q", "--quiet", action="store_true",
                        default=argparse.SUPPRESS if nested else False,
                        help="warnings and progress off (also before the command)")


def _command_in(argv) -> str | None:
    """The command ``argv`` names (its first word that is not a global option or the value
    of ``--log-level``), or ``None`` when there is none or it is not a command (the full
    parser then says what is wrong)."""
    argv = [str(a) for a in argv or ()]
    k = 0
    while k < len(argv):
        a = argv[k]
        if a == "--log-level":
            k += 2
            continue
        if a.startswith("-"):
            k += 1
            continue
        return a if a in COMMANDS else None
    return None


def import_problem(modname: str, exc: ImportError) -> str:
    """Why a subcommand's module did not import, in one line, with what to do."""
    import os
    here = os.path.dirname(os.path.abspath(graspaff.__file__))
    root = os.path.dirname(here)
    if (os.path.isfile(os.path.join(root, "pyproject.toml")) and not os.path.isdir(os.path.join(here, "runtime"))
            and os.path.isdir(os.path.join(root, "runtime"))):
        return (f"cannot import {modname} ({exc}): the checkout's own graspaff/ folder "
                f"({here}) shadows the installed package and holds only its root modules; run "
                f"from another folder, or install the checkout with 'pip install -e .'")
    return f"cannot import {modname}: {exc} (a broken or partial install: reinstall graspaff)"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``graspaff`` console script and ``python -m graspaff``."""
    _mask_secrets(sys.argv[1:] if argv is None else argv)
    parser, modules = _parser(_command_in(sys.argv[1:] if argv is None else argv))
    args, extras = parser.parse_known_args(argv)
    if not args.command and extras:      # 'graspaff --nope': name the option, not the usage
        parser.error(unrecognized(parser, extras))
    if not args.command:   # a short usage and where to go, not every option of every command
        print("usage: graspaff COMMAND [options]   (first time: 'graspaff demo')\n"
              "commands: " + ", ".join(COMMANDS) + "\n"
              "'graspaff --help' describes each, 'graspaff COMMAND --help' its options; "
              "'graspaff docs' finds the documentation", file=sys.stderr)
        return 2
    mod = modules.get(args.command)
    if isinstance(mod, ImportError):
        print(f"graspaff {args.command}: {import_problem(COMMANDS[args.command][0], mod)}",
              file=sys.stderr)
        return 2
    if extras:
        sp = parser.subparsers[args.command]  # type: ignore[attr-defined]
        sp.error(unrecognized(sp, extras))
    args.quiet = bool(getattr(args, "quiet", False) or args.global_quiet)
    verbose = args.verbose + getattr(args, "sub_verbose", 0)
    _, extra, _ = COMMANDS[args.command]
    setup_logging(args.log_level or ("ERROR" if args.quiet and not verbose else None), verbose)
    logging.getLogger("graspaff.cli").info("graspaff %s %s (python %s, %s)", __version__, args.command,
                                           sys.version.split()[0], sys.executable)
    try:
        if extra:
            require_extra(args.command, extra)
        rc = int(mod.run(args) or 0)
        if argv is None and args.command == "serve":
            _exit_now(rc)
        return rc
    except GraspaffError as exc:  # the runtime's and compiler's trees derive from it
        print(f"graspaff {args.command}: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an extra's module imported late (e.g. python-can)
        print(f"graspaff {args.command}: {_missing_module_text(args.command, exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.: not an error (before OSError)
        return 0
    except OSError as exc:  # the OS refused a path: one line naming it, never a traceback
        print(f"graspaff {args.command}: {_os_error_text(exc)}", file=sys.stderr)
        return 2
    except _sqlite_error() as exc:
        print(f"graspaff {args.command}: the trial store failed: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"graspaff {args.command}: interrupted", file=sys.stderr)
        return 130


class _MaskedStream:
    """A text stream that writes through ``stream`` with every secret replaced by ``***``:
    the last line of defence behind :func:`graspaff.store.url.shown` (a library's own error
    text quoting a URL, say). Everything else is the wrapped stream's."""

    def __init__(self, stream, secrets: list[str]):
        self._stream, self._secrets = stream, secrets

    def write(self, text):
        if isinstance(text, str):
            for s in self._secrets:
                text = text.replace(s, "***")
        return self._stream.write(text)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _mask_secrets(argv) -> None:
    """Mask the passwords of the command line's URLs (any scheme, misspelt too) in all this
    process writes to stdout and stderr (issue 35: no secret ever printed)."""
    if not any(("@" in str(a) or "password=" in str(a).lower()) and ":" in str(a)
               for a in argv or ()):
        return   # nothing URL-like with a password: no stream wrapped, no secret searched
    secrets = secrets_in(argv)
    if not secrets:
        return
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, _MaskedStream):
            setattr(sys, name, _MaskedStream(stream, secrets))


def _exit_now(rc: int) -> None:
    """End a ``serve`` process at once after its clean shutdown (the server stopped, every
    connection closed, the log flushed): the interpreter's own teardown of the loaded table
    would add ~100-200 ms to every stop. Only for the program itself (``argv`` None), never
    when ``main`` is called in-process."""
    import logging
    import os
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


def _os_error_text(exc: OSError) -> str:
    """``path: reason`` for an OS error (both paths for a rename)."""
    what = exc.strerror or str(exc)
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    hint = {IsADirectoryError: " (a folder is where a file should be)",
            NotADirectoryError: " (a file is where a folder should be)",
            PermissionError: " (no permission)"}.get(type(exc), "")
    return (" -> ".join(paths) + ": " if paths else "") + what + hint


def _missing_module_text(command: str, exc: ModuleNotFoundError) -> str:
    name = (exc.name or "").split(".")[0]
    for extra, mods in EXTRAS.items():
        if name in mods:
            return str(MissingExtraError(command, extra, name))
    return f"a module is missing: {exc}"


def _sqlite_error():
    """sqlite3.Error when sqlite3 is loaded (a command that never opened a store never
    imports it), else an exception class nothing raises."""
    mod = sys.modules.get("sqlite3")
    return mod.Error if mod is not None else _Never


class _Never(Exception):
    pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
