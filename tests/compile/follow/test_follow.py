"""Answers that follow the labels: a label committed to the store reaches the served answers
(parameters refit, structure kept), the swap is atomic for the responder, a structure
re-learn says which networks changed; on the stir schema (actions declared before objects,
12 actions, three effects)."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from graspaff.compiler.follow import Follower, FollowSettings
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.table.reload import TableHolder
from graspaff.store import TrialStore
from graspaff.trials import Trial

from next_support import stir_data, stir_schema

TIMEOUT = 60.0   # generous: the behaviour is "it arrives", bench_follow.py measures how fast


@pytest.fixture()
def store(tmp_path):
    data = stir_data(n=200)
    path = tmp_path / "stir.sqlite"
    with TrialStore(path, stir_schema()) as st:
        st.add_trials([Trial(codes=tuple(int(c) for c in row), object=name)
                       for row, name in zip(data.values, data.objects)])
    return path


def other_at(path, trial_id):
    with TrialStore.open(path) as s:
        return next(t.recorded_at for t in s.all_trials() if t.trial_id == trial_id)


def _stability(responder, table, obj, action):
    layout = responder.layout
    req = P.StabilityRequest(seq=1, object_id=layout.catalog_id(obj), action=action)
    (off, data), = responder.handle(*P.encode_request(req, layout))
    return P.decode_response(off, data, layout)


def test_a_label_reaches_the_served_answers(store, tmp_path):
    table = tmp_path / "live.msgpack"
    f = Follower(store, table, FollowSettings(networks=("k2", "en"), default="k2",
                                              structure_every=10_000))
    try:
        first = f.start()
        assert first.kind == "structure" and table.exists()
        holder = TableHolder(table)
        r = Responder(holder)
        before = _stability(r, holder.table, "jar", (1, 1, 0))
        assert holder.table.provenance["n_trials"] == 200
        schema = stir_schema()
        codes = [0] * schema.n
        for name, v in {"tool": 1, "speed": 1, "hand": 0, "liquid": 2, "volume": 0,
                        "splash": 1, "mixed": 2, "noise": 1}.items():
            codes[schema.index(name)] = v
        with TrialStore.open(store) as other:       # another process's connection
            other.add_trial(codes, object="jar")
        deadline = time.monotonic() + TIMEOUT
        after = before
        while time.monotonic() < deadline and after.status >> 4 == before.status >> 4:
            f.step()
            holder.maybe_reload()
            after = _stability(r, holder.table, "jar", (1, 1, 0))
        assert after.status >> 4 == (before.status >> 4) + 1, "the label never reached the answers"
        assert holder.table.provenance["n_trials"] == 201
        assert after.probs != before.probs
        update = holder.table.provenance["params"]["update"]
        last_at = update.pop("last_recorded_at")
        assert update == {"kind": "parameters", "labels": 201, "structure_changed": [],
                          "last_trial": 201}
        assert last_at == other_at(store, 201)
        assert f.step() is None                      # nothing new: nothing written
    finally:
        f.close()


def test_a_retraction_follows_too_and_structure_relearn_says_what_changed(store, tmp_path):
    table = tmp_path / "live.msgpack"
    f = Follower(store, table, FollowSettings(networks=("k2", "en"), default="k2",
                                              structure_every=10_000))
    try:
        f.start()
        with TrialStore.open(store) as other:
            other.retract(1, reason="test")
        assert f.step().labels == 199
        f.request_structure()
        f.step()                                     # starts the background job
        deadline = time.monotonic() + TIMEOUT
        u = None
        while time.monotonic() < deadline:
            u = f.step()
            if u is not None and u.kind == "structure":
                break
            time.sleep(0.02)
        assert u is not None and u.kind == "structure"
        assert set(u.structure_changed) <= {"k2", "en"}
        from graspaff.runtime import load_table
        assert load_table(table).provenance["params"]["update"]["kind"] == "structure"
    finally:
        f.close()


def test_no_answer_mixes_two_tables(store, tmp_path):
    """Readers hammer the responder while the follower swaps tables: every NEXT_SET answer
    equals the answer of one of the tables written (the table is read once per request)."""
    table = tmp_path / "live.msgpack"
    f = Follower(store, table, FollowSettings(networks=("k2",), default="k2",
                                              structure_every=10_000))
    try:
        f.start()
        holder = TableHolder(table)
        r = Responder(holder, fast_path=False, cache_size=0)
        frame = bytes([3, 0xFF, 1, 0, 0x1F, 0, 0, 0])       # explore among all 5 objects
        seen_tables = [holder.table]
        got: list = []
        stop = threading.Event()

        def reader():
            while not stop.is_set():
                got.append(r.handle(P.NEXT_SET, frame))
        th = threading.Thread(target=reader)
        th.start()
        schema = stir_schema()
        try:
            for k in range(4):
                with TrialStore.open(store) as other:
                    other.add_trial([k % c for c in schema.cards], object="")
                if f.step() is not None and holder.maybe_reload():
                    seen_tables.append(holder.table)
        finally:
            stop.set()
            th.join()
        assert len(seen_tables) >= 3 and got
        allowed = {tuple(Responder(t, fast_path=False).handle(P.NEXT_SET, frame)[0][1][1:])
                   for t in seen_tables}
        # generation differs per table; compare the rest of the frame
        assert {tuple(a[0][1][2:]) for a in got} <= {x[1:] for x in allowed}
    finally:
        f.close()


def test_follow_and_serve_follow_refuse_bad_input_with_one_line(tmp_path, capsys):
    from graspaff.cli import main
    assert main(["follow", "--store", str(tmp_path / "none.sqlite"), "--table", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such trial store" in err[0] and "none.sqlite" in err[0]
    assert main(["serve", "--follow", "--tcp", "127.0.0.1:0", "--duration", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--store and --follow go together" in err[0]
    (tmp_path / "dir.sqlite").mkdir()
    assert main(["serve", "--store", str(tmp_path / "dir.sqlite"), "--follow", "--duration", "0"]) == 2
    assert "no such trial store" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_the_report_draws_the_exploration_figure_only_with_the_bench_data(tmp_path):
    """The bench's --out (its own summarise on a made-up run) draws the report's figure;
    the format of the bench before its baselines existed draws nothing."""
    import json
    import sys
    from pathlib import Path

    from graspaff.compiler.report.exploration import DATA_NAME, report_figures
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "learn"))
    from bench_exploration import summarise
    assert report_figures(tmp_path) == []
    (tmp_path / DATA_NAME).write_text(json.dumps({"settings": {}, "schemas": {}}))
    assert report_figures(tmp_path) == []
    ns = range(1, 46)                       # the budget points 8, 15, 30, 45 among them
    curves = {p: [[[n, 1.0 + k / n + 0.01 * s] for n in ns] for s in range(6)]
              for k, p in enumerate(("design", "round_robin", "random", "choice", "oracle"))}
    curves["choice"] = [[[n, 0.9 + 0.5 / n] for n in ns] for _ in range(6)]
    summ = summarise("stir", "k2", list(range(6)), 30, curves, 0.8, 5)
    assert summ["policies"]["choice"]["never"] == 0
    assert summ["policies"]["choice"]["at_or_below_round_robin"]["50%"] == 1.0
    (tmp_path / DATA_NAME).write_text(json.dumps({"settings": {}, "runs": [
        {"summary": summ, "curves": curves, "objects": 5, "actions": 12}]}))
    (cap, rel), = report_figures(tmp_path)
    assert "stir/k2 choice" in cap and (tmp_path / rel).stat().st_size > 1000


def test_follow_relearns_on_sigusr1_and_stops_on_sigterm_and_ctrl_c(store, tmp_path):
    """The command's signals: SIGUSR1 asks for a structure re-learn (the handler only raises
    a flag), SIGTERM stops with 0, Ctrl-C with 130; never a traceback."""
    import os
    import signal
    import subprocess
    import sys
    for stop_with, rc in ((signal.SIGTERM, 0), (signal.SIGINT, 130)):
        table = tmp_path / f"live-{stop_with}.msgpack"
        proc = subprocess.Popen([sys.executable, "-m", "graspaff", "follow", "--store", str(store),
                                 "--table", str(table), "--networks", "k2", "--default", "k2",
                                 "--poll", "0.1"], stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            deadline = time.monotonic() + TIMEOUT
            while not table.exists() and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.05)
            assert table.exists()
            if stop_with == signal.SIGTERM:
                proc.send_signal(signal.SIGUSR1)
                time.sleep(1.5)             # a structure job of 200 trials takes well under this
            proc.send_signal(stop_with)
            _, err = proc.communicate(timeout=TIMEOUT)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == rc, err
        assert "Traceback" not in err
        if stop_with == signal.SIGTERM:
            assert err.count("structure update") >= 2, err   # the first table, then SIGUSR1's
        assert os.path.getsize(table) > 0


def test_follow_takes_its_networks_and_default_as_build_does(store, tmp_path, capsys):
    """`--networks en` alone: en is its own default (before: "default network 'dp' is not
    among the networks built"); `--default` a name or a 1-based index; an unknown network
    or index is one line naming what is allowed."""
    from graspaff.cli import main
    from graspaff.runtime.table.lookup import load_table
    out = tmp_path / "t.msgpack"
    assert main(["follow", "--store", str(store), "--table", str(out), "--networks", "en",
                 "--duration", "0", "-q"]) == 0
    t = load_table(out)
    assert t.networks == ("en",) and t.networks[t.default_network] == "en"
    assert main(["follow", "--store", str(store), "--table", str(out), "--networks", "en,k2",
                 "--default", "2", "--duration", "0", "-q"]) == 0
    t = load_table(out)
    assert t.networks[t.default_network] == "k2"
    capsys.readouterr()
    for bad, said in ((["--networks", "en,xx"], "unknown network 'xx'; allowed: dp, dpmcmc"),
                      (["--networks", "en", "--default", "3"], "--default 3: allowed 1..1")):
        assert main(["follow", "--store", str(store), "--table", str(out), *bad,
                     "--duration", "0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and said in err[0], err


def test_follow_quiet_keeps_its_update_lines_to_itself(store, tmp_path, caplog):
    """The update lines are INFO, on by default (a follower is watched by them); `-q` turns
    them off as it does for every command (before, `follow -q` still printed them)."""
    from graspaff.cli import main
    out = tmp_path / "t.msgpack"
    args = ["follow", "--store", str(store), "--table", str(out), "--networks", "en",
            "--duration", "0"]
    assert main(args) == 0
    assert any(r.name == "graspaff.follow" and r.levelno == logging.INFO
               and "update:" in r.getMessage() for r in caplog.records)
    caplog.clear()
    assert main([*args, "-q"]) == 0
    assert not [r for r in caplog.records if r.levelno < logging.WARNING]
    before = logging.getLogger().level
    try:
        assert main(["-vv", *args]) == 0             # -v asks for more, and keeps it
        assert logging.getLogger().getEffectiveLevel() == logging.DEBUG
    finally:
        logging.getLogger().setLevel(before)
