"""What README.md and the docs quote must still exist: every ``--flag`` quoted after a
``graspaff COMMAND`` is an option of that command, every other quoted flag an option of
some command or of the benchmark it names, every quoted repository path a file or folder
of the checkout, and every quoted "command → output" pair what the command prints (``…``
stands for any text). A flag renamed, a module moved (``graspaff/store.py`` became a
package) or a message reworded fails here, not on a new user's first day."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from graspaff.cli import COMMANDS, _parser, main

ROOT = Path(__file__).resolve().parents[3]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "runtime" / "PROTOCOL.md",
         ROOT / "runtime" / "FORMAT.md"]
SPAN = re.compile(r"`([^`]+)`")
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")
TOP = ("graspaff", "compiler", "runtime", "tui", "tables", "tests", "docs", ".ci")
PATH = re.compile(r"(?<![\w./$~-])((?:%s)/[\w./-]*[\w/])" % "|".join(map(re.escape, TOP)))
# flags of other tools the docs quote (the linker, pytest, pip)
FOREIGN = {"--gc-sections", "--tb", "--durations", "--pdb", "--no-deps", "--force-reinstall"}


FENCE = re.compile(r"^```.*?^```", re.M | re.S)


def _chunks(page: Path, *, fences: bool = True) -> list[str]:
    """Code spans (a span may wrap a line), indented code lines and (``fences``) the lines
    of fenced blocks of ``page``. Fenced blocks hold a user's own files too (a Makefile's
    ``graspaff/grasp.c`` is the export's folder in the firmware tree): no paths from them."""
    text = page.read_text(encoding="utf-8")
    blocks = FENCE.findall(text)
    prose = FENCE.sub("", text)
    spans = [" ".join(s.split()) for s in SPAN.findall(prose)]
    lines = [ln.strip() for ln in prose.splitlines() if ln.startswith("    ")]
    fenced = [ln.strip() for b in blocks for ln in b.splitlines()[1:-1]] if fences else []
    return spans + lines + fenced


def _options() -> dict[str, set[str]]:
    parser, _ = _parser()

    def opts(p):
        return {o for a in p._actions for o in a.option_strings}
    top = opts(parser)
    out = {}
    for name, sp in parser.subparsers.items():
        out[name] = opts(sp) | top
        for a in sp._actions:
            if isinstance(a, argparse._SubParsersAction):
                out.update({f"{name} {n}": opts(s) | out[name] for n, s in a.choices.items()})
    return out


OPTIONS = _options()


def _bench_flags() -> set[str]:
    flags = set()
    for py in (ROOT / "tests").rglob("*.py"):
        flags |= set(re.findall(r"[\"'](--[a-z][a-z0-9-]*)[\"']", py.read_text(encoding="utf-8")))
    return flags


def test_quoted_command_flags_are_options_of_that_command():
    # an error line's prefix ('graspaff serve: ...') is output, not a command line
    # "`graspaff build --netwrok k2` → `graspaff build: --netwrok: no such option`": on purpose
    mistakes = {x for _, cmd, out in _pairs() for x in (cmd, out)}
    bad = []
    for page in PAGES:
        for chunk in _chunks(page):
            if chunk in mistakes:
                continue
            for m in re.finditer(r"(?<![\w./-])graspaff ([a-z][a-z-]*)\b(?![:-])((?: [a-z]+)?)(.*)", chunk):
                cmd, sub, rest = m.group(1), m.group(2).strip(), m.group(3)
                if cmd not in COMMANDS:
                    continue
                key = f"{cmd} {sub}" if f"{cmd} {sub}" in OPTIONS else cmd
                rest = re.split(r"(?<![\w./-])graspaff ", rest)[0]   # up to the next command
                bad += [f"{page.relative_to(ROOT)}: graspaff {key} has no {f} ({chunk[:70]})"
                        for f in FLAG.findall(rest) if f not in OPTIONS[key]]
    assert bad == []


def test_quoted_bare_flags_exist_somewhere():
    known = set().union(*OPTIONS.values()) | _bench_flags() | FOREIGN
    bad = []
    for page in PAGES:
        for chunk in _chunks(page):
            m = re.match(r"(--[a-z][a-z0-9-]*)", chunk)
            if m and m.group(1) not in known:
                bad.append(f"{page.relative_to(ROOT)}: {m.group(1)}")
            for script, rest in re.findall(r"(tests/bench/[\w/]+\.py)(.*)", chunk):
                text = (ROOT / script).read_text(encoding="utf-8") if (ROOT / script).exists() else ""
                bad += [f"{page.relative_to(ROOT)}: {script} has no {f}" for f in FLAG.findall(rest)
                        if f'"{f}"' not in text and f"'{f}'" not in text]
    assert bad == []


def test_quoted_repository_paths_exist():
    bad = []
    for page in PAGES:
        for chunk in _chunks(page, fences=False):
            for m in PATH.finditer(chunk):
                p = m.group(1).rstrip(".")
                if not (ROOT / p).exists():
                    bad.append(f"{page.relative_to(ROOT)}: {p}")
    assert bad == []


def _pairs():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for cmd, out in re.findall(r"`(graspaff [^`]+)`\s*→\s*`([^`]+)`", text):
            yield page.relative_to(ROOT), " ".join(cmd.split()), " ".join(out.split())


PAIRS = list(_pairs())


def test_the_docs_quote_command_outputs():
    assert len(PAIRS) >= 3


@pytest.mark.parametrize("page,cmd,want", PAIRS, ids=[c for _, c, _ in PAIRS])
def test_a_quoted_output_is_what_the_command_prints(page, cmd, want, capsys):
    try:
        main(shlex.split(cmd)[1:])
    except SystemExit:
        pass
    got = " ".join("".join(capsys.readouterr()).split())
    pieces = [p.strip() for p in want.split("…") if p.strip()]
    at = 0
    for p in pieces:
        k = got.find(p, at)
        assert k >= 0, f"{page}: `{cmd}` prints {got!r}, not {want!r}"
        at = k + len(p)


def test_quoted_refusals_of_the_tui_are_in_its_code():
    """A quoted "NOT recorded ..." line: its fixed words are in the TUI's code."""
    code = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "tui").rglob("*.py"))
    bad = []
    for page in PAGES:
        for chunk in _chunks(page):
            if "NOT recorded" not in chunk:
                continue
            fixed = re.split(r"[;…`]| — |\(", chunk[chunk.index("NOT recorded"):])[0].strip()
            if fixed not in code:
                bad.append(f"{page.relative_to(ROOT)}: {fixed!r}")
    assert bad == []
