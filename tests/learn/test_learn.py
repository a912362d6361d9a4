"""Structure learning on the bundled simulated trials (thesis 4.3 findings) and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspaff.cli import main
from graspaff.compiler.dataset import Dataset, load_dataset
from graspaff.compiler.learn.structure import StructureError, default_max_parents, learn_structure
from graspaff.schema import parse_schema
from graspaff.simulate import grasp_ground_truth


@pytest.fixture(scope="module")
def trials(schema, bundled_csv):
    return load_dataset(bundled_csv, schema)


@pytest.fixture(scope="module")
def runs(trials):
    """One run per method and treatment, shared by the findings below."""
    return {
        "dp": learn_structure(trials, "dp"),
        "dp_layer": learn_structure(trials, "dp", layering=True),
        "dp_obs": learn_structure(trials, "dp", observational=True),
        # without layering the sample spreads over prior-only edges: a fixed-size run here
        "mc": learn_structure(trials, "dpmcmc", seed=1, chains=2, tol=0.0),
        # bounded at 20 000 per chain (the default doubling goes on to 80 000, 4x the time):
        # seeded, and its edge frequencies clear the findings' 0.98 / 0.05 by a margin
        "mc_layer": learn_structure(trials, "dpmcmc", layering=True, seed=1, max_samples=20000),
        "k2": learn_structure(trials, "k2"),
    }


def _truth(schema):
    t = grasp_ground_truth(schema)
    return t.effect, set(t.parents)


@pytest.mark.parametrize("key", ["dp", "dp_layer", "mc", "mc_layer"])
def test_dp_methods_find_the_true_parents_of_stability(runs, schema, key):
    effect, parents = _truth(schema)
    res = runs[key]
    s = schema.index(effect)
    assert set(res.parent_names()[effect]) == parents
    for j, name in enumerate(schema.names):
        if j == s:
            continue
        if name in parents:
            assert res.edges[j, s] > 0.98, name
        else:
            assert res.edges[j, s] < 0.05, name


def test_dpmcmc_output_is_a_sample(runs):
    res = runs["mc"]
    assert res.settings["samples"] == 5000 and res.settings["burn_in"] == 500
    assert res.settings["chains"] == 2 and res.settings["samples_per_chain"] == 5000
    assert sum(c for _, c in res.samples) == 2 * 5000
    assert res.spread.shape == res.edges.shape and not res.settings["bound_hit"]
    assert res.settings["prior"] == "uniform"
    # the DAG reported is the best seen; the most frequent samples share its stability family
    s = res.names.index("stability")
    assert res.samples[0][0][s] == res.parents[s]


def test_k2_is_sparser(runs, schema):
    effect, parents = _truth(schema)
    k2, dp = runs["k2"], runs["dp"]
    n_k2 = sum(len(p) for p in k2.parents)
    n_dp = sum(len(p) for p in dp.parents)
    assert 0 < n_k2 < n_dp
    assert set(k2.parent_names()[effect]) < parents       # a strict subset of the truth
    assert set(np.unique(k2.edges)) <= {0.0, 1.0}


def _between(res, schema, a_vars, b_vars):
    e = res.edges
    return max(max(e[j, i], e[i, j]) for j in a_vars for i in b_vars)


def test_layering_removes_object_action_uncertainty(runs, schema):
    obj, act = schema.object_vars, schema.action_vars
    assert _between(runs["dp"], schema, obj, act) > 0.05            # prior-driven, thesis ~0.3
    assert _between(runs["dp_layer"], schema, obj, act) == 0.0
    assert _between(runs["dp_layer"], schema, obj, obj) == 0.0
    assert _between(runs["mc"], schema, obj, act) > 0.05
    assert _between(runs["mc_layer"], schema, obj, act) == 0.0


def test_observational_data_shows_edges_among_object_features(runs, schema):
    obj = schema.object_vars
    inter = _between(runs["dp"], schema, obj, obj)
    obs = _between(runs["dp_obs"], schema, obj, obj)
    # Without the interventions the catalog's feature correlations look like edges.
    assert obs > 0.5 > inter
    assert runs["dp_obs"].settings["treatment"] == "observational"


def test_dpmcmc_is_reproducible(trials):
    # test-sized settings, honoured: at most 2 rounds of 400 (issue 24: this took 158 s when
    # the doubling went on to the default bound of 160 000 per chain)
    kw = dict(seed=5, samples=400, max_samples=800, burn_in=50, chains=2)
    a = learn_structure(trials, "dpmcmc", **kw)
    b = learn_structure(trials, "dpmcmc", **kw)
    assert a.settings["samples_per_chain"] <= 800
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())


def test_errors_name_the_problem(trials):
    with pytest.raises(StructureError, match="unknown structure method 'ges'"):
        learn_structure(trials, "ges")
    with pytest.raises(StructureError, match="unknown option 'samples' for method 'dp'"):
        learn_structure(trials, "dp", samples=10)
    with pytest.raises(StructureError, match="positive"):
        learn_structure(trials, "dp", ess=0)
    with pytest.raises(StructureError, match="max parents"):
        learn_structure(trials, "k2", max_parents=-1)
    with pytest.raises(StructureError, match="burn_in"):
        learn_structure(trials, "dpmcmc", burn_in=-3)


def test_too_many_variables_for_the_dp_is_refused_before_work():
    lines = ["[schema]", 'name = "wide"']
    for k in range(25):
        role = "effect" if k == 24 else ("action" if k == 23 else "object")
        lines += ["[[variable]]", f'name = "x{k}"', f'role = "{role}"', 'states = ["a", "b"]']
    schema = parse_schema("\n".join(lines))
    vals = np.random.default_rng(0).integers(0, 2, (40, 25))
    data = Dataset(schema, vals, np.zeros((40, 25), dtype=bool), ("",) * 40)
    with pytest.raises(StructureError, match="at most 24 variables"):
        learn_structure(data, "dp")
    k2 = learn_structure(data, "k2", max_parents=2)        # K2 needs no family table
    assert len(k2.parents) == 25 and max(len(p) for p in k2.parents) <= 2


# --- CLI ------------------------------------------------------------------------------

def test_cli_json_is_one_object(bundled_csv, capsys):
    assert main(["learn", "--data", str(bundled_csv), "--method", "dp", "--json"]) == 0
    out = capsys.readouterr().out
    doc = json.loads(out)                               # exactly one JSON document
    assert out.count("\n") == 1
    assert doc["vars"][-1] == "stability" and len(doc["edges"]) == 8
    s = doc["vars"].index("stability")
    h = doc["vars"].index("height")
    assert doc["edges"][h][s] > 0.98                    # edges[j][i] = P(j -> i)
    assert sorted(doc["dag"][s]) == ["grasp", "height", "rigidity", "texture"]
    assert doc["settings"]["ess"] == 10.0 and doc["settings"]["method"] == "dp"


def test_cli_dpmcmc_json_is_one_object_and_quiet_off_a_terminal(bundled_csv, capsys):
    rc = main(["learn", "--data", str(bundled_csv), "--method", "dpmcmc", "--samples", "300",
               "--burn-in", "1000", "--seed", "3", "--layering", "--json"])
    assert rc == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    # 4 chains of 300 samples after 1000 burn-in steps; the layered posterior is one DAG,
    # so the chains agree at once and sampling stops after the first round. (With 30
    # burn-in steps a chain started at a random DAG is still on its way: not converged.)
    assert cap.err == ""  # the progress bar needs a terminal (tests/core/cli/test_console.py)
    assert sum(x["count"] for x in doc["samples"]) == 4 * 300
    assert doc["settings"]["converged"] is True and max(map(max, doc["spread"])) < 0.01
    assert doc["settings"]["seed"] == 3 and doc["settings"]["layering"] is True


def test_cli_summary_and_plot(bundled_csv, tmp_path, capsys):
    png = tmp_path / "fig13.png"
    assert main(["learn", "--data", str(bundled_csv), "--method", "k2", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "stability <- rigidity, texture" in out and "edges with P > 0.5" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_user_errors_are_one_line(bundled_csv, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:     # refused by the option's type (argtypes)
        main(["learn", "--data", str(bundled_csv), "--ess", "-2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "--ess: -2 is out of range; allowed > 0" in err[0]
    missing = tmp_path / "nope.csv"
    assert main(["learn", "--data", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.csv" in err[0]


def test_default_fan_in_follows_the_family_budget(schema):
    assert default_max_parents(np.array(schema.allowed_edges(False))) == 7     # no limit at n = 8
    assert default_max_parents(np.array(schema.allowed_edges(True))) == 7
    assert default_max_parents(~np.eye(12, dtype=bool)) == 11
    assert default_max_parents(~np.eye(16, dtype=bool)) == 4      # 16 · Σ C(15, ≤4) = 31 056
    assert default_max_parents(~np.eye(20, dtype=bool)) == 3      # 20 · Σ C(19, ≤3) = 23 200


def test_k2_order_is_a_parameter(trials):
    names = list(trials.schema.names)
    rev = learn_structure(trials, "k2", order=names[::-1])
    assert rev.settings["node_order"] == names[::-1]
    assert rev.parent_names()["stability"] == ()         # first in the order: no candidates
    with pytest.raises(StructureError, match="K2 order"):
        learn_structure(trials, "k2", order=names[:-1])
