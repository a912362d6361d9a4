"""The report's honesty checks: verdicts against the thesis's own answers, calibration with
the true distribution, sensitivity, and a four-variable schema whose networks all tie.
(Figures and the reports of other schemas: ``test_report_figures.py``.)"""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspaff.cli import main
from report_checks import checked_figures  # noqa: F401 (a fixture)
from graspaff.compiler.report.findings import (FAILS, HOLDS, NOT_COMPARABLE, THESIS_PDA,
                                               THESIS_PEA, findings_rows, is_thesis_schema)


def _aff(pea_best, pda_best, n=8, uniform=False):
    return {"pea_best": pea_best, "pda_best": pda_best, "pda_uniform": uniform,
            "pea": np.zeros(n), "pda": np.zeros(n)}


def _facts(schema, reference):
    """Hand-made facts with every field findings_rows reads (the verdicts depend on them)."""
    three = ("DP", "EN", "K2")
    aff = [(o.name, _aff([0], [0])) for o in schema.catalog]
    t12 = {"n": 5, "mean": 0.01, "std": 0.1, "mean_pea": 0.3, "n_pea": 5, "baseline": 0.25}
    return {"median_kl": {"DP": 1.0, "EN": 2.0, "K2": 3.0}, "friedman_three": (9.0, 0.01),
            "table5_three": {"DP": (10, 0), "EN": (4, 0), "K2": (2, 0)},
            "uniform_share": {"DP": 0.3, "EN": 0.7, "K2": 0.05},
            "edges": {"DP": 4, "EN": 6, "K2": 2}, "goal_parents": {"K2": ["height", "grasp"]},
            "table7": {"brush": {"stable": (0.2, 0.1), "unstable": (0.3, 0.2), "lost": (0.5, 0.1)},
                       "pump": {"stable": (0.8, 0.0), "unstable": (0.1, 0.03), "lost": (0.1, 0.03)}},
            "reference": reference,
            "table12": {(m, s): dict(t12, std=0.2 if s == "all" else 0.05)
                        for m in three for s in ("all", "cv")},
            "aff_all": {m: aff for m in three}, "aff_cv": {m: aff for m in three}}


def _ref(pda, pea):
    return {"pda_tied": [pda], "pea_tied": [pea], "pda_prob": 0.3, "pea_prob": 0.3}


def test_a_thesis_no_that_we_do_not_reproduce_is_marked_not_holding(schema):
    """EN, softball: the thesis's PDA and PEA pick the large power grasp (0.2072 vs 0.2055),
    not the large precision grasp the softball was tailored for. Ours picking the tailored
    grasp must not hold; ours picking the thesis's grasp must."""
    tailored = {(m, o): _ref(g, g) for (m, o), (g, _) in THESIS_PDA.items()}
    tailored[("EN", "softball")] = _ref("large-precision", "large-precision")
    rows = {r["id"]: r for r in findings_rows(_facts(schema, tailored), schema)}
    for which in ("pda", "pea"):
        r = rows[f"{which}_EN_softball"]
        assert r["status"] == FAILS and not r["holds"], r
        assert "large power" in r["reason"] and "large precision" in r["here"]
    agree = dict(tailored)
    agree[("EN", "softball")] = _ref("large-power", "large-power")
    rows = {r["id"]: r for r in findings_rows(_facts(schema, agree), schema)}
    assert rows["pda_EN_softball"]["status"] == HOLDS and rows["pea_EN_softball"]["status"] == HOLDS


def test_no_holds_from_the_wrong_reference(schema):
    """Every reference-object verdict holds exactly when ours equals the thesis's grasp —
    whatever the tailored grasp is — for every object, network and method."""
    grasps = schema.variable("grasp").state_names
    rng = np.random.default_rng(0)
    for _ in range(20):
        ref = {k: _ref(grasps[rng.integers(4)], grasps[rng.integers(4)]) for k in THESIS_PDA}
        rows = {r["id"]: r for r in findings_rows(_facts(schema, ref), schema)}
        for which, table in (("pda", THESIS_PDA), ("pea", THESIS_PEA)):
            for (m, o), (g, _) in table.items():
                want = HOLDS if ref[(m, o)][f"{which}_tied"][0] == g else FAILS
                assert rows[f"{which}_{m}_{o}"]["status"] == want
    # Table 12 is compared with the thesis's own rows: a mean far from zero does not hold
    f = _facts(schema, {})
    f["table12"][("DP", "all")] = dict(f["table12"][("DP", "all")], mean=-0.159)
    rows = {r["id"]: r for r in findings_rows(f, schema)}
    assert rows["table12_DP_all"]["status"] == FAILS
    assert rows["table12_EN_all"]["status"] == HOLDS
    assert rows["pda_DP_marker"]["status"] == NOT_COMPARABLE  # no reference computed
    assert rows["uncertainty"]["status"] == NOT_COMPARABLE and rows["uncertainty"]["reason"]


def test_thesis_schema_is_recognised_by_digest(schema):
    from graspaff.schema import parse_schema
    from report_schemas import pour_data
    assert is_thesis_schema(schema)
    assert not is_thesis_schema(pour_data(40).schema)
    text = schema.source_text if hasattr(schema, "source_text") else None
    if text is None:
        from graspaff.schema import default_schema_path
        text = default_schema_path().read_text()
    # the same variables under another goal state are another schema
    assert not is_thesis_schema(parse_schema(text.replace('state = "stable"', 'state = "unstable"')))


@pytest.fixture(scope="module")
def bundled_report(tmp_path_factory, bundled_csv):
    out = tmp_path_factory.mktemp("honest")
    assert main(["report", "--out", str(out), "--quiet", "--no-figures", "--samples", "400",
                 "--burn-in", "100", "--ess-grid", "5,8,10,75.8", "--replicates", "0"]) == 0
    return out


def test_bundled_report_is_honest_about_the_data(bundled_report):
    md = (bundled_report / "report.md").read_text()
    head = md.split("## Headline")[0]
    assert "simulated" in head and "recovery check" in head and "not that the thesis's" in head
    # the row the old report got wrong
    row = next(l for l in md.splitlines() if l.startswith("| softball (EN, PDA)"))
    assert "**does not hold**" in row and "large power" in row
    facts = json.loads((bundled_report / "report.json").read_text())
    assert facts["simulated"] is True
    t12 = next(h for h in facts["holds"] if h["id"] == "table12_DP_all")
    assert t12["status"] == "does not hold"
    assert facts["learning_settings"]["layering"] is True


def test_sensitivity_shows_the_knife_edge_and_both_protocols(bundled_report):
    facts = json.loads((bundled_report / "report.json").read_text())
    pts = facts["sensitivity"]["points"]
    # at ESS <= 8 DP finds only rigidity and texture, as K2; from 10 on the true four parents
    assert pts["8/once"]["dp_parents"] == ["rigidity", "texture"] == pts["8/once"]["k2_parents"]
    assert pts["10/once"]["dp_parents"] == ["height", "rigidity", "texture", "grasp"]
    assert pts["8/once"]["friedman"][1] > 0.05 > pts["10/once"]["friedman"][1]
    assert pts["10/relearn"]["friedman"][1] > 0.05        # re-learning per fold loses it
    summ = facts["sensitivity"]["findings"]
    assert summ["kl_dp_best"]["kind"] == "fragile"
    assert summ["table7_brush"]["kind"] == "robust"
    md = (bundled_report / "report.md").read_text()
    headline = md.split("## Headline")[1].split("## Structures")[0]
    assert "**Robust**" in headline and "Hang on the setting" in headline
    assert "structure re-learned per fold: p = " in headline and "structure once (thesis): p = " in headline


def test_calibration_against_uniform_and_truth(bundled_report):
    cal = json.loads((bundled_report / "report.json").read_text())["calibration"]
    assert set(cal) == {"DP", "DP+MCMC", "K2", "EN", "BMA", "uniform", "true distribution"}
    truth = cal["true distribution"]
    for m, c in cal.items():
        if m != "true distribution":
            assert truth["log_loss"] < c["log_loss"] and truth["brier"] < c["brier"], m
    assert cal["uniform"]["log_loss"] == pytest.approx(np.log2(3))
    assert cal["uniform"]["brier"] == pytest.approx(2 / 3)


def test_calibration_numbers_by_brute_force(schema):
    """Log loss and Brier from the folds equal a per-trial loop over the held-out rows, and
    on freshly simulated trials the true distribution scores best."""
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.evaluate.loo import calibration, loo, truth_predictor, uniform_predictor
    from graspaff.compiler.learn.params import fit_network
    from graspaff.simulate import grasp_ground_truth, simulate_trials
    truth = grasp_ground_truth(schema)
    data = Dataset.from_trials(simulate_trials(schema, seed=7, n_trials=600), schema)
    pa = [()] * schema.n
    pa[schema.goal_index] = tuple(schema.index(p) for p in ("rigidity", "texture", "grasp"))
    models = {"net": fit_network(data, pa, name="net", method="dp")}
    cv = loo(data, models)
    tp = truth_predictor(schema, truth)
    cal = calibration(cv, {"net": lambda fr: fr.q["net"], "uniform": uniform_predictor, "truth": tp})
    # brute force: every held-out row, its fold prediction for its own features and action
    acards = [schema.cards[v] for v in schema.action_vars]
    ll = br = 0.0
    for fr in cv.folds:
        rows = [i for i, o in enumerate(data.objects) if o == fr.object]
        for i in rows:
            v = data.values[i]
            a = int(np.ravel_multi_index(tuple(v[j] for j in schema.action_vars), acards))
            q = fr.q["net"][list(fr.actions).index(a)]
            y = v[schema.goal_index]
            ll -= np.log2(q[y])
            br += sum((q[s] - (s == y)) ** 2 for s in range(len(q)))
    assert cal["net"]["log_loss"] == pytest.approx(ll / data.n_rows, rel=1e-12)
    assert cal["net"]["brier"] == pytest.approx(br / data.n_rows, rel=1e-12)
    assert cal["truth"]["log_loss"] < cal["net"]["log_loss"] < cal["uniform"]["log_loss"]
    assert cal["truth"]["brier"] < cal["net"]["brier"] < cal["uniform"]["brier"]
    pred, obs, w = cal["net"]["reliability"]
    assert w.sum() == data.n_rows * 3


def test_thesis_tables_10_and_11_side_by_side(schema):
    from graspaff.compiler.report.thesis_tables import (THESIS_TABLE10, THESIS_TABLE11,
                                                        compare_rows, thesis_cell_names)
    assert len(THESIS_TABLE10) == len(THESIS_TABLE11) == 21
    assert THESIS_TABLE10["softball"][("EN", "pda")] == ("3,2", 0.2073)
    assert thesis_cell_names(schema, "1,1;3,2") == "large-power / rotate; large-precision / up-down"
    g, p = schema.index("grasp"), schema.index("probe")

    def aff(best, keep):
        n = int(np.prod([schema.cards[v] for v in keep]))
        return {"keep": keep, "pea_best": best, "pda_best": best, "pea": np.zeros(n), "pda": np.zeros(n)}
    # DP over grasps only: the large power grasp (index 0) for every object
    f = {"aff_all": {"DP": [(o, aff([0], (g,))) for o in THESIS_TABLE10],
                     "EN": [(o, aff(list(range(8)), (g, p))) for o in THESIS_TABLE10]}}
    rows, counts = compare_rows(f, schema, "all")
    want_dp_pea = sum(1 for c in THESIS_TABLE10.values() if c[("DP", "pea")][0] == "1")
    assert counts[("DP", "pea")] == [want_dp_pea, 21]
    # an all-tied EN cell agrees with no thesis cell of Table 10 (none of which is ALL) ...
    assert counts[("EN", "pda")] == [0, 21]
    # ... but with every ALL cell of Table 11
    f["aff_cv"] = f["aff_all"]
    _, counts = compare_rows(f, schema, "cv")
    assert counts[("EN", "pda")][0] == sum(1 for c in THESIS_TABLE11.values() if c[("EN", "pda")][0] == "ALL")


def test_four_variable_schema_report_is_reviewable(tmp_path, checked_figures):
    """One feature, two actions, one effect, with no dependence: every network predicts
    alike, so the KLs tie — the Friedman p is "undefined (all tied)", never nan."""
    from graspaff.compiler.report.assemble import build_report
    from graspaff.compiler.report.robustness import RobustnessPlan
    from helpers import dataset_from, schema_from
    from report_checks import assert_reviewable
    objs = {"a": ["small"], "b": ["small"], "c": ["big"], "d": ["big"]}
    sch = schema_from("tiny", [("size", "object", ["small", "big"]), ("grip", "action", ["soft", "firm"]),
                               ("speed", "action", ["slow", "fast"]), ("held", "effect", ["yes", "no"])],
                      goal="held", state="yes", weights={"yes": 1, "no": -1}, objects=objs)
    names = list(objs)
    rows, who = [], []
    for k, o in enumerate(names):
        for g in range(2):
            for sp in range(2):
                for rep in range(4):
                    rows.append([sch.catalog_object(o).features[0], g, sp, rep % 2])
                    who.append(o)
    data = dataset_from(sch, np.array(rows), who)
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    ctx = build_report(data, tmp_path, data_label="tiny", samples=200, burn_in=20,
                       settings=DEFAULT_SETTINGS.replace(mcmc_max_samples=400),
                       sensitivity_grid=(2.0, 10.0),
                       robustness=RobustnessPlan(replicates=1, structure_ess=(10.0,), param_ess=(None,)))
    md = assert_reviewable(tmp_path)
    assert "(thesis)" not in md and "thesis median" not in md
    p = ctx.facts["friedman_three"][1]
    assert p != p and "p = undefined (all tied)" in md      # every network predicts alike
    assert len(checked_figures) == 12
