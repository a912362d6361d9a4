"""``follow`` on both backends (SQLite file, PostgreSQL URL), like the store's own tests: a
label reaches the table, a PostgreSQL id committed after a higher one is not skipped, the
status file says how stale the table is, and the database going away keeps the table."""

from __future__ import annotations

import json
from pathlib import Path
import threading
import time

import pytest

from graspaff.compiler.follow import Follower, FollowSettings, status_path
from graspaff.store import TrialStore
from graspaff.trials import Trial

from next_support import stir_data, stir_schema

FAST = FollowSettings(networks=("k2",), default="k2", structure_every=10_000)


def _fill(where, n=120):
    data = stir_data(n=n)
    with TrialStore(where, stir_schema()) as st:
        st.add_trials([Trial(codes=tuple(int(c) for c in row), object=name)
                       for row, name in zip(data.values, data.objects)])
        return [tuple(int(c) for c in data.values[0]), data.objects[0]]


def _labels(table):
    from graspaff.runtime.table.lookup import load_table
    t = load_table(table)
    return t.provenance["n_trials"], t.provenance["params"]["update"]["last_trial"]


def test_a_label_reaches_the_table_on_either_backend(store_where, tmp_path):
    codes, obj = _fill(store_where)
    table = tmp_path / "live.msgpack"
    f = Follower(store_where, table, FAST)
    try:
        f.start()
        assert _labels(table) == (120, 120)
        with TrialStore.open(store_where) as other:
            other.add_trial(codes, object=obj)
        deadline = time.monotonic() + 30
        while _labels(table)[0] == 120 and time.monotonic() < deadline:
            f.step()
        assert _labels(table) == (121, 121)
        st = json.loads(status_path(table).read_text())
        assert st["store_newest_trial"] == st["table_last_trial"] == 121
        assert st["store_reachable"] is True
        assert "password" not in json.dumps(st) and "s3cret" not in json.dumps(st)
        # `query --info`'s view of it is the server's INFO staleness under its own names
        from graspaff.runtime.commands.cmd_query import follow_info
        from graspaff.runtime.table.lookup import load_table
        fi = follow_info(load_table(table))
        assert fi["table_last_trial"] == fi["store_newest_trial"] == 121
        assert fi["store_reachable"] is True and 0 <= fi["checked_s_ago"] < 60
    finally:
        f.close()


def test_an_unfollowed_table_has_no_follow_info(tmp_path, monkeypatch):
    from graspaff.runtime.commands.cmd_query import follow_info
    from graspaff.runtime.table.lookup import load_table
    monkeypatch.chdir(tmp_path)
    t = load_table(Path(__file__).resolve().parents[3] / "tables" / "grasp.msgpack")
    assert follow_info(t) is None
    assert list(tmp_path.iterdir()) == []             # and nothing was written


def test_a_lower_id_committed_late_is_not_skipped_on_postgresql(pg_cluster, tmp_path):
    """Two stations' transactions: id 121 is taken first but commits after id 122."""
    url = pg_cluster.new_db()
    codes, obj = _fill(url)
    table = tmp_path / "live.msgpack"
    f = Follower(url, table, FAST)
    slow, fast = TrialStore.open(url), TrialStore.open(url)
    try:
        f.start()
        cj = slow._codes_json(codes)
        slow._db.begin()
        slow._db.execute("INSERT INTO trials (object, codes, operator, recorded_at, note) "
                         "VALUES (?, ?, 'slow', '2026-01-01T00:00:00+00:00', '')", (obj, cj))
        fast.add_trial(codes, object=obj)             # id 122, committed first
        deadline = time.monotonic() + 30
        while _labels(table)[0] == 120 and time.monotonic() < deadline:
            f.step()
        assert _labels(table) == (121, 122)
        slow._db.end(True)                            # id 121 becomes visible now
        while _labels(table)[0] == 121 and time.monotonic() < deadline:
            f.step()
        assert _labels(table) == (122, 122), "the late commit of id 121 was skipped"
    finally:
        slow.close()
        fast.close()
        f.close()


def test_an_outage_keeps_the_table_and_following_resumes(pg_cluster, tmp_path, caplog):
    url = pg_cluster.new_db()
    codes, obj = _fill(url)
    table = tmp_path / "live.msgpack"
    f = Follower(url, table, FollowSettings(networks=("k2",), default="k2",
                                            structure_every=10_000, poll=0.05))
    stop = threading.Event()
    th = threading.Thread(target=f.run, args=(stop,))
    th.start()
    try:
        deadline = time.monotonic() + 60
        while not table.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        # the follower's own connection dropped (what a restart of the server does to it)
        pg_cluster.admin("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE "
                         "application_name = 'graspaff' AND pid <> pg_backend_pid()")
        time.sleep(0.5)
        with TrialStore.open(url) as other:
            other.add_trial(codes, object=obj)
        while _labels(table)[0] == 120 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _labels(table)[0] == 121 and th.is_alive()
    finally:
        stop.set()
        th.join(timeout=10)
        f.close()
    said = " ".join(r.getMessage() for r in caplog.records)
    assert "s3cret" not in said


@pytest.mark.parametrize("bad", ["postgresq://lab:SECRET-pw@127.0.0.1:5/db",
                                 "postgresql:/lab:SECRET-pw@127.0.0.1:5/db",
                                 "postgres:lab:SECRET-pw@127.0.0.1/db"])
def test_follow_refuses_a_misspelt_url_in_one_line_without_its_password(bad, tmp_path, capsys):
    from graspaff.cli import main
    assert main(["follow", "--store", bad, "--table", str(tmp_path / "t.msgpack")]) == 2
    out, err = capsys.readouterr()
    assert "SECRET-pw" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "did you mean postgresql://" in lines[0] and "***" in lines[0]
    assert not (tmp_path / "t.msgpack").exists()


def test_a_restarted_follower_keeps_the_structures_and_answers_alike(tmp_path, caplog):
    """A follower started again on its table refits the saved structures instead of
    learning them (seconds): its first table answers exactly as a fresh learning's."""
    import logging

    from graspaff.runtime.table.lookup import load_table
    where = tmp_path / "s.sqlite"
    _fill(where, n=150)
    table = tmp_path / "live.msgpack"
    settings = FollowSettings(networks=("k2", "en"), default="k2", structure_every=10_000)
    f = Follower(where, table, settings)
    try:
        assert f.start().kind == "structure"
    finally:
        f.close()
    fresh = load_table(table)
    caplog.set_level(logging.INFO, logger="graspaff.follow")
    g = Follower(where, table, settings)
    try:
        assert g.start().kind == "parameters"
    finally:
        g.close()
    assert any("structures of the previous follower kept" in r.getMessage() for r in caplog.records)
    again = load_table(table)
    for net in range(len(fresh.networks)):
        for o in range(fresh.n_object_points):
            assert again.pda_raw(o, net) == fresh.pda_raw(o, net)
