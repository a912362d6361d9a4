"""The trial plan: seeded generation, grouping, rounds, persistence, progress, deferral order."""

from __future__ import annotations

import sqlite3
from collections import Counter

import pytest

from graspaff.store import TrialStore
from graspaff.tui.errors import PlanError
from graspaff.tui.plan import (Plan, PlanSettings, action_codes, action_index,
                               generate_items)


def _settings(**kw):
    base = dict(objects=("cup", "dvd", "brush"), reps_min=3, reps_max=10, seed=7)
    base.update(kw)
    return PlanSettings(**base)


def test_action_index_is_grasp_times_probe_plus_probe(schema):
    n_probe = schema.variable("probe").card
    for g in range(schema.variable("grasp").card):
        for p in range(n_probe):
            assert action_index(schema, (g, p)) == g * n_probe + p
            assert action_codes(schema, g * n_probe + p) == (g, p)


def test_generation_is_seeded_and_grouped(schema):
    a = generate_items(schema, _settings())
    assert a == generate_items(schema, _settings())
    assert a != generate_items(schema, _settings(seed=8))
    # Grouped: each object's items are contiguous, in the given order.
    order = [o for k, (o, _) in enumerate(a) if k == 0 or a[k - 1][0] != o]
    assert order == ["cup", "dvd", "brush"]
    # Every (object, action) pair appears reps_min..reps_max times; all actions present.
    per = Counter((o, a_) for o, a_ in a)
    assert len(per) == 3 * schema.n_actions()
    assert all(3 <= n <= 10 for n in per.values())
    assert len(set(per.values())) > 1  # the draws really vary


def test_rounds_cover_every_action_before_repeating(schema):
    items = generate_items(schema, _settings(objects=("cup",), reps_min=2, reps_max=5, seed=1))
    n = schema.n_actions()
    first = [a for _, a in items[:n]]
    assert len(set(first)) == n  # round 1 = a permutation of all actions
    # Shuffled: not simply the action order in every round.
    second = [a for _, a in items[n:2 * n]]
    assert first != sorted(first) or second != sorted(second)


@pytest.mark.parametrize("kw, match", [
    (dict(objects=("cup", "teapot")), "unknown object 'teapot'"),
    (dict(objects=()), "at least one object"),
    (dict(objects=("cup", "cup")), "listed twice"),
    (dict(reps_min=0), "1 <= reps-min <= reps-max"),
    (dict(reps_min=5, reps_max=4), "1 <= reps-min <= reps-max"),
])
def test_bad_settings_are_named(schema, kw, match):
    with pytest.raises(PlanError, match=match):
        generate_items(schema, _settings(**kw))


def test_plan_survives_reopen_and_new_plan_deactivates_old(schema, tmp_path):
    path = tmp_path / "t.sqlite"
    with TrialStore(path, schema) as store:
        assert Plan.active(store) is None
        p1 = Plan.create(store, _settings())
    with TrialStore.open(path) as store:
        again = Plan.active(store)
        assert again.id == p1.id and again.settings == p1.settings
        assert [(i.object, i.action) for i in again.items] == \
            [(o, a) for o, a in generate_items(schema, _settings())]
        p2 = Plan.create(store, _settings(seed=9))
        assert Plan.active(store).id == p2.id != p1.id
    db = sqlite3.connect(path)
    assert db.execute("SELECT id, active FROM plans ORDER BY id").fetchall() == [(1, 0), (2, 1)]


def _codes(schema, obj, action, state):
    codes = [0] * schema.n
    for i, f in zip(schema.object_vars, schema.catalog_object(obj).features):
        codes[i] = f
    for i, a in zip(schema.action_vars, action):
        codes[i] = a
    codes[schema.goal_index] = state
    return codes


def test_done_follows_effective_trials(schema, tmp_path):
    with TrialStore(tmp_path / "t.sqlite", schema) as store:
        plan = Plan.create(store, _settings(objects=("cup", "dvd"), reps_min=1, reps_max=1))
        it0, it1 = plan.items[0], plan.items[1]
        t0 = store.add_trial(_codes(schema, it0.object, it0.action, 0), object=it0.object,
                             plan_item=it0.id)
        t1 = store.add_trial(_codes(schema, it1.object, it1.action, 1), object=it1.object,
                             plan_item=it1.id)
        store.add_trial(_codes(schema, "cup", (0, 0), 2), object="cup")  # off-plan: no item
        assert plan.done_items(store) == {it0.id: t0, it1.id: t1}
        store.retract(t0)
        assert plan.done_items(store) == {it1.id: t1}
        t1b = store.correct(t1, _codes(schema, it1.object, it1.action, 2))
        assert plan.done_items(store) == {it1.id: t1b}  # a correction keeps the item done
        prog = plan.progress(plan.done_items(store))
        assert (prog.done, prog.planned) == (1, 16)
        assert prog.per_object == {"cup": (1, 8), "dvd": (0, 8)}
        assert not prog.complete


def test_next_item_defers_skipped_items_within_the_group(schema, tmp_path):
    with TrialStore(tmp_path / "t.sqlite", schema) as store:
        plan = Plan.create(store, _settings(objects=("cup", "dvd"), reps_min=1, reps_max=1))
    cup = [i for i in plan.items if i.object == "cup"]
    dvd = [i for i in plan.items if i.object == "dvd"]
    assert plan.next_item(set()) == cup[0]
    # Skipped once: it comes after the other pending cup items, but before dvd.
    deferrals = {cup[0].id: 1}
    assert plan.next_item(set(), deferrals=deferrals) == cup[1]
    done = {i.id for i in cup[1:]}
    assert plan.next_item(done, deferrals=deferrals, current_object="cup") == cup[0]
    # Skipped twice: dvd goes first; the item returns when nothing else is pending.
    deferrals = {cup[0].id: 2}
    assert plan.next_item(done, deferrals=deferrals, current_object="cup") == dvd[0]
    done_all = done | {i.id for i in dvd}
    assert plan.next_item(done_all, deferrals=deferrals) == cup[0]
    assert plan.next_item(done_all | {cup[0].id}) is None
    # The current object keeps its group even if an earlier group still has items.
    assert plan.next_item(set(), current_object="dvd") == dvd[0]
    assert plan.pending_item_for("dvd", dvd[3].action_index, set()).object == "dvd"
