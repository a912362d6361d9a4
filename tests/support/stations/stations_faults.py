"""The fault sweep: N station processes and one importer against one PostgreSQL, faults at
random moments (SIGKILL of a station, restart of the server, an outage), then every
guarantee checked against SQL. Used by tests/tui/stations/test_stations_faults.py and the benchmark."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

DRIVE = str(Path(__file__).parent / "stations_drive.py")


@dataclass
class SweepResult:
    labels: int = 0                 # station labels in the store at the end
    acked: int = 0
    journaled_acks: int = 0         # acknowledged while the database was away
    lost: int = 0                   # acknowledged but not in the store
    duplicates: int = 0             # one label stored twice
    unknown: int = 0                # a stored label no station tried
    double_items: int = 0           # plan items with two effective labels
    count_mismatch: list = field(default_factory=list)
    import_ok: bool = False
    faults: Counter = field(default_factory=Counter)
    seconds: float = 0.0


def _spawn(args, log):
    return subprocess.Popen([sys.executable, DRIVE, *args], stdout=subprocess.DEVNULL,
                            stderr=open(str(log) + ".err", "a"))


def sweep(cluster, tmp: Path, schema, *, objects, reps: int, stations: int = 4,
          kills: int = 1, restarts: int = 1, outages: int = 1, outage_s: float = 2.0,
          seed: int = 0, pause: float = 0.01, gap: tuple[float, float] = (0.3, 1.0),
          timeout: float = 600.0) -> SweepResult:
    from graspaff.store import TrialStore
    from graspaff.trials import read_trials_csv, write_trials_csv
    from graspaff.sources import bundled_trials_path
    from graspaff.tui.plan import Plan, PlanSettings
    from dataclasses import replace

    url = cluster.new_db("sweep")
    with TrialStore(url, schema) as s:
        plan = Plan.create(s, PlanSettings(tuple(objects), reps, reps, seed=seed))
    # The importer's file: the bundled trials under ids far above the stations' ids.
    imported = [replace(t, trial_id=10_000_000 + t.trial_id)
                for t in read_trials_csv(bundled_trials_path(), schema)]
    csv = tmp / "import.csv"
    write_trials_csv(csv, imported, schema, extra=("trial", "object", "operator", "recorded_at", "note"))
    names = [f"S{k + 1}" for k in range(stations)]
    logs = {n: tmp / f"{n}.log" for n in names}
    args = {n: ["station", url, n, str(tmp / f"journal-{n}.sqlite"), str(logs[n]), str(pause)]
            for n in names}
    t0 = time.monotonic()
    procs = {n: _spawn(args[n], logs[n]) for n in names}
    imp = _spawn(["importer", url, str(csv), str(tmp / "importer.log")], tmp / "importer.log")
    try:
        return _run(cluster, url, tmp, names, logs, args, procs, imp, plan, imported, t0,
                    kills=kills, restarts=restarts, outages=outages, outage_s=outage_s,
                    seed=seed, gap=gap, timeout=timeout)
    finally:
        for p in [*procs.values(), imp]:
            if p.poll() is None:
                p.kill()
                p.wait()


def _run(cluster, url, tmp, names, logs, args, procs, imp, plan, imported, t0, *, kills,
         restarts, outages, outage_s, seed, gap, timeout) -> SweepResult:
    from graspaff.store import TrialStore
    # Faults start once every station is labelling (start-up is seconds on a busy machine).
    while not all(logs[n].exists() and logs[n].read_text().count("\nack ") >= 3 for n in names):
        assert time.monotonic() - t0 < 120, "the stations never started labelling"
        time.sleep(0.1)
    rng = random.Random(seed)
    plan_faults = ["kill"] * kills + ["restart"] * restarts
    rng.shuffle(plan_faults)
    plan_faults += ["outage"] * outages   # last: during it the stations may finish the plan
    kills_of: Counter = Counter()
    res = SweepResult()
    for fault in plan_faults:
        time.sleep(rng.uniform(*gap))
        live = [n for n in names if procs[n].poll() is None]
        if fault == "kill":
            if not live:
                continue
            n = rng.choice(live)
            os.kill(procs[n].pid, signal.SIGKILL)
            procs[n].wait()
            kills_of[n] += 1
            procs[n] = _spawn(args[n], logs[n])
        elif fault == "restart":
            cluster.restart()
        else:
            cluster.stop("immediate")
            time.sleep(outage_s)
            cluster.start()
        res.faults[fault] += 1
    for p in [*procs.values(), imp]:
        left = max(1.0, timeout - (time.monotonic() - t0))
        try:
            p.wait(timeout=left)
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError(f"a process did not finish: see {tmp}/*.err")
        assert p.returncode == 0, open(str(tmp / "importer.log") + ".err").read() + "".join(
            open(str(logs[n]) + ".err").read() for n in names)
    res.seconds = time.monotonic() - t0

    tried: dict[str, set] = {n: set() for n in names}
    acked: dict[str, set] = {n: set() for n in names}
    for n in names:
        for line in logs[n].read_text().splitlines():
            kind, _, rest = line.partition(" ")
            uid = rest.split(" ")[0]
            if kind == "try":
                tried[n].add(uid)
            elif kind == "ack":
                acked[n].add(uid)
    with TrialStore.open(url) as s:
        rows = s.connection.execute(
            "SELECT uid, station FROM trials WHERE uid IS NOT NULL").fetchall()
        stored = Counter(u for u, _ in rows)
        by_station = Counter(st for _, st in rows)
        res.labels = len(rows)
        res.acked = sum(len(a) for a in acked.values())
        res.lost = sum(1 for n in names for u in acked[n] if u not in stored)
        res.duplicates = sum(c - 1 for c in stored.values())
        res.unknown = sum(1 for u, st in rows if u not in tried.get(st, ()))
        res.double_items = sum(1 for c in s.plan_item_labels(plan.id).values() if c > 1)
        for n in names:
            unacked_stored = sum(1 for u in tried[n] - acked[n] if u in stored)
            # every stored label of a station is one it acknowledged, or one whose commit
            # landed just before a SIGKILL of that very process took the acknowledgement
            if by_station[n] != len(acked[n]) + unacked_stored or unacked_stored > kills_of[n]:
                res.count_mismatch.append((n, by_station[n], len(acked[n]), unacked_stored))
        got = {t.trial_id: t for t in s.effective_trials() if t.trial_id >= 10_000_000}
        res.import_ok = all(t.trial_id in got and got[t.trial_id].codes == t.codes
                            and got[t.trial_id].object == t.object for t in imported)
        res.import_ok &= "import 2 0 %d" % len(imported) in (tmp / "importer.log").read_text()
    for n in names:
        j = tmp / f"journal-{n}.sqlite"
        if j.exists():
            import sqlite3
            left = sqlite3.connect(j).execute("SELECT COUNT(*) FROM pending").fetchone()[0]
            assert left == 0, f"{n}: {left} journaled labels never uploaded"
    res.journaled_acks = sum(1 for n in names for line in logs[n].read_text().splitlines()
                             if line.startswith("journal "))
    res.url = url
    return res
