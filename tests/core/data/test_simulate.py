"""The simulator: thesis-shaped counts, determinism, and the documented ground truth."""

from __future__ import annotations

import itertools
import subprocess
import sys
from collections import Counter
from statistics import mean

import pytest

from graspaff.simulate import grasp_ground_truth, simulate_trials
from graspaff.trials import read_trials_csv


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "graspaff", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_shape_of_the_data(schema):
    trials = simulate_trials(schema)
    assert len(trials) == 758
    assert len({t.object for t in trials}) == 21
    per_cell = Counter((t.object, t.codes[5], t.codes[6]) for t in trials)
    assert len(per_cell) == 21 * 8
    assert min(per_cell.values()) >= 3 and max(per_cell.values()) <= 10
    for t in trials:  # features are the catalog's
        assert t.codes[:5] == schema.catalog_object(t.object).features


def test_cli_is_deterministic_and_matches_bundled(tmp_path, schema, bundled_csv):
    for name in ("a.csv", "b.csv"):
        r = _cli("simulate", "--out", name, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    a, b = (tmp_path / "a.csv").read_bytes(), (tmp_path / "b.csv").read_bytes()
    assert a == b
    assert a == bundled_csv.read_bytes(), "the shipped trials.csv is stale: re-run graspaff simulate"
    r = _cli("simulate", "--out", "c.csv", "--seed", "7", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "c.csv").read_bytes() != a
    assert len(read_trials_csv(tmp_path / "c.csv", schema)) == 758


def test_print_truth(tmp_path):
    r = _cli("simulate", "--print-truth", cwd=tmp_path)
    assert r.returncode == 0
    assert "P(stability | height, rigidity, texture, grasp)" in r.stdout
    assert r.stdout.count("\n") > 72


def test_impossible_counts_are_refused(tmp_path):
    r = _cli("simulate", "--out", "x.csv", "--trials", "100", cwd=tmp_path)
    assert r.returncode == 2 and "cannot spread 100 trials" in r.stderr
    assert not (tmp_path / "x.csv").exists()


@pytest.fixture(scope="module")
def truth(schema):
    return grasp_ground_truth(schema)


def _dist(schema, truth, obj, grasp):
    f = schema.catalog_object(obj).features
    key = (f[1], f[2], f[3], schema.variable("grasp").code_of(grasp))
    return truth.cpt[key]


def _score(schema, dist):
    return sum(w * p for w, p in zip(schema.weights, dist))


GRASPS = ("large-power", "small-power", "large-precision", "small-precision")


def test_truth_rows_are_distributions(truth):
    assert len(truth.cpt) == 2 * 3 * 3 * 4
    for dist in truth.cpt.values():
        assert abs(sum(dist) - 1) < 1e-5 and min(dist) >= 0


def test_thesis_findings_hold_in_truth(schema, truth):
    # dvd: lost under every grasp but large power, which is mostly unstable.
    for g in GRASPS[1:]:
        d = _dist(schema, truth, "dvd", g)
        assert d.index(max(d)) == 2
    d = _dist(schema, truth, "dvd", "large-power")
    assert d.index(max(d)) == 1
    # pump mostly stable (~0.84), brush mostly lost (~0.48), over the three larger grasps.
    assert mean(_dist(schema, truth, "pump", g)[0] for g in GRASPS[:3]) == pytest.approx(0.84, abs=0.01)
    assert mean(_dist(schema, truth, "brush", g)[2] for g in GRASPS[:3]) == pytest.approx(0.476, abs=0.01)
    # Tailored grasps (Table 2) best for marker, softball, spindle; cube: large power > small power.
    for obj, best in (("marker", "small-precision"), ("softball", "large-precision"),
                      ("spindle", "large-power")):
        scores = {g: _score(schema, _dist(schema, truth, obj, g)) for g in GRASPS}
        assert max(scores, key=scores.get) == best, (obj, scores)
    assert _score(schema, _dist(schema, truth, "cube", "large-power")) > \
        _score(schema, _dist(schema, truth, "cube", "small-power"))


def test_texture_and_rigidity_matter_most(schema, truth):
    """Average spread of P(stable) when one parent varies and the others are held fixed."""
    cards = (2, 3, 3, 4)
    spread = []
    for k in range(4):
        others = [range(c) for j, c in enumerate(cards) if j != k]
        vals = []
        for rest in itertools.product(*others):
            ps = []
            for v in range(cards[k]):
                key = list(rest)
                key.insert(k, v)
                ps.append(truth.cpt[tuple(key)][0])
            vals.append(max(ps) - min(ps))
        spread.append(mean(vals))
    height, rigidity, texture, grasp = spread
    assert min(rigidity, texture) > max(height, grasp), spread
