"""The report's sentences are true (issue 36): its head compares the learning settings with
what a default ``graspaff build`` of the same trials records — DP+MCMC's bound as the
build's plan lowers it (80 000 for the bundled trials), not the unplanned 160 000 — and its
verdict count splits the findings that hold into robust, fragile and fixed in advance by
the simulator's hand-set rows."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from graspaff.compiler.report.findings import FAILS, HOLDS, NOT_COMPARABLE, hold_split, verdict_text
from graspaff.compiler.settings import DEFAULT_SETTINGS


def _ctx(bundled_dataset, ls, build_bound):
    st = {"seed": 0, "ess": 75.8, "pea_prior": "uniform", "pea_prior_build": "uniform",
          "bma_mass": 0.99, "bma_max_members": 50, "relearn": False,
          **({} if build_bound is None else {"mcmc_max_samples_build": build_bound})}
    return SimpleNamespace(data=bundled_dataset, settings=st, learning=ls, simulated=False,
                           data_label="trials.csv")


def _default_build_bound(data):
    from graspaff.compiler.plan import plan_build
    rows = [int(x) for x in (~data.intervened).sum(axis=0)]
    bp = plan_build(data.schema, ["dp", "dpmcmc", "k2", "en", "bma"], data.n_rows,
                    rows_per_node=rows, layering=DEFAULT_SETTINGS.layering,
                    mcmc=DEFAULT_SETTINGS.mcmc_options())
    return bp.mcmc_max_samples


def test_the_head_compares_with_the_bound_a_default_build_records(bundled_dataset):
    from graspaff.compiler.report.render.markdown import _head
    bound = _default_build_bound(bundled_dataset)
    assert bound is not None and bound < DEFAULT_SETTINGS.mcmc_max_samples   # the plan lowers it
    ls = DEFAULT_SETTINGS.replace(mcmc_max_samples=bound)       # what report and build both use
    head = _head(_ctx(bundled_dataset, ls, bound))
    assert "uses by default, so the networks evaluated here are the ones a default build ships" in head
    assert "mcmc_max_samples" not in head
    # another bound than the build's is said, with the build's own figure
    head = _head(_ctx(bundled_dataset, DEFAULT_SETTINGS.replace(mcmc_max_samples=400), bound))
    assert f"mcmc_max_samples = 400 (build: {bound})" in head


def test_the_report_command_passes_the_builds_bound(tmp_path, bundled_csv, bundled_dataset):
    """``report --plan`` and a report's JSON record the bound a default build records."""
    import json
    from graspaff.cli import main
    out = tmp_path / "r"
    assert main(["report", "--data", str(bundled_csv), "--out", str(out), "--no-figures", "-q",
                 "--networks", "dp,dpmcmc,k2,en", "--samples", "100", "--burn-in", "10",
                 "--max-samples", "100", "--chains", "2", "--ess-grid", "none",
                 "--no-robustness"]) == 0
    facts = json.loads((out / "report.json").read_text())
    bound = _default_build_bound(bundled_dataset)
    assert facts["settings"]["mcmc_max_samples_build"] == bound
    md = (out / "report.md").read_text()
    assert f"mcmc_max_samples = 100 (build: {bound})" in md


def _rows(*statuses):
    return [{"id": f"f{k}", "status": s} for k, s in enumerate(statuses)]


def test_the_holds_split_into_robust_fragile_and_fixed_in_advance():
    rows = _rows(HOLDS, HOLDS, HOLDS, HOLDS, HOLDS, FAILS, NOT_COMPARABLE)
    fixed = {"f0": {}, "f5": {}}
    rob = {"f1": {"kind": "robust"}, "f2": {"kind": "fragile"}, "f3": {"kind": "never"},
           "f4": {"kind": "not comparable"}, "f0": {"kind": "robust"}}
    assert hold_split(rows, fixed, rob) == {"fixed": 1, "robust": 1, "fragile": 2, "unchecked": 1}
    assert verdict_text(rows, fixed, rob) == (
        "5 hold (1 robust (at every robustness setting), 2 fragile (at some settings only), "
        "1 fixed in advance by the simulator, 1 not checked for robustness), 1 do not hold, "
        "1 not comparable")
    assert verdict_text(rows) == "5 hold, 1 do not hold, 1 not comparable"


