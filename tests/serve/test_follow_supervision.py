"""The follower of ``serve --follow`` is supervised (runtime/commands/supervise.py): a
SIGKILLed follower is noticed at once, logged in one line, reaped and restarted; one that
keeps failing is reported and retried with backoff, not in a tight loop; INFO says how
stale the served table is. Then the real thing: ``serve --store URL --follow`` on
PostgreSQL, its follower killed, every byte it printed free of the password."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspaff.runtime.commands.supervise import Supervisor

from proto_support import ask_json_line, free_tcp_port

CHILD = ("import os, sys, time, pathlib; p = pathlib.Path(sys.argv[1]); "
         "p.write_bytes(os.urandom(8)); time.sleep(600)")


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] == b"Z"
    except OSError:
        return False


def test_a_killed_follower_is_noticed_at_once_reaped_and_restarted(tmp_path, caplog):
    table = tmp_path / "t.msgpack"
    sup = Supervisor([sys.executable, "-c", CHILD, str(table)], table, backoff=0.2, standby=False)
    caplog.set_level(logging.INFO, logger="graspaff.serve")
    sup.start_first(timeout=30)
    try:
        first = sup.child.pid
        t0 = time.monotonic()
        os.kill(first, signal.SIGKILL)
        while not any("stopped" in r.getMessage() for r in caplog.records):
            assert time.monotonic() - t0 < 2, "the exit was not noticed"
            time.sleep(0.01)
        noticed = time.monotonic() - t0
        assert noticed < 0.5
        lines = [r.getMessage() for r in caplog.records if "stopped" in r.getMessage()]
        assert lines == [lines[0]] and "killed by SIGKILL" in lines[0]
        assert not _zombie(first)
        while sup.child.pid == first or sup.state != "running":
            assert time.monotonic() - t0 < 5, "never restarted"
            time.sleep(0.02)
        assert sup.restarts == 1 and sup.status()["last_exit"] == "killed by SIGKILL"
    finally:
        sup.stop()
    assert sup.child.poll() is not None and not _zombie(sup.child.pid)


def test_a_follower_that_keeps_failing_is_reported_and_not_restarted_in_a_tight_loop(tmp_path, caplog):
    table = tmp_path / "t.msgpack"
    starts = tmp_path / "starts"
    # the first run writes the table and dies; every later one dies at once
    code = ("import sys, pathlib; s = pathlib.Path(sys.argv[2]); n = len(s.read_text()) "
            "if s.exists() else 0; s.write_text('x' * (n + 1)); "
            "pathlib.Path(sys.argv[1]).write_bytes(b'x') if n == 0 else None; "
            "import time; time.sleep(0.3 if n == 0 else 0); sys.exit(3)")
    sup = Supervisor([sys.executable, "-c", code, str(table), str(starts)], table,
                     backoff=0.05, max_backoff=1.5, give_up=3, standby=False)
    caplog.set_level(logging.INFO, logger="graspaff.serve")
    sup.start_first(timeout=30)
    try:
        t0 = time.monotonic()
        while sup.state != "failing":
            assert time.monotonic() - t0 < 10
            time.sleep(0.02)
        assert sup.status()["follower"] == "failing"
        errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
        assert errors and "keeps failing" in errors[0] and "exit 3" in errors[0]
        n = len(starts.read_text())
        time.sleep(1.0)   # within max_backoff of the report: no new start
        assert len(starts.read_text()) == n
    finally:
        sup.stop()


def _standby_of(parent: int, deadline: float) -> int:
    """The pid of ``parent``'s standby follower, alive on two looks 2 s apart (it must not
    die while it warms up: its imports once named a module that had been renamed)."""
    def standbys():
        out = set()
        for d in Path("/proc").iterdir():
            try:
                stat = (d / "stat").read_bytes().rsplit(b")", 1)[1].split()
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except (OSError, IndexError):
                continue
            if int(stat[1]) == parent and b"--standby" in cmd and stat[0] != b"Z":
                out.add(int(d.name))
        return out
    while time.monotonic() < deadline:
        first = standbys()
        time.sleep(2)
        kept = first & standbys()
        if kept:
            return kept.pop()
    raise AssertionError("no standby follower stayed up")


def test_serve_follows_a_postgresql_store_through_a_killed_follower(pg_cluster, tmp_path):
    from graspaff.schema import default_schema
    from graspaff.sources import bundled_trials_path
    from graspaff.store import TrialStore
    from graspaff.trials import read_trials_csv
    url = pg_cluster.new_db()
    schema = default_schema()
    trials = read_trials_csv(bundled_trials_path(), schema)
    with TrialStore(url, schema) as s:
        s.add_trials(trials[:300])
    port, table = free_tcp_port(), tmp_path / "live.msgpack"
    out, err = tmp_path / "out", tmp_path / "err"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--store", url, "--follow",
                             "--table", str(table), "--tcp", f"127.0.0.1:{port}"],
                            stdout=open(out, "w"), stderr=open(err, "w"), env=env)
    try:
        t0 = time.monotonic()
        while "listening" not in out.read_text():
            assert proc.poll() is None and time.monotonic() - t0 < 120, err.read_text()
            time.sleep(0.1)
        info = ask_json_line(port, {"q": "info"})["follow"]
        assert info["follower"] == "running" and info["served_last_trial"] == 300
        standby = _standby_of(proc.pid, deadline=time.monotonic() + 60)   # warm, waiting
        os.kill(info["pid"], signal.SIGKILL)
        with TrialStore.open(url) as s:
            s.add_trial(trials[300].codes, object=trials[300].object)
        while True:
            info = ask_json_line(port, {"q": "info"})["follow"]
            if info["served_last_trial"] == 301 and info["current"]:
                break
            assert time.monotonic() - t0 < 180, info
            time.sleep(0.2)
        assert info["restarts"] == 1 and info["last_exit"] == "killed by SIGKILL"
        assert info["pid"] == standby   # the warm standby took over, not a cold start
        assert info["store_newest_trial"] == 301 and info["store_reachable"] is True
        q = subprocess.run([sys.executable, "-m", "graspaff", "query", "--info", "--table",
                            str(table)], capture_output=True, text=True, timeout=60)
        assert "followed: last label in this table #301" in q.stdout
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    printed = out.read_text() + err.read_text()
    assert "follower stopped (killed by SIGKILL" in printed
    assert "starts afresh" not in printed   # the standby took over its warm trials and models
    assert pg_cluster.url().split(":")[2].split("@")[0] not in printed   # the password


def test_json_lines_number_networks_from_1_like_the_command_line(tmp_path):
    """One convention: "network": 1 is the first network, as `query --network 1`; the info
    answer's default_network counts from 1; 0 is refused naming what is allowed."""
    from graspaff.runtime.protocol.jsonlines import handle_json_line
    from graspaff.runtime.protocol.responder import Responder
    from graspaff.runtime.table.location import table_for_reading
    from graspaff.runtime.table.lookup import load_table
    table = load_table(table_for_reading(None).path)
    r = Responder(table)

    def ask(obj):
        return json.loads(handle_json_line(json.dumps(obj).encode() + b"\n", r))
    first = table.networks[0]
    by_number = ask({"q": "pda", "object": "dvd", "network": 1})
    by_name = ask({"q": "pda", "object": "dvd", "network": first})
    assert by_number["ok"] and by_number["raw"] == by_name["raw"]
    assert by_number["raw"] == list(table.pda_raw(table.object_index("dvd"), 0))
    zero = ask({"q": "pda", "object": "dvd", "network": 0})
    assert zero["error"] == "unknown_network" and "from 1" in zero["message"]
    assert f"1 {first}" in zero["message"]
    info = ask({"q": "info"})
    assert info["default_network"] == table.default_network + 1
    assert info["networks"][info["default_network"] - 1] == table.networks[table.default_network]


def test_a_restarted_server_answers_from_the_table_there_before_it_starts_its_follower(
        tmp_path, capsys, monkeypatch):
    """A table already beside the store (a server restarted): the server listens first and
    only then starts the follower, whose start (numpy, scipy, the trials) would otherwise
    take the CPU from the server's first answer; a first start waits for the follower."""
    import shutil

    from graspaff.cli import main
    from graspaff.schema import default_schema
    from graspaff.store import TrialStore
    store, table = tmp_path / "t.sqlite", tmp_path / "t.msgpack"
    TrialStore(store, default_schema()).close()
    shutil.copy(Path(__file__).resolve().parents[2] / "tables" / "grasp.msgpack", table)
    calls = []

    def start_first(self, timeout=600.0, *, wait=True):
        calls.append((wait, "listening" in capsys.readouterr().out))
    monkeypatch.setattr(Supervisor, "start_first", start_first)
    assert main(["serve", "--store", str(store), "--follow", "--table", str(table),
                 "--tcp", "127.0.0.1:0", "--duration", "0.1"]) == 0
    assert calls == [(False, True)]
    table.unlink()    # no table: the follower first, and its first table awaited
    calls.clear()
    assert main(["serve", "--store", str(store), "--follow", "--table", str(table),
                 "--tcp", "127.0.0.1:0", "--duration", "0.1"]) == 2   # (the patched one wrote none)
    assert calls == [(True, False)] and "cannot open the table" in capsys.readouterr().err


def test_a_killed_servers_follower_answers_on_its_socket_until_a_successor_takes_over(tmp_path):
    """serve --follow SIGKILLed: its follower, which inherited the listening socket, answers
    on it at once (labels still reach the answers) without waiting for a new server's
    start; a new server binds the same port meanwhile, and the old follower stops once the
    new one's follower took over."""
    from graspaff.schema import default_schema
    from graspaff.sources import bundled_trials_path
    from graspaff.store import TrialStore
    from graspaff.trials import read_trials_csv
    schema = default_schema()
    trials = read_trials_csv(bundled_trials_path(), schema)
    store, table, port = tmp_path / "t.sqlite", tmp_path / "t.msgpack", free_tcp_port()
    with TrialStore(store, schema) as s:
        s.add_trials(trials[:150])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def serve(k):
        out = tmp_path / f"out{k}"
        p = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--store", str(store),
                              "--follow", "--tcp", f"127.0.0.1:{port}"],
                             stdout=open(out, "w"), stderr=open(tmp_path / f"err{k}", "w"), env=env)
        t0 = time.monotonic()
        while "listening" not in out.read_text():
            assert p.poll() is None and time.monotonic() - t0 < 120, (tmp_path / f"err{k}").read_text()
            time.sleep(0.05)
        return p

    first = serve(1)
    second = None
    try:
        old = ask_json_line(port, {"q": "info"})["follow"]["pid"]
        first.kill()
        first.wait()
        info = ask_json_line(port, {"q": "info"})     # nobody restarted the server yet
        assert info["ok"] and info["follow"]["server"] == "gone" and info["follow"]["pid"] == old
        with TrialStore.open(store) as s:
            s.add_trial(trials[150].codes, object=trials[150].object)
        t0 = time.monotonic()
        while ask_json_line(port, {"q": "info"})["follow"]["served_last_trial"] != 151:
            assert time.monotonic() - t0 < 60
            time.sleep(0.1)
        second = serve(2)                   # binds the port the old follower answers on
        t0 = time.monotonic()
        while Path(f"/proc/{old}").exists() and not _zombie(old):
            assert time.monotonic() - t0 < 90, "the old follower did not stop"
            time.sleep(0.1)
        info = ask_json_line(port, {"q": "info"})["follow"]
        assert info.get("server") is None and info["served_last_trial"] == 151
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout=30)
    err = (tmp_path / "err1").read_text()
    assert "answers on its socket" in err and "a successor took over" in err
