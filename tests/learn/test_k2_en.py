"""K2 checked with pgmpy's BDeu scores; EN from the schema."""

from __future__ import annotations

import numpy as np
import pytest

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.learn.k2 import k2_search
from graspaff.compiler.learn.structure import learn_structure
from graspaff.schema import parse_schema
from helpers import dataset_from, schema_toml


def _data(seed, cards, N):
    rng = np.random.default_rng(seed)
    X = np.stack([rng.integers(0, c, N) for c in cards], axis=1)
    X[:, 2] = np.where(rng.random(N) < 0.6, X[:, 0] % cards[2], X[:, 2])
    X[:, 4] = np.where(rng.random(N) < 0.5, (X[:, 1] + X[:, 2]) % cards[4], X[:, 4])
    X[:, 5] = np.where(rng.random(N) < 0.7, X[:, 4] % cards[5], X[:, 5])
    for j, c in enumerate(cards):
        X[:c, j] = np.arange(c)
    return X


@pytest.mark.parametrize("max_parents", [1, 2, 3])
def test_k2_is_greedy_strict_and_ordered_under_pgmpy_scores(max_parents):
    pd = pytest.importorskip("pandas")
    from pgmpy.structure_score import BDeu
    cards = (2, 3, 3, 2, 3, 2)
    X = _data(2, cards, 300)
    n = len(cards)
    names = [f"v{j}" for j in range(n)]
    scorer = BDeu(pd.DataFrame(X, columns=names), equivalent_sample_size=10.0,
                  state_names={nm: list(range(c)) for nm, c in zip(names, cards)})
    order = [3, 0, 1, 2, 4, 5]
    allowed = ~np.eye(n, dtype=bool)
    allowed[1, 4] = False
    parents, total = k2_search(X, np.zeros_like(X, dtype=bool), cards, order, ess=10.0,
                               max_parents=max_parents, allowed=allowed)

    def s(i, pa):
        return scorer.local_score(names[i], tuple(names[j] for j in sorted(pa)))

    # Replay K2 with pgmpy's scores: same choices, step by step.
    want_total = 0.0
    for pos, i in enumerate(order):
        pa, cur = [], s(i, [])
        cand = [j for j in order[:pos] if allowed[j, i]]
        while len(pa) < max_parents:
            opts = [(s(i, pa + [j]), -k, j) for k, j in enumerate(cand) if j not in pa]
            if not opts:
                break
            best, _, j = max(opts)
            if not best > cur:
                break
            pa.append(j)
            cur = best
        assert parents[i] == tuple(sorted(pa)), f"node {i}"
        want_total += cur
        assert all(order.index(j) < pos for j in parents[i])
    assert total == pytest.approx(want_total, abs=1e-9)
    assert max(len(p) for p in parents) <= max_parents
    assert 1 not in parents[4]
    assert any(parents)                         # the planted dependencies are found


_SCHEMA = schema_toml(
    "tiny",
    [("size", "object", ["small", "large"]), ("weight", "object", ["light", "medium", "heavy"]),
     ("push", "action", ["soft", "hard"]), ("outcome", "effect", ["moved", "stuck"]),
     ("noise", "effect", ["quiet", "loud"])],
    goal="outcome")


def _tiny(N=200, seed=0):
    schema = parse_schema(_SCHEMA)
    rng = np.random.default_rng(seed)
    size, weight, push = rng.integers(0, 2, N), rng.integers(0, 3, N), rng.integers(0, 2, N)
    moved = (rng.random(N) < np.where((weight < 2) & (push == 1), 0.9, 0.2)).astype(int)
    outcome = 1 - moved
    noise = (rng.random(N) < np.where(push == 1, 0.8, 0.1)).astype(int)
    return dataset_from(schema, np.stack([size, weight, push, outcome, noise], axis=1))


def test_en_default_is_every_object_and_action_into_every_effect():
    data = _tiny()
    res = learn_structure(data, "en")
    assert res.parents == ((), (), (), (0, 1, 2), (0, 1, 2))
    assert res.edges.sum() == 6 and res.edges[2, 4] == 1.0


def test_en_of_the_grasp_schema_leaves_out_color():
    from graspaff.schema import default_schema
    schema = default_schema()
    data = Dataset(schema, np.zeros((0, schema.n), dtype=np.int64),
                   np.zeros((0, schema.n), dtype=bool), ())
    res = learn_structure(data, "en")
    assert res.parent_names()["stability"] == ("shape", "height", "rigidity", "texture", "grasp", "probe")
    assert sum(len(p) for p in res.parents) == 6


def test_k2_on_a_generic_schema_with_interventions():
    data = _tiny(N=400)
    res = learn_structure(data, "k2")
    pn = res.parent_names()
    assert set(pn["outcome"]) == {"weight", "push"}
    assert pn["noise"] == ("push",)
    # intervened variables score 0 with any parents, so strict improvement never adds one
    assert pn["size"] == pn["weight"] == pn["push"] == ()
    assert res.settings["node_order"] == ["size", "weight", "push", "outcome", "noise"]
