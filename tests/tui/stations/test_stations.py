"""Leases and stations on both backends: one writer per store (SQLite) or per station
(PostgreSQL), plan items leased with SKIP LOCKED, labels exactly once by uid, the journal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from graspaff.errors import LeaseLost, StoreError, StoreUnavailable
from graspaff.store import TrialStore
from graspaff.tui.plan import Plan, PlanSettings
from graspaff.tui.session import Session
from graspaff.tui.station import Station


def _plan(store, objects=("cup", "dvd"), reps=1):
    return Plan.active(store) or Plan.create(store, PlanSettings(objects, reps, reps, seed=5))


def test_label_uid_is_recorded_once(schema, store_where):
    with TrialStore(store_where, schema) as s:
        a = s.record_label((0,) * schema.n, object="cup", uid="u-1")
        b = s.record_label((0,) * schema.n, object="cup", uid="u-1")   # a retried commit
        assert a == b and s.count()["trials"] == 1
        c = s.record_label((1,) * schema.n, object="cup", uid="u-2")
        assert c[0] != a[0] and s.count()["trials"] == 2


def test_second_writer_is_refused_with_holder_then_takes_over(schema, store_where):
    with TrialStore(store_where, schema) as s1, TrialStore(store_where) as s2:
        plan = _plan(s1)
        first = Station(s1, name="A", holder="ana@host1 pid 11")
        with pytest.raises(StoreError, match=r"in use by ana@host1 pid 11 since 20\d\d-.* UTC "
                                             r"\(heartbeat \d+ s ago\); start with --take-over"):
            Station(s2, name="A", holder="ben@host2 pid 22")
        one = Session(s1, plan, operator="ana", station=first)
        one.label(0)
        second = Station(s2, name="A", holder="ben@host2 pid 22", take_over=True)
        two = Session(s2, Plan.load(s2, plan.id), operator="ben", station=second)
        with pytest.raises(LeaseLost, match="taken over by ben@host2 pid 22 at .*no longer records"):
            one.label(1)
        assert "NOT RECORDING: taken over by ben" in one.station_status()
        assert one.tick() is None and first.lost
        two.label(2)
        assert s2.count()["trials"] == 2  # ana's refused label wrote nothing
        second.close()
        # A clean exit gives the lease back: the next start needs no --take-over.
        Station(s1, name="A", holder="ana@host1 pid 11").close()


def test_a_killed_writer_lease_lapses(schema, store_where, tmp_path):
    """A SIGKILLed TUI leaves its lease row; after the ttl the next start takes it."""
    TrialStore(store_where, schema).close()
    code = textwrap.dedent(f"""
        import sys, time
        from graspaff.store import TrialStore
        s = TrialStore.open({str(store_where)!r})
        s.claim("A", "doomed pid", ttl=1.5)
        print("held", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        with TrialStore.open(store_where) as s:
            with pytest.raises(StoreError, match="in use by doomed pid"):
                s.claim("A", "next")
            deadline = time.monotonic() + 30
            while True:
                try:
                    s.claim("A", "next")
                    break
                except StoreError:
                    assert time.monotonic() < deadline, "the lease never lapsed"
                    time.sleep(0.2)
            assert s.holder("A")[0] == "next"
    finally:
        p.kill()


def test_sqlite_store_has_one_writer_whatever_the_station_name(schema, tmp_path):
    with TrialStore(tmp_path / "t.sqlite", schema) as s:
        Station(s, name="A", holder="ana")
        with pytest.raises(StoreError, match="this store is in use by ana"):
            Station(s, name="B", holder="ben")


def test_two_stations_never_share_a_plan_item(schema, pg_cluster):
    url = pg_cluster.new_db()
    stores = [TrialStore(url, schema) for _ in range(3)]
    try:
        plan = _plan(stores[0], objects=("cup", "dvd", "pump"), reps=1)
        sessions = [Session(s, Plan.load(s, plan.id), operator=f"op{k}",
                            station=Station(s, name=f"S{k}", holder=f"op{k}"))
                    for k, s in enumerate(stores)]
        held = [x.current.plan_item for x in sessions]
        assert len(set(held)) == 3 and None not in held
        from graspaff.store.leases import AHEAD
        leased = stores[0].leased_items(plan.id)
        for k, x in enumerate(sessions):   # the item on screen and AHEAD - 1 more, disjoint
            mine = {i for i, st in leased.items() if st == f"S{k}"}
            assert held[k] in mine and mine == set(x.station.held) and len(mine) == AHEAD
        labelled = []
        while any(x.current is not None for x in sessions):
            for x in sessions:
                if x.current is not None:
                    labelled.append(x.label(0).plan_item)
        assert sorted(labelled) == sorted(it.id for it in plan.items)  # each item once
        assert all(n == 1 for n in stores[0].plan_item_labels(plan.id).values())
        counts = stores[0].station_counts()
        assert [x.station.recorded for x in sessions] == [counts[f"S{k}"] for k in range(3)]
        sessions[0].tick()
        over = {i.station: i for i in stores[0].stations_overview(plan.id)}
        assert {k: v.labels for k, v in over.items()} == counts
    finally:
        for s in stores:
            s.close()


def test_a_dead_station_item_is_offered_again(schema, pg_cluster):
    url = pg_cluster.new_db()
    with TrialStore(url, schema) as a, TrialStore(url) as b:
        plan = _plan(a)
        dead = Station(a, name="A", holder="a", ttl=1.0)
        item = dead.take_item(plan.id, [it.id for it in plan.items])
        live = Station(b, name="B", holder="b", ttl=1.0)
        assert live.take_item(plan.id, [item]) is None   # held by A
        deadline = time.monotonic() + 30
        while live.take_item(plan.id, [item]) != item:   # A never beats again: it lapses
            assert time.monotonic() < deadline
            time.sleep(0.2)
        # A label from A on its lost item is still recorded, but unlinked (no double label).
        tid, linked = a.record_label((0,) * schema.n, object="cup", plan_item=item,
                                     uid="late", lease=dead.lease)
        assert linked is None and a.record(tid).plan_item is None


def test_outage_labels_go_to_the_journal_and_arrive_once(schema, pg_cluster, tmp_path):
    url = pg_cluster.new_db()
    with TrialStore(url, schema) as s:
        plan = _plan(s, objects=("cup", "dvd"), reps=1)
        st = Station(s, name="A", holder="a", journal=str(tmp_path / "j.sqlite"), beat=0)
        x = Session(s, plan, operator="a", station=st)
        x.label(0)
        pg_cluster.stop()
        try:
            recs = [x.label(1) for _ in range(3)]
            assert all(r.trial_id < 0 for r in recs) and len(st.journal) == 3
            assert "DATABASE UNREACHABLE" in x.station_status()
            assert x.tick() is None    # still away: said once
            with pytest.raises(StoreUnavailable, match="undo waits"):
                x.undo()
        finally:
            pg_cluster.start()
        said = x.tick()
        assert said == "the database is back; uploaded 3 journaled labels"
        assert len(st.journal) == 0 and s.count()["trials"] == 4
        assert st.journal.upload(s) == 0 and s.count()["trials"] == 4
        assert all(n == 1 for n in s.plan_item_labels(plan.id).values())
        assert x.undo().trial_id == st.resolve(recs[-1].trial_id) > 0


def test_journal_upload_is_exactly_once_when_the_ack_is_lost(schema, store_where, tmp_path):
    """The commit landed but the station never heard: the row stays journaled, and the
    upload finds its uid instead of adding it again."""
    from graspaff.store.journal import Journal
    with TrialStore(store_where, schema) as s:
        j = Journal(tmp_path / "j.sqlite")
        s.record_label((0,) * schema.n, object="cup", uid="lost-ack")
        j.add("lost-ack", {"codes": [0] * schema.n, "object": "cup"})
        j.add("new-one", {"codes": [1] * schema.n, "object": "cup"})
        assert j.upload(s) == 2 and s.count()["trials"] == 2 and len(j) == 0


def test_station_role_cannot_drop_tables(schema, pg_cluster):
    """docs/stations.md's roles: a station inserts labels and takes leases, nothing more."""
    import re
    from pathlib import Path

    import psycopg
    db = f"lab_{time.time_ns() % 10**9}"
    doc = (Path(__file__).resolve().parents[3] / "docs" / "stations.md").read_text()
    as_superuser, as_owner = (b.replace("graspaff_lab", db).replace("change-me-station", "st-pw")
                              .replace("change-me-owner", "ow-pw")
                              for b in re.findall(r"```sql\n(.*?)```", doc, re.S)[:2])

    def run(url, sql):
        with psycopg.connect(url, autocommit=True) as c:
            for stmt in [x for x in sql.split(";") if x.strip()]:
                c.execute(stmt)
    run(pg_cluster.url(), "DROP ROLE IF EXISTS graspaff_station; DROP ROLE IF EXISTS graspaff_owner")
    run(pg_cluster.url(), as_superuser)                       # the first block: the superuser
    url = pg_cluster.url(db, "graspaff_owner", "ow-pw")
    TrialStore(url, schema).close()                           # the owner creates the tables
    run(url, as_owner)                                        # the second block: the owner
    station = pg_cluster.url(db, "graspaff_station", "st-pw")
    with TrialStore.open(station) as s:
        s.check_usable()
        plan = Plan.active(s) or None
        st = Station(s, name="S1", holder="station role")
        s.record_label((0,) * schema.n, object="cup", uid="by-station", lease=st.lease)
        assert s.count()["trials"] == 1
        for bad in ("DROP TABLE trials", "DELETE FROM trials", "UPDATE trials SET note = 'x'",
                    "DELETE FROM retractions", "ALTER TABLE trials ADD COLUMN x TEXT"):
            with pytest.raises(psycopg.errors.InsufficientPrivilege):
                with psycopg.connect(station, autocommit=True) as c:
                    c.execute(bad)
        assert plan is None
    with TrialStore.open(url) as s:
        assert s.count()["trials"] == 1


def test_password_never_printed(schema, pg_cluster, tmp_path, capsys):
    from graspaff.cli import main
    from pg_cluster import ADMIN_PW
    url = pg_cluster.new_db()
    csv = tmp_path / "t.csv"
    assert main(["store", "import", str(__import__("graspaff.sources", fromlist=["x"])
                                         .bundled_trials_path()), "--store", url]) == 0
    assert main(["store", "export", str(csv), "--store", url]) == 0
    assert main(["store", "info", url]) == 0
    bad = url.replace(ADMIN_PW, ADMIN_PW + "-wrong")
    assert main(["store", "info", bad]) == 2
    assert main(["store", "info", url.rsplit(":", 1)[0] + ":1/x"]) == 2  # nobody listens
    out = capsys.readouterr()
    text = out.out + out.err
    assert ADMIN_PW not in text and "***@127.0.0.1" in text
    assert "the database cannot be reached" in out.err or "cannot open the store" in out.err


def test_missing_extra_is_one_line(tmp_path):
    code = ("import sys; sys.modules['psycopg'] = None\n"
            "from graspaff.cli import main\n"
            "sys.exit(main(['store', 'info', 'postgresql://u:pw@127.0.0.1:1/x']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        "graspaff store: postgresql://u:***@127.0.0.1:1/x: a PostgreSQL store needs the "
        "[postgres] extra (psycopg is not installed); install it with: "
        "pip install 'graspaff[postgres]'"]


def test_second_tui_is_refused_in_one_line_or_takes_over(tmp_path, capsys):
    """Hazard 4 of issue 22 on the command line: ``graspaff tui`` on a store in use."""
    import argparse

    from graspaff.cli import main
    from graspaff.tui.cmd_tui import configure, open_session
    p = argparse.ArgumentParser()
    configure(p)
    store = str(tmp_path / "s.sqlite")
    argv = ["--store", store, "--objects", "cup", "--reps-min", "1", "--reps-max", "1"]
    first, _ = open_session(p.parse_args([*argv, "--operator", "ana"]))
    try:
        assert main(["tui", *argv, "--operator", "ben"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "this store is in use by ana@" in err[0], err
        assert "since 20" in err[0] and "--take-over" in err[0]
        second, _ = open_session(p.parse_args([*argv, "--operator", "ben", "--take-over"]))
        with pytest.raises(LeaseLost, match="taken over by ben@"):
            first.label(0)
        assert second.label(0).trial_id > 0
        assert first.store.count()["trials"] == 1
        second.station.close()
        second.store.close()
    finally:
        first.store.close()


def test_a_killed_holder_that_is_not_reaped_yet_counts_as_dead():
    """A SIGKILLed TUI whose parent (tmux) has not reaped it is a zombie: kill(pid, 0) still
    succeeds, yet it will never write again, so its writer lease must not block a restart."""
    import subprocess
    import time
    from graspaff.store.leases import _alive
    p = subprocess.Popen(["sleep", "30"])
    try:
        assert _alive(p.pid)
        p.kill()
        for _ in range(100):          # until the kernel has made it a zombie
            if not _alive(p.pid):
                break
            time.sleep(0.02)
        assert os.path.exists(f"/proc/{p.pid}")   # not reaped: still in the process table
        assert not _alive(p.pid)
    finally:
        p.wait()
    assert not _alive(p.pid) and _alive(os.getpid())


def test_offline_stations_label_only_what_they_hold_and_progress_is_the_stores(schema, pg_cluster,
                                                                              tmp_path):
    """Two stations, the database away longer than their leases: each labels only the items
    it holds (disjoint), then says it waits; back online every journaled label links (the
    restart grace), no item twice, and each session's progress is the store's again."""
    from graspaff.store.leases import AHEAD
    url = pg_cluster.new_db()
    stores = [TrialStore(url, schema) for _ in range(2)]
    try:
        plan = _plan(stores[0], objects=("cup", "dvd", "pump"), reps=1)
        xs = [Session(s, Plan.load(s, plan.id), operator=f"op{k}",
                      station=Station(s, name=f"S{k}", holder=f"op{k}", ttl=1.0, beat=0,
                                      journal=str(tmp_path / f"j{k}.sqlite")))
              for k, s in enumerate(stores)]
        for x in xs:
            x.label(0)
        held = [set(x.station.held) for x in xs]
        assert not held[0] & held[1] and all(len(h) == AHEAD for h in held)
        pg_cluster.stop()
        offline: list[list[int]] = [[], []]
        try:
            time.sleep(2.5)      # longer than the ttl: every lease has expired by the clock
            for k, x in enumerate(xs):
                while x.current is not None:
                    offline[k].append(x.label(1).plan_item)
                assert x.station.waiting and "Waiting for the database" in x.idle_text()
                assert "waiting for the database" in x.station_status()
                with pytest.raises(StoreError, match="waiting for the database"):
                    x.label(0)
            assert set(offline[0]) == held[0] and set(offline[1]) == held[1]
        finally:
            pg_cluster.start()
        for x in xs:
            said = x.tick()
            assert said.startswith("the database is back; uploaded 3 journaled labels"), said
            assert "kept as extra" not in said
        labels = stores[0].plan_item_labels(plan.id)
        assert all(n == 1 for n in labels.values()) and len(labels) == 2 + 2 * AHEAD
        for x in xs:
            x.tick()
            assert x.progress.done == len(stores[0].done_items(plan.id))
            assert x.current is not None and x.current.plan_item not in labels
    finally:
        for s in stores:
            s.close()


def test_a_journaled_label_whose_item_was_labelled_elsewhere_is_kept_unlinked_and_named(
        schema, pg_cluster, tmp_path):
    from graspaff.tui.session.summary import summary_lines
    url = pg_cluster.new_db()
    with TrialStore(url, schema) as a, TrialStore(url) as b:
        plan = _plan(a, objects=("cup", "dvd"), reps=1)
        st = Station(a, name="A", holder="a", ttl=0.5, beat=0, journal=str(tmp_path / "j.sqlite"))
        x = Session(a, Plan.load(a, plan.id), operator="a", station=st)
        item = x.current.plan_item
        # A's label is journaled (as if its network were away), and its lease lapses
        st.offline = "test: the network is away"
        rec = x.label(0)
        assert rec.trial_id < 0 and x.progress.done == 1
        time.sleep(1.0)
        other = Station(b, name="B", holder="b")
        assert other.take_item(plan.id, [item]) == item
        b.record_label((1,) * schema.n, object="cup", plan_item=item, uid="b1", lease=other.lease)
        said = x.tick()
        assert "1 kept as extra trial, not linked" in said and f"plan item {item}" in said
        assert x.progress.done == len(a.done_items(plan.id)) == 1
        assert a.plan_item_labels(plan.id) == {item: 1}
        assert any("kept as extra trials" in ln and f"plan item {item}" in ln
                   for ln in summary_lines(x))


def test_items_given_back_are_free_at_once_and_a_restarted_station_inherits_its_own(schema,
                                                                                   pg_cluster):
    """Moving off items, releasing them and a restart under the same name (TEST-SURVIVORS:
    leases.py): what is given back is free for another station at once, not after the ttl;
    a station whose process is gone on this host is free at once and its successor holds
    the same items (its journal links to them)."""
    import socket
    url = pg_cluster.new_db()
    with TrialStore(url, schema) as a, TrialStore(url) as b:
        plan = _plan(a, objects=("cup", "dvd"), reps=1)
        ids = [it.id for it in plan.items]
        host = socket.gethostname()
        dead = Station(a, name="A", holder="a", host=host, pid=2**22 + 12345)   # no such pid
        first = dead.take_item(plan.id, ids)
        held = list(dead.held)
        assert first == ids[0] and held == ids[:3]
        moved = dead.take_item(plan.id, ids[5:])          # a new preference: the old go back
        assert moved == ids[5] and set(a.leased_items(plan.id)) == set(ids[5:8])
        other = Station(b, name="B", holder="b")
        assert other.take_item(plan.id, ids[:1]) == ids[0]  # at once, not after the ttl
        other.store.release_item(other.lease)
        assert ids[0] not in a.leased_items(plan.id)
        again = Station(a, name="A", holder="a2", host=host, pid=os.getpid())   # no take-over
        tokens = {r[0] for r in a.connection.execute(
            "SELECT lease_token FROM plan_items WHERE id IN (%s, %s, %s)" % tuple(ids[5:8]))}
        assert tokens == {again.lease.token}
        assert again.take_item(plan.id, ids[5:]) == ids[5]
