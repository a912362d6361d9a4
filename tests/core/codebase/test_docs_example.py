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

ROOT = Path(__file__).resolve().parents[3]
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
    # "tied with hook here", as the page says, and marked as query marks every tie
    assert re.search(r"best action \(PDA\): wrap +[\d.]+ \(tied with hook\)", mug), mug
    assert "schema 'mugs'" in text["graspaff query --info"]


# --- every command the docs show, and the numbers they quote ---------------------------------

import argparse  # noqa: E402

DOC_PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             *sorted((ROOT / "runtime").glob("*.md")), *sorted((ROOT / "tables").glob("*.md"))]
INLINE = re.compile(r"`((?:python -m )?graspaff [^`]+)`")
# placeholders and alternatives mark a template ("--data FILE", "[--seed S]", "dp|k2")
TEMPLATE = re.compile(r"[\[\]|…<>]|\b(?:FILE|DIR|DB|CSV|PATH|NAME|PAGE|OBJECT|PORT|HOST|UNIX|PNG|S|K|X|N|W|A|T)\b")


# cli.md shows these mistakes on purpose (what a typo gets)
DELIBERATE = ("biuld", "--netwrok", "k22", "is out of range;")   # quoted mistakes and their outputs


def documented_commands() -> list[tuple[str, str, bool]]:
    """``(page, command, whole)`` for every graspaff command in a fenced block (whole: a
    command to run as written) or in inline code (a mention: it may name a command alone)."""
    from graspaff.cli import EXAMPLES
    out = []
    for md in DOC_PAGES:
        text = md.read_text(encoding="utf-8")
        for lang, _title, body in blocks(text):
            for line in body.splitlines():
                line = line.strip().removeprefix("$ ")
                line = line.split("&& ")[-1].removeprefix(".venv/bin/")
                if line.startswith(("graspaff ", "python -m graspaff ")):
                    out.append((md.name, line, True))
        out += [(md.name, " ".join(m.split()), False) for m in INLINE.findall(text)
                if not any(d in m for d in DELIBERATE)]
    for name, text in EXAMPLES.items():
        out += [("graspaff.cli.EXAMPLES", line.strip(), True) for line in text.splitlines()]
    return out


def _subparser(argv: list[str]):
    from graspaff.cli import _parser
    parser, _ = _parser()
    sub = parser.subparsers[argv[0]]
    if argv[0] == "store" and len(argv) > 1:
        for a in sub._actions:
            if isinstance(a, argparse._SubParsersAction) and argv[1] in a.choices:
                return parser, a.choices[argv[1]]
    return parser, sub


def test_every_documented_command_uses_real_commands_and_options():
    """A page may show a template (``--data FILE``), but every command and every option it
    names exists; a concrete command also parses exactly as written."""
    from graspaff.cli import COMMANDS
    cmds = documented_commands()
    assert len(cmds) >= 40, len(cmds)
    bad = []
    for page, line, whole in cmds:
        try:
            argv = shlex.split(line.replace("python -m graspaff", "graspaff"), comments=True)[1:]
        except ValueError:
            bad.append(f"{page}: {line}: not shell words")
            continue
        globals_ = {"-q", "--quiet", "-v", "-vv", "--verbose", "--log-level", "--version", "--help", "-h"}
        while argv and argv[0].split("=")[0] in globals_:
            argv = argv[2:] if argv[0] == "--log-level" else argv[1:]
        if not argv or argv[0].startswith("-") or argv[0].isupper():
            continue          # "graspaff --help", "graspaff -q", "graspaff COMMAND --help"
        if argv[0] not in COMMANDS:
            bad.append(f"{page}: {line}: no command {argv[0]!r}")
            continue
        parser, sub = _subparser(argv)
        for tok in argv[1:]:
            for flag in tok.split("=")[0].split("/"):      # "--tcp/--udp": both
                if flag.startswith("-") and flag not in ("-", "--") and not re.fullmatch(r"-\d.*", flag) \
                        and flag not in sub._option_string_actions and flag not in globals_:
                    bad.append(f"{page}: {line}: {argv[0]} has no option {flag}")
        if whole and not TEMPLATE.search(line):
            try:
                _, extras = parser.parse_known_args(argv)
            except SystemExit:
                extras = ["(refused)"]
            if extras:
                bad.append(f"{page}: {line}: does not parse ({' '.join(extras)})")
    assert bad == [], "\n".join(bad)


def _numbers_near(text: str, phrase: str) -> list[str]:
    i = text.index(phrase)
    return re.findall(r"\d[\d ,.]*\d|\d", text[i:i + len(phrase)])


def test_the_tutorials_quoted_edge_probability_is_measured():
    """tutorial.md quotes P ≈ x for the outcome's two edges; the DP on its trials gives it."""
    pytest.importorskip("pgmpy")
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.learn.structure import learn_structure
    from graspaff.schema import parse_schema
    from graspaff.trials import read_trials_csv
    text = TUTORIAL.read_text(encoding="utf-8")
    files = {t: b for _lang, t, b in blocks(text) if t}
    quoted = float(re.search(r"both edges with P ≈ (\d\.\d+)", text).group(1))
    schema = parse_schema(files["mugs.toml"], source="mugs.toml")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "t.csv"
        csv.write_text(files["mug-trials.csv"], encoding="utf-8")
        ds = Dataset.from_trials(read_trials_csv(csv, schema), schema)
    res = learn_structure(ds, "dp", layering=True)
    g = schema.goal_index
    for name in ("size", "grip"):
        p = float(res.edges[schema.names.index(name)][g])
        assert round(p, 2) == quoted, (name, p, quoted)


def test_the_documented_mcmc_defaults_are_the_codes():
    from graspaff.compiler.settings import DEFAULT_SETTINGS as d
    text = " ".join((ROOT / "docs" / "method.md").read_text(encoding="utf-8").split())
    assert (f"graspaff runs {d.mcmc_chains} seeded chains of {d.mcmc_samples} kept samples each "
            f"after {d.mcmc_burn_in} burn-in") in text
    assert f"below {d.mcmc_tol}" in text
    assert f"holds {d.mcmc_max_samples:,} samples".replace(",", " ") in text


def _export(tmp_path, *extra) -> str:
    r = subprocess.run([sys.executable, "-m", "graspaff", "export-c", *extra], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "XDG_DATA_HOME": str(tmp_path / "xdg")})
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_the_embedded_pages_example_and_sizes_are_measured(tmp_path):
    """docs/embedded.md's console block is export-c's output on the shipped table (the
    flash lines when arm-none-eabi-gcc measures them), and its memory budget's numbers
    are the export's."""
    from graspaff.compiler.emit import c_toolchain as T
    page = (ROOT / "docs" / "embedded.md").read_text(encoding="utf-8")
    block = next(b for lang, _t, b in blocks(page) if lang == "console")
    shown = [x for x in block.splitlines() if not x.startswith("$ ")]
    out = _export(tmp_path, "--out", "firmware/graspaff").splitlines()
    out = [x for x in out if not x.startswith("table: ")]
    assert shown[:2] == out[:2]                 # what was written, and the schema digest
    data = int(re.search(r"(\d+) B of table data", out[0]).group(1))
    flat = " ".join(page.split())
    budget = re.search(r"\| ([\d ]+) B for all five networks; ([\d ]+) B for k2 alone \|", flat)
    assert int(budget.group(1).replace(" ", "")) == data
    k2 = _export(tmp_path, "--out", "k2", "--networks", "k2", "--no-measure")
    assert int(budget.group(2).replace(" ", "")) == int(re.search(r"(\d+) B of table data", k2).group(1))
    if T.arm() is None:
        pytest.skip("arm-none-eabi-gcc is not installed: the flash figures are the MCU's")
    assert shown == out
    total = int(re.search(r"all 5\s+(\d+) B", block).group(1))
    en = int(re.search(r"en\s+(\d+) B", block).group(1))
    stack = int(re.search(r"at most (\d+) B", block).group(1))
    assert f"| {stack} B in `grasp_handle_frame`" in flat
    assert f"the `en` network alone is {round(en / 1000)} KB of the {round(total / 1000)}" in flat
