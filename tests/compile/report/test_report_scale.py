"""``graspaff report`` works wherever ``graspaff build`` does (issue 20): the same network
choice and refusal, answers read over the compact axes, sections left out with a line.

The default run uses small schemas with the dense limits lowered (so any dense view or full
joint would fail); the 8–20-feature sweep on generated schemas is ``@pytest.mark.slow``.
"""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from graspaff.cli import main

from plan_schemas import generated

FAST = ["--ess-grid", "none", "--replicates", "0", "--no-figures", "-q"]

ACTION_FIRST = """
[schema]
name = "report-action-first"
[[variable]]
name = "gripper"
role = "action"
states = ["parallel", "suction", "soft"]
[[variable]]
name = "size"
role = "object"
states = ["small", "large"]
[[variable]]
name = "material"
role = "object"
states = ["wood", "metal", "foam"]
[[variable]]
name = "outcome"
role = "effect"
states = ["held", "dropped", "broken"]
[objects]
block = ["small", "wood"]
can = ["large", "metal"]
sponge = ["small", "foam"]
crate = ["large", "wood"]
"""
_OBJ = {"block": (0, 0), "can": (1, 1), "sponge": (0, 2), "crate": (1, 0)}


def _action_first(tmp_path: Path, n: int = 400) -> tuple[Path, Path]:
    rng = random.Random(5)
    rows = ["object,gripper,size,material,outcome"]
    names = list(_OBJ)
    for _ in range(n):
        o = names[rng.randrange(len(names))]
        s, m = _OBJ[o]
        g = rng.randrange(3)
        u = rng.random()
        held = 0.2 + 0.25 * g + 0.2 * (m == 2) - 0.1 * s
        out = 1 if u < held else (2 if u < held + 0.6 * (1 - held) else 3)
        rows.append(f"{o},{g + 1},{s + 1},{m + 1},{out}")
    (tmp_path / "s.toml").write_text(ACTION_FIRST)
    (tmp_path / "t.csv").write_text("\n".join(rows) + "\n")
    return tmp_path / "s.toml", tmp_path / "t.csv"


def _numbers(x, path=""):
    """Every number of a JSON document, by its path (to compare two reports)."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _numbers(v, f"{path}/{k}")
    elif isinstance(x, list):
        for k, v in enumerate(x):
            yield from _numbers(v, f"{path}/{k}")
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield path, float(x)


def test_compact_path_gives_the_dense_numbers_with_actions_declared_first(tmp_path, monkeypatch):
    """With every dense view and full joint forbidden, the report of a schema whose action
    comes before its objects completes, writes its BIF files, and gives the numbers of the
    unrestricted run (link strengths then come from family marginals)."""
    schema, data = _action_first(tmp_path)
    base = ["report", "--schema", str(schema), "--data", str(data), *FAST, "--chains", "2",
            "--samples", "400", "--max-samples", "400", "--burn-in", "100"]
    assert main([*base, "--out", str(tmp_path / "dense")]) == 0
    import graspaff.compiler.evaluate.linkstrength as ls
    import graspaff.compiler.infer.inference as inf
    monkeypatch.setattr(inf, "MAX_DENSE_CELLS", 2)       # any *_table view would refuse
    monkeypatch.setattr(ls, "JOINT_CELLS", 1)            # no full joint either
    assert main([*base, "--out", str(tmp_path / "compact")]) == 0
    a = dict(_numbers(json.loads((tmp_path / "dense" / "report.json").read_text())))
    b = dict(_numbers(json.loads((tmp_path / "compact" / "report.json").read_text())))
    assert a.keys() == b.keys() and a
    bad = [k for k in a if not (a[k] == b[k] or (a[k] != a[k] and b[k] != b[k])
                                or abs(a[k] - b[k]) <= 1e-12 * max(1.0, abs(a[k])))]
    assert not bad, bad[:5]
    for stem in ("dp", "dpmcmc", "k2", "en"):
        assert (tmp_path / "compact" / "networks" / f"{stem}.bif").read_text().startswith("network")
    md = (tmp_path / "compact" / "report.md").read_text()
    assert "gripper" in md and "## Left out" not in md


def test_networks_left_out_skip_their_sections_with_a_line(tmp_path, capsys):
    """--networks as build's: the report evaluates those only, and each section that
    compares DP, EN and K2 says in one line that it is left out and what brings it back."""
    schema, data = _action_first(tmp_path)
    out = tmp_path / "r"
    assert main(["report", "--schema", str(schema), "--data", str(data), "--out", str(out),
                 "--networks", "dp,k2", "--ess-grid", "2", "--replicates", "0",
                 "--no-figures", "-q"]) == 0
    md = (out / "report.md").read_text()
    left = md.split("## Left out", 1)[1].split("\n## ", 1)[0]
    lines = [x for x in left.splitlines() if x.startswith("- ")]
    assert len(lines) == 2
    assert lines[0].startswith("- sensitivity") and lines[1].startswith("- robustness")
    assert all("EN is not evaluated" in x and "--networks with dp, en, k2" in x for x in lines)
    assert sorted(p.name for p in (out / "networks").iterdir()) == [
        "dp.bif", "dp.xmlbif", "k2.bif", "k2.xmlbif"]
    table4 = md.split("### Table 4", 1)[1].split("###", 1)[0]
    assert "| DP | K2 |" in table4 and "EN" not in table4.split("\n\n")[2]
    assert "## Sensitivity" not in md


def test_report_refuses_what_build_refuses_with_the_same_line(tmp_path, capsys):
    """8 object features: build's default refuses EN before learning; the report's default
    refuses with the same line (after its command's name), and its plan says so too."""
    toml, csv = generated(8, 0, trials=300)
    (tmp_path / "s.toml").write_text(toml)
    (tmp_path / "t.csv").write_text(csv)
    src = ["--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv")]
    assert main(["build", *src, "--table", str(tmp_path / "t.msgpack"), "--plan"]) == 0
    build_line = capsys.readouterr().out.strip().splitlines()[-1]
    assert build_line.startswith("build refused before learning: network en")
    assert main(["report", *src, "--out", str(tmp_path / "r"), "--plan", *FAST]) == 0
    plan_out = capsys.readouterr().out.strip().splitlines()
    assert plan_out[-1] == build_line.replace("build refused", "report refused", 1)
    assert not any("dense view" in x for x in plan_out)
    assert main(["report", *src, "--out", str(tmp_path / "r"), *FAST]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drop en (--networks dp,dpmcmc,k2,bma)" in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("args, says", [
    (["--networks", "dp,xx"], "unknown network 'xx'; allowed: dp, dpmcmc, k2, en, bma"),
    (["--networks", "dp,dp"], "a network is listed twice: dp, dp"),
    (["--networks", ","], "--networks: no network given"),
    (["--networks", "dp,k2", "--default", "3"], "--default 3: allowed 1..2"),
    (["--networks", "dp,k2", "--default", "en"], "default network 'en' is not among"),
])
def test_bad_networks_are_one_line(tmp_path, capsys, args, says):
    schema, data = _action_first(tmp_path, n=40)
    assert main(["report", "--schema", str(schema), "--data", str(data), "--out",
                 str(tmp_path / "r"), *args, *FAST]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "r").exists()


def _advice(line: str) -> list[str]:
    import re
    m = re.search(r"\(--networks ([\w,]+)(?: --default (\w+))?\)", line)
    return (["--networks", m.group(1)] + (["--default", m.group(2)] if m.group(2) else [])
            if m else [])


@pytest.mark.slow
@pytest.mark.timeout(1800)          # wall time: ~30 s of CPU each, far more on a loaded machine
@pytest.mark.parametrize("features", [8, 10, 12, 16, 20])
def test_report_runs_wherever_build_does(tmp_path, capsys, features):
    """Generated schemas (3–6 states, 3 000 trials): the report with build's advice
    completes and writes every learned network's BIF file."""
    toml, csv = generated(features, 1)
    (tmp_path / "s.toml").write_text(toml)
    (tmp_path / "t.csv").write_text(csv)
    src = ["--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv")]
    main(["build", *src, "--table", str(tmp_path / "t.msgpack"), "--plan", "--no-protocol"])
    extra = _advice(capsys.readouterr().out.strip().splitlines()[-1])
    out = tmp_path / "r"
    assert main(["report", *src, "--out", str(out), *extra, *FAST]) == 0
    nets = (extra[1] if extra else "dp,dpmcmc,k2,en,bma").split(",")
    for n in nets:
        if n != "bma":
            text = (out / "networks" / f"{n}.bif").read_text()
            assert text.startswith("network") and "stability" in text
    facts = json.loads((out / "report.json").read_text())
    assert np.isfinite(list(facts["median_kl"].values())).all()


def test_a_view_reads_what_the_dense_table_holds():
    """Ints and slices over any subset of the domain axes, on and off the compact axes."""
    from graspaff.compiler.infer.inference import Compact
    from graspaff.compiler.infer.views import View
    rng = np.random.default_rng(0)
    comp = Compact((1, 3), rng.random((3, 5, 2)), 4)
    ext = (4, 3, 6, 5)
    view, dense = View(comp, ext), np.asarray(comp.dense(ext))
    assert view.shape == dense.shape
    for idx in [(0, 1, 2, 3), (1, slice(0, 2), 2, slice(0, 4)), (3,), (slice(None), 2),
                (2, 1, slice(1, 3)), (), (-1, -1)]:
        got, want = view[idx], dense[idx]
        assert got.shape == want.shape and np.array_equal(got, want), idx
    with pytest.raises(IndexError):
        view[4, 0]


def test_influential_actions_over_a_view_is_the_dense_answer():
    """An action variable the goal does not depend on is never influential; one it depends
    on is, exactly as over the dense table."""
    from graspaff.compiler.infer.affordances import influential_actions
    from graspaff.compiler.infer.inference import stability_table
    from graspaff.compiler.infer.views import stability_view
    from graspaff.compiler.learn.params import fit_network
    from report_schemas import pour_data
    d = pour_data()
    s = d.schema
    g = s.goal_index
    for goal_parents in [(s.index("material"), s.index("tilt")),
                         (s.index("fill"), s.index("tilt"), s.index("speed"), s.index("hand")),
                         ()]:
        pa = [()] * s.n
        pa[g] = tuple(sorted(goal_parents))
        net = fit_network(d, pa, name="x", method="dp")
        want = influential_actions(stability_table(net), s)
        assert influential_actions(stability_view(net), s) == want
        assert set(want) <= set(goal_parents)
