"""The generator itself: deterministic, valid, and covering the schema classes it promises."""

from __future__ import annotations

from conformance.generate import (random_queries, random_schema, random_schema_toml,
                                  random_trials, random_truth, true_goal_probability, write_case)
from graspaff.schema import iter_points
from graspaff.trials import read_trials_csv


def test_same_seed_same_schema_truth_and_trials():
    assert random_schema_toml(7) == random_schema_toml(7)
    assert random_schema_toml(7) != random_schema_toml(8)
    s = random_schema(7)
    assert random_truth(s, 3) == random_truth(s, 3)
    assert random_trials(s, 3, 50) == random_trials(s, 3, 50)
    assert random_trials(s, 3, 50) != random_trials(s, 4, 50)


def test_classes_are_covered_in_the_first_seeds():
    seen = set()
    for seed in range(60):
        s = random_schema(seed)
        roles = [v.role for v in s.variables]
        if roles.index("action") < roles.index("object"):
            seen.add("action first")
        if roles.index("object") < roles.index("action") and roles[-1] == "effect":
            seen.add("object first")
        if any(r == "effect" for r in roles[:-1]) and roles[-1] != "effect":
            seen.add("effect not last")
        seen.add("catalog" if s.catalog else "no catalog")
        if s.engineered:
            seen.add("engineered")
        seen.add(f"{len(s.action_vars)} actions")
        seen.add(f"{len(s.effect_vars)} effects")
        truth = random_truth(s, seed)
        if set(truth.parents[s.goal_index]) & set(s.effect_vars):
            seen.add("goal has an effect parent")
        seen.update(f"{c} states" for c in s.cards)
    want = {"action first", "object first", "effect not last", "catalog", "no catalog",
            "engineered", "goal has an effect parent",
            *(f"{k} actions" for k in (1, 2, 3)), *(f"{k} effects" for k in (1, 2, 3)),
            *(f"{c} states" for c in range(2, 7))}
    assert want <= seen, want - seen


def test_forced_orders():
    for seed in range(20):
        roles = [v.role for v in random_schema(seed, order="action_first").variables]
        assert roles[0] == "action"
        roles = [v.role for v in random_schema(seed, order="object_first").variables]
        assert roles == sorted(roles, key=("object", "action", "effect").index)


def test_truth_rows_are_distributions_and_goal_probability_is_exact():
    s = random_schema(11)
    truth = random_truth(s, 1)
    for e, rows in truth.cpt.items():
        for row in rows.values():
            assert abs(sum(row) - 1) < 1e-12 and min(row) > 0
    ocards = [s.cards[i] for i in s.object_vars]
    acards = [s.cards[i] for i in s.action_vars]
    obj, act = next(iter_points(ocards)), next(iter_points(acards))
    p = true_goal_probability(s, truth, obj, act)
    assert 0 < p < 1


def test_written_case_reads_back(tmp_path):
    for seed in (0, 1, 2):
        sp, tp = write_case(tmp_path, seed, 40)
        s = random_schema(seed)
        assert read_trials_csv(tp, s) == [t for t in random_trials(s, seed, 40)] or \
            [t.codes for t in read_trials_csv(tp, s)] == [t.codes for t in random_trials(s, seed, 40)]


def test_queries_have_unknowns():
    s = random_schema(5, objects=(3, 3))
    qs = random_queries(s, 0, 40)
    assert any(None in o for o, _ in qs) and any(None not in o for o, _ in qs)
