"""Issue 13 in the data layer (no Textual): debounce, undo across sessions and redo, notes
bound to their trial, exact resume from the store's plan state, counts kept incrementally
(checked against a full recount), the store's 1 → 2 migration, another schema."""

from __future__ import annotations

import json
import random
import sqlite3
from collections import Counter

import pytest

from graspaff.errors import StoreError
from graspaff.schema import parse_schema
from graspaff.store import STORE_VERSION, TrialStore
from graspaff.tui.guard import KeyGuard
from graspaff.tui.plan import Plan, PlanSettings
from graspaff.tui.session import Session

from helpers import FakeTable
from test_schema import OTHER


class Clock:
    """A hand-moved monotonic clock."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _session(store, objects=("cup", "dvd"), reps=1, plan=None, operator="ann", **kw):
    plan = plan or Plan.create(store, PlanSettings(objects, reps, reps, seed=5))
    return Session(store, plan, operator=operator, **kw)


def test_the_window_opens_when_drawn_and_every_store_change_closes_it(store):
    clock = Clock()
    s = _session(store, guard=KeyGuard(debounce=0.4, repeat=0.7, clock=clock))
    g = s.guard
    assert "not on screen (not drawn yet after the change (start))" in s.refuse_key(key="1")
    clock.t += 5
    assert "not on screen" in s.refuse_key(key="2")  # time alone does not open it: drawing does
    g.shown()
    clock.t += 0.39
    assert "on screen only 390 ms (start)" in s.refuse_key(key="3")
    clock.t += 0.02
    assert s.refuse_key(key="s") is None
    s.label(0)
    g.shown()
    clock.t += 0.5
    assert s.refuse_key(key="u") is None  # another key, after the window
    s.label(1)
    for change in (s.not_executed, lambda: s.follow("dvd", None, 3), s.toggle_mode,
                   lambda: s.label(2), s.undo, s.redo):
        g.shown()
        clock.t += 1
        change()  # each one closes the window until the new state is drawn
        assert "not on screen" in s.refuse_key(key="1"), change
        g.shown()
        assert s.refuse_key(at=clock.t - 0.01, key="2").startswith("key pressed before the trial")
    with pytest.raises(ValueError, match="allowed 0..10"):
        KeyGuard(debounce=11)
    with pytest.raises(ValueError, match="allowed 0..5"):
        KeyGuard(repeat=6)


@pytest.mark.parametrize("delay,rate", [(0.25, 30), (0.5, 30), (0.66, 25), (0.66, 30)])
def test_a_held_key_is_one_press_at_any_common_repeat_cadence(delay, rate):
    """A key held 3 s: one press, the repeats refused, each one extending the refusal."""
    g = KeyGuard(debounce=0.4, repeat=0.7, clock=lambda: 0.0)
    g.changed("start")
    g.shown(at=0.0)
    times = [1.0] + [1.0 + delay + k / rate for k in range(int((3 - delay) * rate))]
    verdicts = []
    for t in times:
        why = g.check("1", t)
        verdicts.append(why)
        if why is None:  # a label: the next trial is drawn 30 ms later
            g.changed("recorded")
            g.shown(at=t + 0.03)
    assert verdicts[0] is None and all(v and v.startswith("auto-repeat") for v in verdicts[1:])
    # Released, pressed again after the repeat interval: a press.
    assert g.check("1", times[-1] + 0.71) is None
    # Another key is no repeat of the held one; after the window it counts.
    assert g.check("2", times[-1] + 0.72) is None
    # An overlay hides the trial; the time it was visible before still counts.
    g.changed("x")
    g.shown(at=10.0)
    g.hidden("help is open", at=10.3)
    assert "help is open" in g.check("3", 10.5)
    g.shown(at=11.0)
    assert "only 350 ms" in g.check("4", 11.05) and g.check("5", 11.11) is None


def test_undo_confirmation_window(store):
    clock = Clock()
    s = _session(store, guard=KeyGuard(debounce=0, confirm_undo=5, clock=clock))
    for k in range(3):
        s.label(k)
    assert not s.undo_needs_confirmation()
    s.undo()
    clock.t += 4.9
    assert s.undo_needs_confirmation()
    clock.t += 0.2
    assert not s.undo_needs_confirmation()


def test_undo_reaches_an_earlier_session_of_the_same_operator_and_redo(store):
    first = _session(store, reps=1)
    a = first.label(0)
    b = first.label(2)
    plan = first.plan
    other = _session(store, plan=plan, operator="bob")
    c = other.label(1)  # bob's label is newer, but ann's undo must not touch it
    again = _session(store, plan=plan)  # a restart: ann's undo stack is gone
    target = again.undo_target()
    assert target.earlier_session and target.record.trial.trial_id == b.trial_id
    rec = again.undo()
    assert rec.trial_id == b.trial_id and rec.earlier_session and rec.state == 2
    assert again.current.plan_item == b.plan_item and again.current.source == "undo"
    assert store.retracted_ids() == {b.trial_id}
    # Redo records it again (a new row, same codes) and the plan item is done again.
    redo = again.redo()
    assert redo.redo_of == b.trial_id and redo.state == 2 and redo.plan_item == b.plan_item
    assert again.redo() is None
    eff = {t.trial_id: t for t in store.effective_trials()}
    assert set(eff) == {a.trial_id, c.trial_id, redo.trial_id}
    assert eff[redo.trial_id].codes == store.record(b.trial_id).trial.codes
    # Undo then walks back: the redone one, then a (never bob's c).
    assert again.undo().trial_id == redo.trial_id
    assert again.undo().trial_id == a.trial_id
    assert again.undo() is None and c.trial_id in {t.trial_id for t in store.effective_trials()}


def test_a_pending_note_belongs_to_its_trial(store):
    s = _session(store)
    s.set_note("slipped")
    s.not_executed()
    assert s.pending_note == "" and s.dropped_note == "slipped"
    rec = s.label(0)
    assert rec.note == "" and store.effective_trials()[-1].note == ""
    s.set_note("wet")
    s.toggle_mode()
    s.toggle_mode()  # back on the same trial? only if the plan gives the same one
    kept = s.pending_note
    rec = s.label(1)
    assert rec.note == kept
    # Robot announcement of the trial already on screen: the note stays.
    s.set_note("dusty")
    s.follow(s.current.object, None, s.current.action)
    assert s.pending_note == "dusty" and s.label(2).note == "dusty"


def test_N_edits_the_note_of_the_last_label_keeping_its_warning(store):
    s = _session(store, table=FakeTable((0.9, 0.08, 0.02)))
    first = s.label(0)
    rec = s.label(2)  # contradicts: a lasting mark
    assert rec.warning and s.latest[0].warning == rec.warning
    fixed = s.annotate_last("wet")
    assert fixed.note == "wet" and fixed.warning == rec.warning
    assert store.retracted_ids() == {rec.trial_id}  # the newest label, not the first
    assert first.trial_id in {t.trial_id for t in store.effective_trials()}
    assert s.latest[0].trial_id == fixed.trial_id and s.latest[0].warning == rec.warning
    assert s.progress.done == 2
    # A restart still shows the mark (it is in the store).
    again = _session(store, plan=s.plan)
    assert again.latest[0].warning == rec.warning and again.latest[0].note == "wet"


def test_resume_is_exact_after_skips_mode_and_announcements(store):
    s = _session(store, objects=("cup", "dvd", "pump"))
    s.label(0)
    s.not_executed()
    s.not_executed()
    s.toggle_mode()
    s.toggle_mode()  # plan again, but the skips moved the position
    shown = s.current
    again = _session(store, plan=s.plan)
    assert again.resumed and again.current == shown and again.mode == "plan"
    assert again._deferrals == s._deferrals and again._skipped == s._skipped
    s.toggle_mode()
    shown = s.current
    again = _session(store, plan=s.plan)
    assert again.mode == "suggest" and again.current == shown
    s.follow("pump", None, 6, reason="announced by the robot (seq 3)")
    again = _session(store, plan=s.plan)
    assert again.current == s.current and again.current.reason.endswith("(seq 3)")
    # An explicit mode wins over the stored one.
    assert _session(store, plan=s.plan, mode="plan").mode == "plan"


def test_the_plan_state_commits_with_the_label(store):
    s = _session(store)
    s.label(1)
    saved = store.load_plan_state(s.plan.id)
    assert saved["current"]["plan_item"] == s.current.plan_item  # the trial shown after it
    # A label the store refuses leaves memory and store as they were.
    before = (dict(s.done), s.current, s.outcome_totals(), store.load_plan_state(s.plan.id))
    store.connection.execute("CREATE TRIGGER nope BEFORE INSERT ON trials "
                             "BEGIN SELECT RAISE(ABORT, 'disk full'); END")
    with pytest.raises(sqlite3.DatabaseError, match="disk full"):
        s.label(0)
    assert (dict(s.done), s.current, s.outcome_totals(),
            store.load_plan_state(s.plan.id)) == before


def _recount(store, session):
    """The counts from scratch: every effective trial decoded again (the reference)."""
    g = store.schema.goal_index
    c = Counter()
    for t in store.effective_trials():
        c[(t.object, session.action_of(t.codes), t.codes[g])] += 1
    return c


def test_incremental_counts_match_a_full_recount(schema, store):
    rng = random.Random(3)
    s = _session(store, objects=("cup", "dvd"), reps=3, table=FakeTable((0.9, 0.08, 0.02)),
                 guard=KeyGuard(debounce=0, repeat=0))
    for _ in range(80):
        op = rng.choices(["label", "undo", "redo", "x", "m", "note", "follow"],
                         [8, 2, 1, 1, 1, 1, 1])[0]
        if op == "label" and s.current is not None:
            s.label(rng.randrange(3))
        elif op == "undo":
            s.undo()
        elif op == "redo":
            s.redo()
        elif op == "x":
            s.not_executed()
        elif op == "m":
            s.toggle_mode()
        elif op == "note" and s.last_label is not None:
            s.annotate_last(f"n{rng.randrange(9)}")
        elif op == "follow":
            s.follow(rng.choice(["cup", "dvd"]), None, rng.randrange(8))
    ref = _recount(store, s)
    objs, m = s.outcome_matrix()
    mine = Counter({(o, a, k): n for o, row in zip(objs, m) for a, cell in enumerate(row)
                    for k, n in enumerate(cell) if n})
    assert mine == ref
    assert s.done == Plan.active(store).done_items(store)
    fresh = _session(store, plan=s.plan)
    assert [r.trial_id for r in s.latest] == [r.trial_id for r in fresh.latest]


# What a version-4 store holds beyond version 1 (graspaff 0.1 wrote version-1 files).
_TO_V1 = ("ALTER TABLE trials DROP COLUMN measured; DROP TABLE plan_state; DROP TABLE label_flags; DROP INDEX trials_operator;"
          "DROP TABLE stations; DROP TABLE station_state; DROP INDEX trials_uid;"
          "ALTER TABLE trials DROP COLUMN uid; ALTER TABLE trials DROP COLUMN station;"
          "ALTER TABLE plan_items DROP COLUMN lease_token;"
          "ALTER TABLE plan_items DROP COLUMN lease_station;"
          "ALTER TABLE plan_items DROP COLUMN lease_expires;")


def test_store_migrates_from_version_1(schema, tmp_path):
    path = tmp_path / "v1.sqlite"
    with TrialStore(path, schema) as s:
        tid = s.add_trial((0,) * schema.n, object="cup")
    db = sqlite3.connect(path)  # make it a version-1 file, as graspaff 0.1 wrote them
    db.executescript(_TO_V1 + "UPDATE meta SET value = '1' WHERE key = 'store_version';")
    db.close()
    with TrialStore.open(path) as s:
        assert [t.trial_id for t in s.effective_trials()] == [tid]
        plan = Plan.create(s, PlanSettings(("cup",), 1, 1))
        s.save_plan_state(plan.id, {"mode": "plan"})
    db = sqlite3.connect(path)
    assert db.execute("SELECT value FROM meta WHERE key='store_version'").fetchone()[0] == \
        str(STORE_VERSION) == "4"
    assert json.loads(db.execute("SELECT state FROM plan_state").fetchone()[0]) == {"mode": "plan"}


def test_check_usable_names_damage(schema, tmp_path):
    path = tmp_path / "t.sqlite"
    with TrialStore(path, schema) as s:
        for _ in range(300):
            s.add_trial((0,) * schema.n, object="cup")
        s.connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        s.check_usable()  # healthy: no error
    with open(path, "r+b") as f:
        f.seek(4096 * 3)
        f.write(b"\x5a" * 4096)
    with pytest.raises(StoreError, match="the store is damaged"):
        with TrialStore.open(path) as s:
            s.check_usable()


def test_another_schema_labels_resumes_and_suggests(tmp_path):
    schema = parse_schema(OTHER, source="other.toml")
    with TrialStore(tmp_path / "o.sqlite", schema) as store:
        s = _session(store, objects=("ball", "brick"), reps=1, guard=KeyGuard(debounce=0, repeat=0))
        assert s.goal.name == "moved" and len(s.plan.items) == 2 * schema.n_actions()
        s.label(2)
        s.not_executed()
        s.toggle_mode()
        assert s.current.source == "suggest" and "nats" not in s.current.reason
        shown = s.current
        again = _session(store, plan=s.plan)
        assert again.current == shown and again.mode == "suggest"
        assert again.outcome_totals() == (0, 0, 1)
        assert again.undo().state == 2 and again.outcome_totals() == (0, 0, 0)


def test_tui_start_imports_neither_pgmpy_nor_numpy():
    import subprocess
    import sys
    code = ("import sys; import graspaff.tui.app, graspaff.tui.view.screens, graspaff.tui.cmd_tui; "
            "bad = [m for m in ('numpy', 'pgmpy', 'scipy') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


def test_contradiction_thresholds_and_objects_outside_the_plan(schema, store):
    # low = 0.1: an outcome given 0.10 is not a contradiction, one given 0.09 is.
    s = _session(store, table=FakeTable((0.81, 0.09, 0.10)))
    assert s.label(2).warning is None
    assert "unstable only 0.09" in s.label(1).warning
    # Labels of an object the plan does not visit still count (and are listed).
    store.add_trial(tuple(schema.catalog_object("pump").features) + (0, 0, 1), object="pump")
    s.refresh()
    objs, matrix = s.count_matrix()
    assert objs == ["cup", "dvd", "pump"] and matrix[2][0] == 1


def test_effective_counts_group_what_effective_trials_list(schema, store):
    rng = random.Random(1)
    for _ in range(200):
        codes = tuple(rng.randrange(v.card) for v in schema.variables)
        tid = store.add_trial(codes, object=rng.choice(["cup", "dvd", ""]))
        if rng.random() < 0.2:
            store.retract(tid)
    ref = Counter((t.object, t.codes) for t in store.effective_trials())
    assert store.effective_counts() == dict(ref)


def test_a_read_only_version_1_store_still_reads(schema, tmp_path):
    import os
    import subprocess
    path = tmp_path / "v1.sqlite"
    with TrialStore(path, schema) as s:
        tid = s.add_trial((0,) * schema.n, object="cup")
        s.connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db = sqlite3.connect(path)
    db.executescript(_TO_V1 + "UPDATE meta SET value = '1' WHERE key = 'store_version';"
                     "PRAGMA wal_checkpoint(TRUNCATE);")
    db.close()
    if os.geteuid() != 0:
        os.chmod(path, 0o444)
        undo = lambda: os.chmod(path, 0o644)  # noqa: E731
    elif subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0:
        undo = lambda: subprocess.run(["chattr", "-i", str(path)], check=True)  # noqa: E731
    else:
        pytest.skip("running as root without chattr +i: cannot make the store read-only")
    try:
        with TrialStore.open(path) as s:
            assert s.read_only_v1 and [t.trial_id for t in s.effective_trials()] == [tid]
            assert s.load_plan_state(1) is None and s.record(tid).warning is None
            with pytest.raises(StoreError, match="store version 1 opened read-only"):
                s.save_plan_state(1, {})
            with pytest.raises(StoreError, match="cannot be written"):
                s.check_usable()
    finally:
        undo()


def test_survivors_pinned_note_on_the_newest_default_low_and_objects_off_plan(store):
    """TEST-SURVIVORS (tui/session.py, now the package tui/session/): a note goes to the
    newest of several labels; the default ``low`` (0.1) is the warning's bound; the count
    matrix keeps objects that are in the store but not in the plan."""
    s = _session(store, objects=("cup",), reps=2, guard=KeyGuard(debounce=0, repeat=0),
                 table=FakeTable((0.75, 0.2, 0.05), support=9))
    first, second = s.label(1), s.label(2)
    assert first.warning is None  # 0.2 is not below the default 0.1
    new = s.annotate_last("wet")
    eff = {t.trial_id: t.note for t in store.effective_trials()}
    assert eff == {first.trial_id: "", new.trial_id: "wet"} and second.trial_id not in eff
    store.add_trial(s._codes(s.current, 0)[:], object="dvd")
    s.refresh()
    objs, m = s.count_matrix()
    assert objs == ["cup", "dvd"] and sum(m[1]) == 1
