"""The report's figures and the reports of other schemas: readable text at A4 (no text under
8 pt, no overlapping titles, no legend over the data), a non-grasp schema in its own words,
catalogs of 2 to 40 objects, generated schemas (``-m slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from report_checks import checked_figures  # noqa: F401 (a fixture)


def test_non_grasp_schema_report_speaks_its_own_language(tmp_path, checked_figures):
    """3 actions, 4 effects, goal 'flow': no 'stability', no thesis, full variable names,
    figures with readable text and no overlapping titles."""
    from graspaff.compiler.report.assemble import build_report
    from report_schemas import pour_data
    data = pour_data()
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    from graspaff.compiler.report.robustness import RobustnessPlan
    from report_checks import assert_reviewable
    ctx = build_report(data, tmp_path, data_label="pour", samples=300, burn_in=50,
                       settings=DEFAULT_SETTINGS.replace(mcmc_max_samples=1200),
                       sensitivity_grid=(2.0, 10.0),
                       robustness=RobustnessPlan(replicates=1, structure_ess=(2.0, 10.0),
                                                 param_ess=(None,)))
    md = assert_reviewable(tmp_path)
    assert "(thesis)" not in md and "## Robustness" in md and "bootstrap" in md
    assert "stability" not in md.lower() and "thesis median" not in md
    assert "## Does it hold?" not in md and "findings hold" not in md and ctx.facts["holds"] == []
    assert "## Predicting flow" in md
    assert "| Object | material | fill |" in md
    assert "## Calibration" in md and "## Sensitivity" in md and "## DP+MCMC convergence" in md
    assert "steady" in md                                     # the goal's desired state by name
    assert len(checked_figures) == 12 and any("calibration" in p for p in checked_figures)
    assert checked_figures.count("heatmap") == 3
    mc = ctx.facts["mcmc"]                                   # the bound was hit, and it says so
    assert mc["samples_per_chain"] == 1200 and (mc["converged"] or mc["bound_hit"])
    if mc["bound_hit"]:
        assert "NOT converged" in md


def test_a_schema_without_a_catalog_reports_without_affordance_figures(tmp_path):
    """A lab's schema need not name catalog objects (the measured test schema names none):
    the per-object affordance figures are left out and the report says why — before, the
    figure's grid of zero rows raised from matplotlib."""
    from graspaff.compiler.measure.resolve import binning
    from graspaff.compiler.report.assemble import build_report
    from graspaff.compiler.report.robustness import RobustnessPlan
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    from graspaff.simulate_measured import measured_truth, simulate_measured
    from tests.measured.schemas import learned
    schema = learned()
    assert not schema.catalog
    data = binning(schema)(simulate_measured(measured_truth(schema, seed=3), seed=3,
                                             n_trials=240))
    build_report(data, tmp_path, data_label="measured", samples=200, burn_in=50,
                 settings=DEFAULT_SETTINGS.replace(mcmc_max_samples=400),
                 sensitivity_grid=(10.0,),
                 robustness=RobustnessPlan(replicates=1, structure_ess=(10.0,), param_ess=(None,)))
    md = (tmp_path / "report.md").read_text()
    assert "No affordance figures: schema 'measured-learned' names no catalog objects" in md
    assert not list((tmp_path / "figures").glob("*affordances*"))


@pytest.mark.parametrize("n_objects", [2, 4, 40])
def test_catalogs_of_2_to_40_objects_lay_out(tmp_path, checked_figures, n_objects):
    from graspaff.compiler.report import figures
    from report_schemas import pour_data
    objs = {f"object-{k:02d}": [["glass", "metal", "plastic"][k % 3], ["low", "high"][k // 3 % 2]]
            for k in range(n_objects)}
    data = pour_data(objects=objs)
    rng = np.random.default_rng(0)
    rows = [(o, rng.dirichlet(np.ones(8))) for o in objs]
    figures.plot_affordances(rows, data.schema, tmp_path / "a.png", "P(A | o) of a long title")
    assert checked_figures and (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"


def _generated_case(seed: int):
    from conformance.generate import random_schema, random_trials
    from graspaff.compiler.dataset import Dataset
    for k in range(seed, seed + 50):                    # the next seed whose schema has a catalog
        sch = random_schema(k)
        if len(sch.catalog) >= 2 and sch.n <= 9:
            data = Dataset.from_trials(random_trials(sch, k, 240, off_catalog=0.0), sch)
            if len({o for o in data.objects if o}) >= 2:
                return k, data
    pytest.skip("no generated schema with a catalog near this seed")


def _generated_report(tmp_path, seed, figures):
    from graspaff.compiler.report.assemble import build_report
    from graspaff.compiler.report.robustness import RobustnessPlan
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    from report_checks import assert_reviewable
    k, data = _generated_case(seed)
    build_report(data, tmp_path, data_label=f"generated schema {k}", samples=200, burn_in=20,
                 settings=DEFAULT_SETTINGS.replace(mcmc_max_samples=400), figures=figures,
                 sensitivity_grid=(2.0, 10.0),
                 robustness=RobustnessPlan(replicates=1, structure_ess=(10.0,), param_ess=(None,)))
    md = assert_reviewable(tmp_path)
    assert "(thesis)" not in md and "## Robustness" in md


@pytest.mark.slow
def test_a_generated_schema_report_is_reviewable(tmp_path):
    _generated_report(tmp_path, 0, figures=False)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [10, 20, 30, 40, 50, 60])
def test_generated_schema_reports_are_reviewable_with_figures(tmp_path, checked_figures, seed):
    _generated_report(tmp_path, seed, figures=True)


def test_grasp_figures_print_at_8pt_on_a4(tmp_path, checked_figures, schema, bundled_csv):
    """Figures 13–18 and the calibration figure of the grasp schema: at most the A4 text
    width, no text under 8 pt, excluded edges marked instead of 0.00."""
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.evaluate.loo import calibration, loo, uniform_predictor
    from graspaff.compiler.learn.params import fit_network
    from graspaff.compiler.learn.structure import learn_structure
    from graspaff.compiler.report import figures, heatmap
    from graspaff.compiler.report.artifacts import _full_pda
    data = load_dataset(bundled_csv, schema)
    res = learn_structure(data, "dp", layering=True, ess=10)
    net = fit_network(data, res.parents, name="DP", method="dp")
    cv = loo(data, {"DP": net, "BMA": net})
    figures.plot_inference(cv, "DP", schema, tmp_path / "i.png", "Figure 14: stability inferred")
    figures.plot_affordances(_full_pda(net, schema), schema, tmp_path / "a.png", "Figure 17")
    cal = calibration(cv, {"DP": lambda fr: fr.q["DP"], "BMA": lambda fr: fr.q["BMA"],
                           "uniform": uniform_predictor})
    figures.plot_reliability(cal, schema, tmp_path / "c.png", "Calibration")
    excluded = ~np.array(schema.allowed_edges(True), dtype=bool)
    fig = heatmap.edge_marginals_figure(res.edges, list(schema.names), title="Figure 13a",
                                        excluded=excluded)
    texts = [t.get_text() for t in fig.axes[0].texts]
    off = int(excluded.sum() - np.trace(excluded))
    assert texts.count("excl.") == off and off > 0
    assert len(checked_figures) == 4                     # 3 figures and the heat map
    from PIL import Image
    for p in ("i.png", "a.png", "c.png"):
        w, h = Image.open(tmp_path / p).size
        assert w <= 6.3 * 150 + 1, (p, w)
