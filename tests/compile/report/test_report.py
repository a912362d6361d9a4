"""`graspaff report` end to end on the bundled trials: files, tables, exports, determinism."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from graspaff.cli import main


def listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))

FAST = ["--samples", "400", "--burn-in", "100", "--seed", "3", "--ess-grid", "8,10", "--replicates", "1"]


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, bundled_csv):
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--data", str(bundled_csv), "--out", str(out), *FAST]) == 0
    return out


def test_files_written(report_dir):
    files = set(listing(report_dir))
    for name in ("report.md", "report.json", "networks/dp.bif", "networks/dp.xmlbif",
                 "networks/dpmcmc.bif", "networks/k2.xmlbif", "networks/en.bif",
                 "networks/bma/weights.json", "networks/bma/member_00.bif",
                 "figures/fig13a_edges_dp.png", "figures/fig13b_edges_dp_observational.png",
                 "figures/fig14_inference_dp.png", "figures/fig15_inference_k2.png",
                 "figures/fig16_inference_en.png", "figures/fig17_affordances_dp.png",
                 "figures/fig18_affordances_en.png"):
        assert name in files, name
    assert not [f for f in files if f.endswith(".tmp")]
    for f in files:
        if f.endswith(".png"):
            assert (report_dir / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_has_the_thesis_tables(report_dir, schema):
    md = (report_dir / "report.md").read_text()
    for heading in ("## Structures (4.3)", "## Link strengths and uncertainty reduction (4.4)",
                    "### Table 4: KL divergences", "### Table 5: ranking", "Friedman test",
                    "### Table 7:", "### Table 8:", "### Table 9:", "### Table 10:",
                    "### Table 11:", "### Table 12:", "## Does it hold?"):
        assert heading in md, heading
    # Table 4 has a row per catalog object with its 1-based features
    for obj in schema.catalog:
        feats = " | ".join(str(c + 1) for c in obj.features)
        assert re.search(rf"^\| {obj.name} \| {re.escape(feats)} \|", md, re.M), obj.name
    # every figure the report links exists
    for link in re.findall(r"\]\((figures/[^)]+)\)", md):
        assert (report_dir / link).is_file(), link
    holds = md.split("## Does it hold?")[1].split("## Sensitivity")[0]
    facts = json.loads((report_dir / "report.json").read_text())
    # one table row per verdict, and the printed count is the rows' count
    n = {st: sum(1 for h in facts["holds"] if h["status"] == st)
         for st in ("holds", "does not hold", "not comparable")}
    assert holds.count("| **holds** |") == n["holds"] and holds.count("| **does not hold** |") == n["does not hold"]
    # ... and the holds split: fixed in advance by the simulator, else robust / fragile over
    # the robustness grid (read back from report.json, not from the code that wrote it)
    fixed = set(facts.get("fixed_in_advance") or {})
    kinds = {k: v["kind"] for k, v in facts["robustness"]["findings"].items()}
    held = [h["id"] for h in facts["holds"] if h["status"] == "holds"]
    nf = sum(i in fixed for i in held)
    nr = sum(i not in fixed and kinds.get(i) == "robust" for i in held)
    ng = sum(i not in fixed and kinds.get(i) in ("fragile", "never") for i in held)
    assert nf >= 1 and nf + nr + ng <= n["holds"]
    assert (f"**{n['holds']} hold ({nr} robust (at every robustness setting), {ng} fragile (at "
            f"some settings only), {nf} fixed in advance by the simulator") in holds
    assert f"{n['does not hold']} do not hold, {n['not comparable']} not comparable.**" in holds
    assert sum(n.values()) == len(facts["holds"]) >= 30


def test_json_numbers_are_consistent(report_dir, schema, bundled_csv):
    facts = json.loads((report_dir / "report.json").read_text())
    kl = facts["kl"]
    assert sorted(kl) == sorted(o.name for o in schema.catalog)
    for m in ("DP", "DP+MCMC", "K2", "EN", "BMA"):
        assert facts["median_kl"][m] == pytest.approx(np.median([kl[o][m] for o in kl]))
    # K2 is the sparsest, EN has the engineered six parents of stability
    assert facts["goal_parents"]["EN"] == list(schema.engineered_parents()["stability"])
    assert facts["edges"]["K2"] < facts["edges"]["DP"] < facts["edges"]["EN"]
    # Friedman (tie-aware, by hand) and Table 5 recomputed from the per-object KLs
    from report_checks import tie_aware_friedman
    three = ("DP", "EN", "K2")
    ref = tie_aware_friedman([[kl[o][m] for m in three] for o in sorted(kl)])
    assert facts["friedman_three"] == pytest.approx(list(ref), rel=1e-9)
    for k, m in enumerate(three):
        strict = sum(1 for o in kl if all(kl[o][m] < kl[o][x] - 1e-9 for x in three if x != m))
        assert facts["table5_three"][m][0] == strict, m
    verdict = {h["id"]: h["status"] for h in facts["holds"]}
    med = facts["median_kl"]
    assert verdict["kl_dp_best"] == ("holds" if med["DP"] < min(med["EN"], med["K2"]) else "does not hold")
    assert verdict["friedman"] == ("holds" if ref[1] < 0.05 else "does not hold")


def test_exports_open_in_pgmpy_and_match_the_network(report_dir, schema, bundled_csv):
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.learn.params import fit_network
    from graspaff.compiler.pgmpy_adapter import cpt_from_pgmpy, read_bif, read_xmlbif
    data = load_dataset(bundled_csv, schema)
    facts = json.loads((report_dir / "report.json").read_text())
    pa = [()] * schema.n
    pa[schema.goal_index] = tuple(schema.index(n) for n in facts["goal_parents"]["DP"])
    net = fit_network(data, pa, name="DP", method="dp")
    for reader, ext in ((read_bif, "bif"), (read_xmlbif, "xmlbif")):
        model = reader((report_dir / "networks" / f"dp.{ext}").read_text())
        assert set(model.nodes()) == set(schema.names)
        for i in range(schema.n):
            np.testing.assert_allclose(cpt_from_pgmpy(model, schema, i, net.parents[i]),
                                       net.cpts[i], rtol=0, atol=1e-9)


def test_deterministic_without_figures(report_dir, tmp_path, bundled_csv):
    out = tmp_path / "again"
    assert main(["report", "--data", str(bundled_csv), "--out", str(out), "--quiet",
                 "--no-figures", *FAST]) == 0
    for name in ("report.json", "networks/dp.bif", "networks/en.xmlbif",
                 "networks/bma/weights.json", "networks/bma/member_00.xmlbif"):
        assert (out / name).read_bytes() == (report_dir / name).read_bytes(), name

    def text(p):  # the report without its figure links
        return [l for l in (p / "report.md").read_text().splitlines() if l and not l.startswith("![")]
    assert text(out) == text(report_dir)
    assert not (out / "figures").exists()


def test_user_errors_are_one_line_and_write_nothing(tmp_path, capsys, schema, bundled_csv):
    one = tmp_path / "one.csv"
    lines = bundled_csv.read_text().splitlines()
    one.write_text("\n".join([lines[0]] + [l for l in lines[1:] if ",pump," in l]) + "\n")
    out = tmp_path / "out"
    assert main(["report", "--data", str(one), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "at least two named objects" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["report", "--data", str(tmp_path / "missing.csv"), "--out", str(out)]) == 2
    assert not out.exists()


def test_other_schema_runs_without_thesis_specific_parts(tmp_path):
    """A schema with three action variables, two effects and no grasp: the thesis-specific
    tables (7, reference grasps) are left out, the rest is computed."""
    from graspaff.compiler.report.assemble import build_report
    from graspaff.schema import parse_schema
    from helpers import dataset_from
    from test_inference import TWO_EFFECTS
    sch = parse_schema(TWO_EFFECTS + "\n[objects]\nsmall = [1]\nmid = [2]\nbig = [3]\n")
    rng = np.random.default_rng(3)
    n = 300
    obj = rng.integers(3, size=n)
    vals = np.stack([obj, rng.integers(2, size=n), rng.integers(3, size=n),
                     rng.integers(2, size=n), (obj + rng.integers(2, size=n)) % 2], axis=1)
    d = dataset_from(sch, vals, tuple(["small", "mid", "big"][o] for o in obj))
    from graspaff.compiler.report.robustness import RobustnessPlan
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    ctx = build_report(d, tmp_path, data_label="synthetic", samples=200, burn_in=20, figures=False,
                       settings=DEFAULT_SETTINGS.replace(mcmc_max_samples=400),
                       sensitivity_grid=(2.0, 10.0),
                       robustness=RobustnessPlan(replicates=1, structure_ess=(10.0,), param_ess=(None,)))
    md = (tmp_path / "report.md").read_text()
    assert "### Table 4" in md and "### Table 10" in md and "### Table 7" not in md
    assert ctx.facts["holds"] == [] and "## Does it hold?" not in md
    assert len(ctx.cv.folds) == 3


# --- what a reviewer sees (issue: every table renders, every verdict survives) -------------

def test_every_table_renders_with_its_cells_and_every_figure_resolves(report_dir):
    from report_checks import images, table_after, tables
    md = (report_dir / "report.md").read_text()
    found = tables(md)                      # asserts cell counts per source row and rendered row
    assert len(found) >= 20
    for t in found:
        for line in t["source"]:
            # no cell holds a bare pipe: every | inside a cell is escaped
            assert line.count("|") - line.count("\\|") == len(t["head"]) + 1, line
    srcs = images(md)
    assert len(srcs) == md.count("![") and srcs
    for src in srcs:
        assert (report_dir / src).is_file(), src
    # the four Table-12 "near zero" rows keep their verdict in the verdict column
    holds = table_after(md, "## Does it hold?")
    col = holds["head"].index("verdict")
    facts = json.loads((report_dir / "report.json").read_text())
    mark = {"holds": "**holds**", "does not hold": "**does not hold**", "not comparable": "not comparable"}
    assert len(holds["rows"]) == len(facts["holds"])
    for row, h in zip(holds["rows"], facts["holds"]):
        assert row[0] == h["finding"] and row[col] == mark[h["status"]], (row, h)
    near = [r for r in holds["rows"] if "near zero" in r[0]]
    assert len(near) == 4 and all("|mean|" in r[0] for r in near)


def test_sensitivity_symbols_sit_in_their_ess_columns(report_dir):
    from report_checks import table_after
    md = (report_dir / "report.md").read_text()
    facts = json.loads((report_dir / "report.json").read_text())
    sens = facts["sensitivity"]
    t = table_after(md, "Per thesis finding, protocol and structure ESS")
    grid = [f"{e:g}" for e in sens["grid"]]
    assert t["head"] == ["finding", "protocol", *grid]
    sym = {"holds": "✓", "does not hold": "✗", "not comparable": "–"}
    text = {h["finding"]: h["id"] for h in facts["holds"]}
    proto = {"structure once (thesis)": "once", "structure re-learned per fold": "relearn"}
    assert len(t["rows"]) == 2 * len(sens["findings"])
    for row in t["rows"]:
        fid, p = text[row[0]], proto[row[1]]
        for e, cell in zip(grid, row[2:]):
            assert cell == sym[sens["points"][f"{e}/{p}"]["status"][fid]], (row[0], e, p)


def test_every_finding_carries_its_share_over_seeds_ess_protocol(report_dir):
    from report_checks import table_after
    md = (report_dir / "report.md").read_text()
    facts = json.loads((report_dir / "report.json").read_text())
    rob = facts["robustness"]
    plan = rob["plan"]
    n = (plan["replicates"] + 1) * len(plan["structure_ess"]) * len(plan["param_ess"]) * len(plan["protocols"])
    assert plan["replicates"] >= 1 and n >= 8
    holds = table_after(md, "## Does it hold?")
    col = holds["head"].index("holds at (seeds × ESS × protocol)")
    for row, h in zip(holds["rows"], facts["holds"]):
        s = rob["findings"][h["id"]]
        assert s["points"] == n
        if s["comparable"]:
            assert row[col] == f"{s['holds']}/{s['comparable']} ({100 * s['share']:.0f} %)"
    # an EN-only finding cannot vary with the structure ESS; an all-data one not with the protocol
    en = rob["findings"]["pda_EN_marker"]["knobs"]
    assert en["structure ESS"] == "cannot vary" and en["protocol"] == "cannot vary"
    assert rob["findings"]["table7_brush"]["knobs"]["protocol"] == "cannot vary"
    assert rob["findings"]["kl_dp_best"]["knobs"]["structure ESS"] != "cannot vary"
    t = table_after(md, "## Robustness")
    assert len(t["rows"]) == len(rob["findings"])
    row = next(r for r in t["rows"] if r[0].startswith("marker (EN, PDA)"))
    assert row[t["head"].index("by structure ESS")] == "cannot vary"


def test_simulator_fixed_findings_and_units_are_said(report_dir):
    md = (report_dir / "report.md").read_text()
    assert "Nothing was tuned to match" not in md
    assert "fixed in advance by the simulator" in md
    from report_checks import table_after
    holds = table_after(md, "## Does it hold?")
    col = holds["head"].index("fixed in advance")
    fixed = {r[0]: r[col] for r in holds["rows"]}
    assert fixed["marker (EN, PDA): recommended grasp (6.3.1, Fig. 17/18)"].startswith("yes")
    assert fixed["K2 gives the sparsest network (4.3.2)"] == "no"
    assert "in **bits**" in md and "nats" in md
    from graspaff.schema import default_schema
    assert f"schema sha256 {default_schema().sha256()[:12]}" in md


def test_friedman_p_is_the_tie_aware_one_and_never_nan():
    from report_checks import tie_aware_friedman
    from graspaff.compiler.evaluate.loo import friedman
    rng = np.random.default_rng(5)
    kl = np.round(rng.random((21, 3)) * 4, 1)
    kl[:6, 2] = kl[:6, 1]                               # ties...
    noisy = kl.copy()
    noisy[:6, 2] += rng.choice([-1, 1], 6) * 1e-15      # ...broken by float noise
    ref = tie_aware_friedman(kl)
    assert friedman(noisy) == pytest.approx(ref, rel=1e-12)
    assert friedman(kl) == pytest.approx(ref, rel=1e-12)
    st, p = friedman(np.ones((5, 3)) + rng.random((5, 1)) * 1e-12)
    assert p != p and st != st                          # all tied: undefined, printed as such
    from graspaff.compiler.report.render.markdown_table import p_text
    assert p_text(p) == "undefined (all tied)" and p_text(0.01234) == "0.01234"


def test_report_pea_equals_the_shipped_table(report_dir):
    """The report's PEA (with the prior the build ships) is the shipped table's, entry by entry."""
    from importlib import resources
    from graspaff.runtime.table.lookup import load_table
    facts = json.loads((report_dir / "report.json").read_text())
    path = resources.files("graspaff.tables") / "grasp.msgpack"
    table = load_table(str(path))
    from graspaff.compiler.infer.unknowns import resolve_pea_prior
    from graspaff.schema import default_schema
    assert facts["pea_prior"] == resolve_pea_prior(default_schema()) == "uniform"
    for m, net in (("DP", "dp"), ("K2", "k2"), ("EN", "en")):
        for obj, ours in facts["pea"][m].items():
            shipped = table.pea_probs(obj, net)
            assert np.allclose(ours, shipped, atol=2.0 / table.scale, rtol=0), (m, obj)


def test_html_is_self_contained(report_dir):
    page = (report_dir / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "<table>" in page
    assert 'src="figures/' not in page and page.count('src="data:image/png;base64,') >= 10
    assert "http://" not in page and "https://" not in page and "<link" not in page
    assert "\\|" not in page.split("<body>")[1]          # escapes rendered, not shown
