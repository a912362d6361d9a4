"""The non-UI labelling session: a full plan, undo, not executed, notes, contradiction, follow."""

from __future__ import annotations

import sqlite3
from collections import Counter

import pytest

from graspaff.errors import StoreError
from graspaff.tui.plan import Plan, PlanSettings
from graspaff.tui.session import Session

from helpers import FakeTable


def _session(store, objects=("cup", "dvd"), reps=1, **kw):
    plan = Plan.create(store, PlanSettings(objects, reps, reps, seed=5))
    return Session(store, plan, operator="ann", **kw)


def test_full_plan_labelled_links_every_item(schema, store):
    s = _session(store)
    planned = [(i.object, i.action_index) for i in s.plan.items]
    seen = []
    while s.current is not None:
        spec = s.current
        seen.append((spec.object, spec.action))
        rec = s.label(len(seen) % 3)
        assert rec.plan_item == spec.plan_item
    assert seen == planned  # plan mode walks the plan in order
    assert s.progress.done == s.progress.planned == 16
    rows = sqlite3.connect(store.path).execute(
        "SELECT t.object, t.codes, p.object, p.action FROM trials t JOIN plan_items p "
        "ON t.plan_item = p.id ORDER BY t.id").fetchall()
    assert len(rows) == 16
    import json
    for obj, codes, pobj, paction in rows:
        c, a = json.loads(codes), json.loads(paction)
        assert obj == pobj and c["grasp"] == a["grasp"] and c["probe"] == a["probe"]
        feats = schema.catalog_object(obj).features
        assert [c[schema.names[i]] - 1 for i in schema.object_vars] == list(feats)
    objs, matrix = s.count_matrix()
    assert objs == ["cup", "dvd"] and all(n == 1 for row in matrix for n in row)


def test_label_is_visible_to_another_connection_when_returned(store):
    s = _session(store)
    rec = s.label(0)
    other = sqlite3.connect(store.path)  # the compiler's view
    assert other.execute("SELECT COUNT(*) FROM trials WHERE id = ?", (rec.trial_id,)).fetchone()[0] == 1


def test_undo_retracts_and_makes_the_trial_current_again(store):
    s = _session(store)
    first = s.current
    rec = s.label(2)
    assert s.current != first
    undone = s.undo()
    assert undone.trial_id == rec.trial_id and undone.state == 2
    assert (s.current.object, s.current.action, s.current.plan_item) == \
        (first.object, first.action, first.plan_item)
    assert store.retracted_ids() == {rec.trial_id}
    assert store.count()["trials"] == 1  # the row stays
    assert s.progress.done == 0
    assert s.undo() is None  # nothing left of this session
    again = s.label(0)
    assert again.plan_item == first.plan_item and s.progress.done == 1


def test_not_executed_writes_nothing_and_comes_back_later(store):
    s = _session(store)
    skipped = s.current
    s.not_executed()
    assert store.count()["trials"] == 0
    assert s.current.plan_item != skipped.plan_item and s.current.object == skipped.object
    # It comes back after the other cup items, before dvd.
    for _ in range(7):
        assert s.current.object == "cup" and s.current.plan_item != skipped.plan_item
        s.label(0)
    assert s.current.plan_item == skipped.plan_item
    s.not_executed()  # skipped twice: dvd now, cup's item at the very end
    assert s.current.object == "dvd"
    for _ in range(8):
        s.label(1)
    assert s.current.plan_item == skipped.plan_item
    s.label(0)
    assert s.current is None and s.progress.complete


def test_notes_before_and_after_the_label(schema, store):
    s = _session(store)
    s.set_note("slipped a little")
    rec = s.label(1)
    assert rec.note == "slipped a little" and s.pending_note == ""
    t = store.effective_trials()[-1]
    assert t.trial_id == rec.trial_id and t.note == "slipped a little"
    fixed = s.annotate_last("  object was wet ")
    eff = store.effective_trials()
    assert [x.trial_id for x in eff] == [fixed.trial_id]
    assert eff[0].note == "object was wet" and eff[0].codes == t.codes
    assert rec.trial_id in store.retracted_ids()
    assert s.progress.done == 1  # the correction keeps the plan item done
    s.undo()  # undoing the annotated label removes it
    assert store.effective_trials() == []
    with pytest.raises(StoreError, match="no label"):
        s.annotate_last("x")


def test_contradiction_warning(store):
    s = _session(store, table=FakeTable((0.9, 0.08, 0.02)))
    assert s.prediction().probs == (0.9, 0.08, 0.02)
    assert s.label(0).warning is None
    assert s.label(1).warning is not None  # 0.08 < 0.1 while stable had 0.9
    w = s.label(2).warning
    assert "predicted stable 0.90" in w and "support 12" in w and "lost only 0.02" in w
    s.set_table(FakeTable((0.6, 0.35, 0.05)))  # not confident: no warning
    assert s.label(2).warning is None
    s.set_table(None)
    assert s.prediction() is None and s.label(2).warning is None
    # The table is asked with 0-based features and the action index.
    t = FakeTable()
    s.set_table(t)
    s.prediction()
    assert t.calls[-1] == (s.current.features, s.current.action, None)
    s.network = "k2"
    s.prediction()
    assert t.calls[-1][2] == "k2"


def test_suggest_mode_picks_the_least_certain_cell_and_links_plan_items(schema, store):
    s = _session(store, objects=("cup",), reps=2)
    # Every cup action labelled "unstable" twice, except action 5: once stable, once lost.
    for action in range(schema.n_actions()):
        for state in ((0, 2) if action == 5 else (1, 1)):
            s.follow("cup", None, action)
            assert s.label(state).plan_item is not None  # off-plan labels still fill the plan
    assert s.outcome_counts("cup", 5) == (1, 0, 1)
    assert s.progress.complete
    spec = s.set_mode("suggest")
    assert (spec.object, spec.action, spec.source) == ("cup", 5, "suggest")
    assert spec.plan_item is None  # nothing pending for it any more
    assert "stable 1, lost 1" in spec.reason
    # Skipping a suggestion proposes the next best, not the same again.
    nxt = s.not_executed()
    assert (nxt.object, nxt.action) != ("cup", 5)
    assert s.toggle_mode() is None and s.mode == "plan"  # the plan is complete


def test_follow_moves_to_the_announced_trial(schema, store):
    s = _session(store)
    cup = schema.catalog_object("cup").features
    spec = s.follow("cup", None, 6)
    assert (spec.object, spec.features, spec.action, spec.source) == ("cup", cup, 6, "robot")
    assert s.plan.item(spec.plan_item).action_index == 6
    rec = s.label(0)
    assert rec.plan_item == spec.plan_item
    by_features = s.follow(None, schema.catalog_object("dvd").features, 1)
    assert by_features.object == "dvd"
    with pytest.raises(StoreError, match="match no catalog object"):
        s.follow(None, (0, 0, 0, 0, 0), 1)


def test_latest_labels_newest_first(store):
    s = _session(store, latest=3)
    ids = [s.label(k % 3).trial_id for k in range(5)]
    assert [r.trial_id for r in s.latest] == ids[::-1][:3]
    assert Counter(r.operator for r in s.latest) == {"ann": 3}


def test_follow_rejects_what_cannot_be_labelled(store):
    s = _session(store)
    with pytest.raises(StoreError, match="not in the catalog"):
        s.follow("teapot", None, 0)
    with pytest.raises(StoreError, match="every feature must be known"):
        s.follow(None, (3, 1, None, 0, 1), 0)
    with pytest.raises(StoreError, match="out of range"):
        s.follow("cup", None, 8)
    assert s.current.source == "plan"  # unchanged


def test_compiler_reads_while_the_session_writes(schema, store):
    from graspaff.compiler.dataset import load_dataset
    s = _session(store)
    s.label(0)
    reader = sqlite3.connect(store.path)
    reader.execute("BEGIN")
    assert reader.execute("SELECT COUNT(*) FROM trials").fetchone()[0] == 1  # a snapshot
    rec = s.label(1)  # WAL: the writer is not blocked by the open read transaction
    assert reader.execute("SELECT COUNT(*) FROM trials").fetchone()[0] == 1
    reader.execute("COMMIT")
    assert reader.execute("SELECT MAX(id) FROM trials").fetchone()[0] == rec.trial_id
    data = load_dataset(store.path, schema)  # the compiler's loader, its own connection
    assert data.n_rows == 2
    s.label(2)
    assert load_dataset(store.path, schema).n_rows == 3


def test_data_layer_imports_no_textual():
    import subprocess
    import sys
    code = ("import sys; import graspaff.tui.plan, graspaff.tui.suggest, graspaff.tui.session, "
            "graspaff.tui.tables, graspaff.tui.link, graspaff.tui.cmd_tui, graspaff.cli; "
            "bad = [m for m in ('textual', 'numpy', 'pgmpy', 'can') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


def test_command_line_resumes_the_active_plan(tmp_path):
    import argparse

    from graspaff.tui.cmd_tui import configure, open_session
    p = argparse.ArgumentParser()
    configure(p)
    store = str(tmp_path / "s.sqlite")

    def start(*extra):
        session, note = open_session(p.parse_args(["--store", store, "--operator", "o", *extra]))
        session.station.close()  # as run() does at exit: the next start needs no --take-over
        session.store.close()
        return session, note

    s1, note = start("--objects", "cup,dvd", "--reps-min", "1", "--reps-max", "2", "--seed", "4")
    assert note.startswith("new plan #1; ") and "table" in note  # shipped table or none
    assert s1.plan.settings == PlanSettings(("cup", "dvd"), 1, 2, 4)
    s2, note = start()
    assert note.startswith("resumed plan #1;") and s2.plan.settings == s1.plan.settings
    s3, note = start("--objects", "brush")
    assert "resumed plan #1 with its own settings" in note and s3.plan.id == 1
    s4, note = start("--objects", "brush", "--new-plan")
    assert note.startswith("new plan #2") and s4.plan.settings.objects == ("brush",)


class _NextTable(FakeTable):
    """A table that stores a next-trial choice: per object (by its first feature code) the
    explore mode's (action, gain); records which network was asked."""

    has_next = True

    def __init__(self, choice):
        super().__init__()
        self.choice, self.nets = choice, []

    def network_index(self, network=None):
        self.nets.append(network)
        return 0

    def object_index(self, features):
        return features[0]

    def next_raw(self, obj_ext, net):
        action, gain = self.choice.get(obj_ext, (0, 0))
        return (0, 0, 0, 2, action, gain, gain, 3, 0, 0, 0, 2)


def test_suggest_mode_asks_the_tables_stored_choice_when_it_has_one(schema, store):
    """The same choice everywhere: with a table that stores NEXT's choice the suggestion is
    NEXT_SET's explore answer over the plan's objects (largest stored gain, its action), a
    skipped one gives way to the next object; without such a table, the per-cell gain."""
    s = _session(store, objects=("cup", "dvd"), reps=1, network="k2")
    feats = {o: s.candidates()[[c.object for c in s.candidates()].index(o)].features
             for o in ("cup", "dvd")}
    t = _NextTable({feats["cup"][0]: (3, 40), feats["dvd"][0]: (6, 90)})
    if feats["cup"][0] == feats["dvd"][0]:
        pytest.skip("the catalog's cup and dvd share their first feature")
    s.set_table(t)
    spec = s.set_mode("suggest")
    assert (spec.object, spec.action, spec.source) == ("dvd", 6, "suggest")
    assert "table's choice" in spec.reason and t.nets[-1] == "k2"
    nxt = s.not_executed()                      # skipped: the other object's stored choice
    assert (nxt.object, nxt.action) == ("cup", 3)
    s.set_table(None)
    assert s.set_mode("suggest").reason.find("table's choice") < 0
