"""The trial store on SQLite and PostgreSQL (``store_where``): WAL, retractions never delete, CSV round trip, versions."""

from __future__ import annotations

import sqlite3

import pytest

from graspaff.errors import StoreError
from graspaff.schema import parse_schema
from graspaff.store import TrialStore
from graspaff.trials import read_trials_csv

from test_schema import OTHER


def test_wal_and_synchronous_full(schema, tmp_path):
    with TrialStore(tmp_path / "t.sqlite", schema) as store:
        db = store.connection
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


def test_retraction_and_correction_keep_rows(schema, store_where):
    path = store_where
    with TrialStore(path, schema) as store:
        a = store.add_trial((2, 0, 1, 0, 0, 1, 0, 0), object="cube", operator="ann")
        b = store.add_trial((2, 0, 1, 0, 0, 0, 1, 2), object="cube", operator="ann")
        store.retract(a, reason="undo")
        c = store.correct(b, (2, 0, 1, 0, 0, 0, 1, 1), operator="bob", note="was unstable")
        assert [t.trial_id for t in store.effective_trials()] == [c]
        assert [t.trial_id for t in store.all_trials()] == [a, b, c]
        assert store.count() == {"trials": 3, "retracted": 2, "effective": 1, "objects": 1}
        with pytest.raises(StoreError, match="already retracted"):
            store.retract(a)
        with pytest.raises(StoreError, match="no trial with id 99"):
            store.retract(99)
        with pytest.raises(StoreError, match="out of range for grasp"):
            store.add_trial((2, 0, 1, 0, 0, 7, 1, 1))
    # A second connection (the compiler) sees the committed state.
    with TrialStore.open(path) as again:
        assert again.record(c).supersedes == b and again.record(a).retracted


def test_csv_import_export_roundtrip(schema, bundled_csv, tmp_path, store_where):
    store_path = store_where
    with TrialStore(store_path, schema) as store:
        assert store.import_csv(bundled_csv, keep_ids=True) == 758
        store.retract(5)
        out = tmp_path / "out.csv"
        assert store.export_csv(out) == 757
    original = read_trials_csv(bundled_csv, schema)
    back = read_trials_csv(out, schema)
    assert [(t.trial_id, t.object, t.codes) for t in back] == \
        [(t.trial_id, t.object, t.codes) for t in original if t.trial_id != 5]
    # The store records its own schema and reopens without one.
    with TrialStore.open(store_path) as store:
        assert store.schema.sha256() == schema.sha256()
        assert len(store.objects()) == 21


def test_import_is_all_or_nothing(schema, bundled_csv, store_where):
    with TrialStore(store_where, schema) as store:
        store.import_csv(bundled_csv, keep_ids=True)
        with pytest.raises(StoreError, match="trial id 1 is already"):
            store.import_csv(bundled_csv, keep_ids=True)
        assert store.count()["trials"] == 758


def test_schema_mismatch_and_version(schema, tmp_path):
    path = tmp_path / "t.sqlite"
    TrialStore(path, schema).close()
    with pytest.raises(StoreError, match="made with schema 'grasp'"):
        TrialStore(path, parse_schema(OTHER))
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value='99' WHERE key='store_version'")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="store version 99"):
        TrialStore.open(path)
    with pytest.raises(StoreError, match="no trial store here"):
        TrialStore.open(tmp_path / "missing.sqlite")
    (tmp_path / "junk.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(StoreError, match="not a usable SQLite"):
        TrialStore.open(tmp_path / "junk.sqlite")


# --- idempotent import, catalog warnings (graspaff store import) ----------------------------

def test_reimport_reports_duplicates_and_adds_nothing(bundled_csv, store_where, capsys):
    from graspaff.cli import main
    db = str(store_where)
    assert main(["store", "import", str(bundled_csv), "--store", db]) == 0
    assert "0 already present, 758 new" in capsys.readouterr().out
    assert main(["store", "import", str(bundled_csv), "--store", db]) == 0
    out = capsys.readouterr().out
    assert "758 already present, 0 new" in out and "holds 758 effective" in out
    with TrialStore.open(db) as s:
        assert s.count()["trials"] == 758
    # --new-ids adds the file again under fresh ids (an operator's second session).
    assert main(["store", "import", str(bundled_csv), "--store", db, "--new-ids"]) == 0
    assert "0 already present, 758 new" in capsys.readouterr().out


def test_same_id_with_other_values_is_refused_whole(schema, bundled_csv, tmp_path, capsys,
                                                   store_where):
    from graspaff.cli import main
    db = str(store_where)
    assert main(["store", "import", str(bundled_csv), "--store", db]) == 0
    lines = bundled_csv.read_text().splitlines()
    head, first = lines[0], lines[1].split(",")
    first[-1] = "1" if first[-1] != "1" else "2"  # trial 1 with another outcome
    extra = f"999999,{','.join(first[1:])}"
    other = tmp_path / "other.csv"
    other.write_text("\n".join([head, extra, ",".join(first)]) + "\n")
    capsys.readouterr()
    assert main(["store", "import", str(other), "--store", db]) == 2
    err = capsys.readouterr().err
    assert "trial id 1 is already in" in err and "--new-ids" in err
    with TrialStore.open(db) as s:
        assert s.count()["trials"] == 758  # all or nothing: trial 999999 was not added


def test_import_warns_on_unknown_and_contradicting_objects(bundled_csv, tmp_path, capsys):
    from graspaff.cli import main
    lines = bundled_csv.read_text().splitlines()
    rows = [r.split(",") for r in lines[1:4]]
    rows[0][1] = "dvdd"                      # a typo of dvd
    rows[1][1], rows[1][2] = "bottle", "4"  # bottle's shape is 2 in the catalog
    rows[2][1] = "teapot"                    # a new object: warned, nothing close
    path = tmp_path / "t.csv"
    path.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    assert main(["store", "import", str(path), "--store", str(tmp_path / "s.sqlite")]) == 0
    err = capsys.readouterr().err
    assert "'dvdd' (1 trials) is not in the schema's catalog; did you mean 'dvd'?" in err
    assert "'teapot' (1 trials) is not in the schema's catalog\n" in err
    assert "object 'bottle': 1 trials have features that contradict the catalog" in err
    assert "the catalog 2,2,2,1,2" in err


def test_import_trials_api(schema, store_where):
    from graspaff.trials import Trial
    with TrialStore(store_where, schema) as s:
        t = Trial(codes=(0,) * schema.n, object="x", trial_id=5)
        assert (s.import_trials([t, Trial(codes=(1,) * schema.n)]).new,
                s.import_trials([t]).present) == (2, 1)
        assert str(s.import_trials([t])) == "1 already present, 0 new"
        assert [x.trial_id for x in s.all_trials()][0] == 5


def test_store_boundaries_pinned(schema, tmp_path):
    """Survivors of the mutation run: the code range, the objects' features, close()."""
    import sqlite3

    import pytest

    from graspaff.errors import StoreError
    s = TrialStore(tmp_path / "b.sqlite", schema)
    assert s.connection.execute("PRAGMA busy_timeout").fetchone()[0] == 30000
    top = tuple(v.card - 1 for v in schema.variables)
    s.add_trial(top, object="edge")  # the last state of every variable is allowed
    with pytest.raises(StoreError, match="out of range"):
        s.add_trial(tuple(v.card for v in schema.variables))  # one past it is not
    assert s.objects() == {"edge": tuple(top[i] for i in schema.object_vars)}
    assert s.effective_trials()[0].codes == top
    s.close()
    with pytest.raises(sqlite3.ProgrammingError):
        s.count()
    with TrialStore.open(tmp_path / "b.sqlite") as again:
        pass
    with pytest.raises(sqlite3.ProgrammingError):
        again.count()  # __exit__ closes


def test_add_trials_without_keep_ids_numbers_anew_and_close_ends_use(schema, store_where):
    """Both backends: ``keep_ids=False`` ignores the file's ids; a closed store refuses."""
    from graspaff.trials import Trial
    s = TrialStore(store_where, schema)
    s.add_trial((0,) * schema.n, object="cup")
    assert s.add_trials([Trial(codes=(1,) * schema.n, object="cup", trial_id=1)]) == 1
    assert [t.trial_id for t in s.all_trials()] == [1, 2]
    s.close()
    with pytest.raises((StoreError, sqlite3.ProgrammingError)):
        s.count()


def test_reading_commands_open_the_store_without_writing(tmp_path, capsys, monkeypatch):
    """store info / export, learn and build read a store they may not write (a read-only
    folder or file): they open it with mode=ro, which refuses writes and changes no byte.
    (Tests run as root, who may write anywhere: the permission check is made to say no.)"""
    import hashlib
    from graspaff.cli import main
    from graspaff.store import TrialStore
    from graspaff.store import backends
    assert main(["simulate", "--out", str(tmp_path / "t.csv"), "--store", str(tmp_path / "s.sqlite")]) == 0
    db = tmp_path / "s.sqlite"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    monkeypatch.setattr(backends.os, "access", lambda *a, **k: False)
    with TrialStore.open(db, read_only=True) as store:
        n = len(store.effective_trials())
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            store.connection.execute("DELETE FROM trials")
    assert n == 758
    assert main(["store", "info", str(db)]) == 0
    assert main(["store", "export", str(tmp_path / "out.csv"), "--store", str(db)]) == 0
    assert main(["learn", "--data", str(db), "--method", "k2", "-q"]) == 0
    capsys.readouterr()
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    assert len((tmp_path / "out.csv").read_text().splitlines()) == 759


class _LockedFirst:
    """A connection whose journal-mode switch finds the lock held ``busy`` times, as on a
    store several processes create at once (SQLite refuses that lock upgrade at once, so
    the busy timeout does not cover it)."""

    def __init__(self, busy: int, error: str = "database is locked"):
        self.busy, self.error, self.calls = busy, error, 0

    def execute(self, sql):
        assert sql == "PRAGMA journal_mode=WAL"
        self.calls += 1
        if self.calls <= self.busy:
            raise sqlite3.OperationalError(self.error)


def test_the_wal_switch_waits_for_a_lock_another_process_holds(monkeypatch):
    """The race behind test_six_processes_create_one_store_at_once's rare 'database is
    locked': the switch is retried while the lock is held, within the store's wait (30 s),
    and any other error, or a lock held past the wait, still surfaces."""
    from graspaff.store import backends
    monkeypatch.setattr(backends.time, "sleep", lambda s: None)
    conn = _LockedFirst(busy=5)
    backends._switch_to_wal(conn)
    assert conn.calls == 6
    with pytest.raises(sqlite3.OperationalError, match="disk I/O"):
        backends._switch_to_wal(_LockedFirst(busy=1, error="disk I/O error"))
    clock = iter(range(0, 1000, 10))
    monkeypatch.setattr(backends.time, "monotonic", lambda: float(next(clock)))
    forever = _LockedFirst(busy=10**6)
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        backends._switch_to_wal(forever)
    assert forever.calls == 3       # the clock reads 30 s after the third try: given up


def test_the_recorded_schema_of_a_store_committed_while_we_looked(schema, tmp_path, monkeypatch):
    """The race behind test_six_processes_create_one_store_at_once's rare 'empty store and no
    schema given': one process opened the file before another committed its meta table,
    then saw the meta when it checked why. That is a store now: read it again, not an
    error; an empty file stays "no store yet" and a broken one still raises."""
    from graspaff.store import backends
    path = tmp_path / "t.sqlite"
    TrialStore(path, schema).close()
    real, calls = backends.SqliteDB.tables, []

    def first_sees_no_meta(self):
        calls.append(1)
        return set() if len(calls) == 1 else real(self)

    monkeypatch.setattr(backends.SqliteDB, "tables", first_sees_no_meta)
    assert TrialStore.recorded_schema(path).sha256() == schema.sha256()
    assert len(calls) == 2
    monkeypatch.setattr(backends.SqliteDB, "tables", real)
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    assert TrialStore.recorded_schema(empty) is None
    broken = tmp_path / "broken.sqlite"
    TrialStore(broken, schema).close()
    with sqlite3.connect(broken) as db:
        db.execute("DELETE FROM meta WHERE key = 'schema_json'")
    with pytest.raises(StoreError, match="has no schema"):
        TrialStore.recorded_schema(broken)
