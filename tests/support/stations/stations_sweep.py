"""The judged station sweep (issue 35): 4 stations and an importer on one PostgreSQL, with
``graspaff serve --store URL --follow`` running throughout, through two long outages,
SIGKILLs of stations, of the follower and of the server, and ``pg_terminate_backend`` of
every station's backend once; then every guarantee checked against SQL and every byte the
processes printed searched for the password. Used by tests/bench/store/bench_station_faults.py
(``--judged``); too long for the test suite.

What it measures:

* labels: acknowledged but lost, uids stored twice, plan items with two effective labels,
  and plan items that two stations labelled (their acknowledged labels, linked or kept as
  extra trials, online or offline — from each station's log of the item it labelled);
* progress: after every reconnect, how long until the station's done items equal SQL's
  (the station logs it, limit 5 s);
* the follower: restarted after each kill (the server's INFO), and for every trial the
  time from its commit (``pg_xact_commit_timestamp``: the cluster runs with
  ``track_commit_timestamp``) to the first INFO answer whose served table holds it
  (:func:`served_lags`; the judged figure counts from the commit, or from the database's
  return when an outage came between the commit and the answer — a label committed while
  the *server* is down or restarting counts from its commit: no excuse for a restart);
* secrets: for each bad URL form, the commands' output, and every log, grepped for the
  password.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from proto_support import ask_json_line, free_tcp_port

DRIVE = str(Path(__file__).parent / "stations_drive.py")


@dataclass
class Judged:
    seed: int = 0
    labels: int = 0
    acked: int = 0
    journaled: int = 0
    lost: int = 0
    duplicates: int = 0
    double_linked: int = 0
    two_stations: int = 0
    extra_trials: int = 0
    syncs: list = field(default_factory=list)          # seconds to SQL-equal progress
    sync_fail: int = 0
    faults: Counter = field(default_factory=Counter)
    follower_restarts: int = 0
    follower_kills: int = 0
    lag: list = field(default_factory=list)             # commit → served, seconds
    lag_db_up: list = field(default_factory=list)       # judged: from commit or the database's return
    lag_restart: list = field(default_factory=list)     # … of labels committed around a server restart
    lag_up: list = field(default_factory=list)          # … of the others
    follower_back: list = field(default_factory=list)   # kill → restarted follower's next table, s
    server_back: list = field(default_factory=list)     # kill → new server's follower's table, s
    server_answer: list = field(default_factory=list)   # kill → the new server's first INFO, s
    mixed: int = 0
    leaks: list = field(default_factory=list)
    crashes: list = field(default_factory=list)         # (station, exit status, its last error)
    waits: int = 0
    seconds: float = 0.0


def _ask(port: int, obj: dict, timeout: float = 2.0) -> dict | None:
    """The server's answer, or None while it is down or restarting."""
    try:
        return ask_json_line(port, obj, timeout)
    except (OSError, ValueError):
        return None


class Server:
    """``graspaff serve --store URL --follow`` as a process, restartable."""

    def __init__(self, url: str, tmp: Path):
        self.url, self.tmp = url, tmp
        self.port = free_tcp_port()
        self.table = tmp / "live.msgpack"
        self.proc = None
        self.starts = 0

    def start(self, timeout: float = 300.0) -> None:
        self.starts += 1
        out = open(self.tmp / f"serve-{self.starts}.out", "w")
        err = open(self.tmp / f"serve-{self.starts}.err", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "graspaff", "serve", "--store", self.url, "--follow",
             "--table", str(self.table), "--tcp", f"127.0.0.1:{self.port}",
             "--structure-every", "1000000"],
            stdout=out, stderr=err, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        t0 = time.monotonic()
        # this process listening (a killed server's follower may be answering meanwhile)
        while "listening" not in (self.tmp / f"serve-{self.starts}.out").read_text() or \
                _ask(self.port, {"q": "info"}, 0.5) is None:
            if self.proc.poll() is not None or time.monotonic() - t0 > timeout:
                raise AssertionError(f"serve did not start: {(self.tmp / f'serve-{self.starts}.err').read_text()[-2000:]}")
            time.sleep(0.02)

    def kill(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Prober(threading.Thread):
    """Asks INFO every ``every`` seconds: (time, served trials, table checksum, follow)."""

    def __init__(self, server: Server, every: float = 0.05):
        super().__init__(daemon=True)
        self.server, self.every = server, every
        self.seen: list[tuple[float, int, str]] = []
        self.pids: set[int] = set()
        self.restarts = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            a = _ask(self.server.port, {"q": "info"}, 1.0)
            t = time.time()
            if a and a.get("ok") and isinstance(a.get("follow"), dict):
                f = a["follow"]
                if f.get("served_trials") is not None:
                    self.seen.append((t, int(f["served_trials"]), a.get("sha256", "")))
                if f.get("pid"):
                    self.pids.add(int(f["pid"]))
                self.restarts = max(self.restarts, int(f.get("restarts") or 0))
            self.stop.wait(self.every)


def read_status_pid(table: Path):
    """The pid of the follower that last wrote the table's status file (its first look)."""
    try:
        return json.loads(Path(str(table) + ".follow.json").read_text()).get("pid")
    except (OSError, ValueError):
        return None


def _spawn(args, log):
    return subprocess.Popen([sys.executable, DRIVE, *args], stdout=open(str(log) + ".out", "a"),
                            stderr=open(str(log) + ".err", "a"))


def _bad_urls(cluster, tmp: Path, password: str) -> list[tuple[str, str]]:
    """Every command that takes a store, with each bad URL form; (form, output file)."""
    host = f"127.0.0.1:{cluster.port}"
    forms = {"misspelt scheme": f"postgresq://graspaff_admin:{password}@{host}/postgres",
             "one slash": f"postgresql:/graspaff_admin:{password}@{host}/postgres",
             "no slashes": f"postgres:graspaff_admin:{password}@{host}/postgres",
             "wrong password": f"postgresql://graspaff_admin:{password}-x@{host}/postgres",
             "nobody listens": f"postgresql://graspaff_admin:{password}@127.0.0.1:1/postgres"}
    out = []
    for form, url in forms.items():
        path = tmp / f"badurl-{form.replace(' ', '-')}.txt"
        with open(path, "w") as f:
            csv = str(tmp / "import.csv")
            for cmd in (["store", "info", url], ["store", "import", csv, "--store", url],
                        ["build", "--store", url, "--out", str(tmp / "x.msgpack")],
                        ["follow", "--store", url, "--table", str(tmp / "x.msgpack")],
                        ["serve", "--store", url, "--follow", "--table", str(tmp / "x.msgpack"),
                         "--tcp", "127.0.0.1:0", "--duration", "1"],
                        ["tui", "--store", url, "--station", "x"]):
                r = subprocess.run([sys.executable, "-m", "graspaff", *cmd], capture_output=True,
                                   text=True, timeout=120, stdin=subprocess.DEVNULL)
                f.write(f"$ graspaff {' '.join(cmd[:2])} … (exit {r.returncode})\n{r.stdout}{r.stderr}")
        out.append((form, str(path)))
    return out


def judged_sweep(cluster, tmp: Path, schema, *, seed: int, reps: int = 4, stations: int = 4,
                 outages: int = 2, outage_s: float = 30.0, kills: int = 12,
                 pause: float = 0.15, gap: tuple[float, float] = (2.0, 5.0),
                 tmux: bool = False) -> Judged:
    """The sweep (see the module); ``tmux``: the stations are real TUIs in tmux windows
    (stations_tmux.py: keys in, progress and acknowledgements read from the screen)."""
    from dataclasses import replace

    from graspaff.sources import bundled_trials_path
    from graspaff.store import TrialStore
    from graspaff.trials import read_trials_csv, write_trials_csv
    from graspaff.tui.plan import Plan, PlanSettings
    import pg_cluster

    res = Judged(seed=seed)
    t_start = time.monotonic()
    rng = random.Random(seed)
    url = cluster.new_db("judged")
    catalog = tuple(o.name for o in schema.catalog)
    with TrialStore(url, schema) as s:
        plan = Plan.create(s, PlanSettings(catalog, reps, reps, seed=seed))
        s.add_trials(read_trials_csv(bundled_trials_path(), schema)[:200])   # the first table
    imported = [replace(t, trial_id=10_000_000 + t.trial_id)
                for t in read_trials_csv(bundled_trials_path(), schema)]
    csv = tmp / "import.csv"
    write_trials_csv(csv, imported, schema, extra=("trial", "object", "operator", "recorded_at", "note"))

    server = Server(url, tmp)
    server.start()
    prober = Prober(server)
    prober.start()
    names = [f"S{k + 1}" for k in range(stations)]
    logs = {n: tmp / f"{n}.log" for n in names}
    args = {n: ["station", f"{url}?application_name=graspaff-{n}", n,
                str(tmp / f"journal-{n}.sqlite"), str(logs[n]), str(pause)] for n in names}
    fleet = None
    if tmux:
        from stations_tmux import TuiFleet

        def sql_done():
            with TrialStore.open(url) as s:
                return len(s.done_items(plan.id))
        fleet = TuiFleet(tmp, lambda n: f"{url}?application_name=graspaff-{n}", names, sql_done,
                         pause=pause)
        procs = {}
    else:
        procs = {n: _spawn(args[n], logs[n]) for n in names}
    imp = None
    down: list[tuple[float, float]] = []     # (from, to) wall times: the database down
    server_down: list[tuple[float, float]] = []   # … the server killed until it answers again
    events: list[tuple[float, str, float]] = []   # (start, fault, end)

    def live(n):
        return fleet.live(n) if fleet else procs[n].poll() is None

    def reaped(n):
        """A station that ended by itself with an error: recorded, and started again."""
        if fleet:   # a TUI that ended by itself: its pane's exit status file
            ex = tmp / f"{n}.exit"
            codes = ex.read_text().split() if ex.exists() else []
            bad = [c for c in codes if c not in ("0", "137")]   # 137: our SIGKILL
            if len(bad) > sum(1 for c in res.crashes if c[0] == n):
                res.crashes.append((n, bad[-1], "tui exited"))
            return
        code = procs[n].poll()
        if code not in (None, 0):
            err = (Path(str(logs[n]) + ".err").read_text(errors="replace").strip().splitlines()
                   or ["?"])[-1]
            res.crashes.append((n, code, err[:300]))
            procs[n] = _spawn(args[n], logs[n])
    try:
        t0 = time.monotonic()
        while not all(logs[n].exists() and len(re.findall(r"\nack", logs[n].read_text())) >= 3
                      for n in names):
            assert time.monotonic() - t0 < 180, "the stations never started labelling"
            time.sleep(0.2)
        # The faults: `kills` SIGKILLs (stations, 2 of the follower, 2 of the server), each
        # station's backend terminated once, `outages` outages; shuffled, the importer in between.
        killed = ["follower", "follower", "server", "server"]
        killed += ["station"] * (kills - len(killed))
        faults = [("kill", k) for k in killed] + [("terminate", n) for n in names]
        rng.shuffle(faults)
        step = max(1, len(faults) // (outages + 1))
        for k in range(outages):
            faults.insert((k + 1) * step + k, ("outage", ""))
        faults.insert(len(faults) // 3, ("import", ""))
        for kind, what in faults:
            time.sleep(rng.uniform(*gap))
            for n in names:
                reaped(n)
            now = time.time()
            if kind == "outage":
                cluster.stop("immediate")
                time.sleep(outage_s)
                cluster.start()
                down.append((now, time.time()))
            elif kind == "import":
                imp = _spawn(["importer", url, str(csv), str(tmp / "importer.log")], tmp / "importer.log")
            elif kind == "terminate":
                cluster.admin("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE "
                              f"application_name = 'graspaff-{what}'")
            elif what == "station":
                alive = [n for n in names if live(n)]
                if not alive:
                    continue
                n = rng.choice(alive)
                if fleet:
                    if not fleet.kill(n):
                        continue
                else:
                    os.kill(procs[n].pid, signal.SIGKILL)
                    procs[n].wait()
                    procs[n] = _spawn(args[n], logs[n])
            elif what == "follower":
                info = _ask(server.port, {"q": "info"})
                pid = (info or {}).get("follow", {}).get("pid")
                if not pid:
                    continue
                os.kill(int(pid), signal.SIGKILL)
                res.follower_kills += 1
                t_kill = time.time()
                while True:   # until the restarted follower serves again
                    f = (_ask(server.port, {"q": "info"}) or {}).get("follow") or {}
                    if f.get("follower") == "running" and f.get("pid") != pid and \
                            read_status_pid(server.table) not in (None, pid):
                        break
                    if time.time() - t_kill > 120:
                        raise AssertionError("the follower was not restarted")
                    time.sleep(0.05)
                res.follower_back.append(time.time() - t_kill)
            else:   # the server
                t_kill = time.time()
                old = read_status_pid(server.table)
                server.kill()
                server.start()          # issued the moment the kill is reaped
                res.server_answer.append(time.time() - t_kill)
                while read_status_pid(server.table) in (None, old):   # its follower's first look
                    assert time.time() - t_kill < 300, "the new server's follower never wrote"
                    time.sleep(0.05)
                server_down.append((t_kill, time.time()))
                res.server_back.append(time.time() - t_kill)
            res.faults[f"{kind} {what}".strip()] += 1
            events.append((now, f"{kind} {what}".strip(), time.time()))
        end = time.monotonic() + 900
        while any(live(n) or (not fleet and procs[n].returncode not in (0,)) for n in names):
            for n in names:
                reaped(n)
            assert time.monotonic() < end, "the stations did not finish"
            time.sleep(0.5)
        if imp is not None:
            imp.wait(timeout=300)
        # the follower catches up: its served table holds every trial
        with TrialStore.open(url) as s:
            total = s.count()["effective"]
        t0 = time.monotonic()
        while not prober.seen or prober.seen[-1][1] < total:
            assert time.monotonic() - t0 < 120, f"served {prober.seen[-1:]} of {total}"
            time.sleep(0.2)
        time.sleep(0.3)
    finally:
        prober.stop.set()
        prober.join(timeout=5)
        if fleet:
            fleet.close()
        for p in [*procs.values(), *([imp] if imp else [])]:
            if p.poll() is None:
                p.kill()
                p.wait()
        info = _ask(server.port, {"q": "info"}) or {}
        server.stop()
    res.follower_restarts = int((info.get("follow") or {}).get("restarts") or 0)
    res.seconds = time.monotonic() - t_start

    # --- the checks -------------------------------------------------------------------------
    acked: dict[str, dict[str, int | None]] = {n: {} for n in names}
    tried: dict[str, dict[str, int | None]] = {n: {} for n in names}
    for n in ([] if fleet else names):   # (the TUIs' logs: read_tui_logs below)
        for line in logs[n].read_text().splitlines():
            parts = line.split(" ")
            if parts[0] == "try":
                tried[n][parts[1]] = None if parts[2] == "None" else int(parts[2])
            elif parts[0] == "ack":
                acked[n][parts[1]] = None if parts[3] == "None" else int(parts[3])
            elif parts[0] == "journal":
                res.journaled += 1
            elif parts[0] == "sync":
                if parts[1] == "ok":
                    res.syncs.append(float(parts[2]))
                else:
                    res.sync_fail += 1
            elif parts[0] == "waiting":
                res.waits += 1
    with TrialStore.open(url) as s:
        lost_unseen = 0
        if fleet:   # the TUIs' screens read back (stations_tmux.read_tui_logs)
            from stations_tmux import read_tui_logs
            acked, tried, got = read_tui_logs(logs, s, plan)
            res.journaled, res.syncs, res.sync_fail = got["journaled"], got["syncs"], got["sync_fail"]
            res.waits, lost_unseen = got["waits"], got["lost"]
        rows = s.connection.execute(
            "SELECT uid, station, plan_item FROM trials WHERE uid IS NOT NULL").fetchall()
        stored = Counter(u for u, _, _ in rows)
        linked_of = {u: item for u, _, item in rows}
        res.labels = len(rows)
        res.acked = sum(len(a) for a in acked.values())
        res.lost = lost_unseen + sum(1 for n in names for u in acked[n] if u not in stored)
        res.duplicates = sum(c - 1 for c in stored.values())
        res.double_linked = sum(1 for c in s.plan_item_labels(plan.id).values() if c > 1)
        res.extra_trials = sum(1 for n in names for u, item in tried[n].items()
                               if item is not None and u in stored and linked_of[u] is None)
        # every label a station made of a plan item — acknowledged, or committed just before
        # a SIGKILL took the acknowledgement — linked or kept as an extra trial
        by_item: dict[int, set] = defaultdict(set)
        for n in names:
            for u, item in tried[n].items():
                if item is not None and (u in acked[n] or u in stored):
                    by_item[item].add(n)
        res.two_stations = sum(1 for v in by_item.values() if len(v) > 1)
        commits = [float(r[0]) for r in s.connection.execute(
            "SELECT extract(epoch from pg_xact_commit_timestamp(xmin)) FROM trials "
            "ORDER BY 1")]
    for c, served in served_lags(commits, prober.seen):
        res.lag.append(max(0.0, served - c))
        # the database down between the commit and the answer: from its return
        start = max([c, *(b for a, b in down if a <= served and b >= c)])
        lag = max(0.0, served - start)
        res.lag_db_up.append(lag)
        if any(a - 1.0 <= c <= b for a, b in server_down):
            res.lag_restart.append(lag)
        else:
            res.lag_up.append(lag)
    (tmp / "lags.json").write_text(json.dumps({"commits": commits, "seen": prober.seen, "down": down,
                                               "server_down": server_down, "events": events}))
    password = pg_cluster.ADMIN_PW
    printed = []
    for form, path in _bad_urls(cluster, tmp, password):
        text = Path(path).read_text()
        printed.append(path)
        if password in text:
            res.leaks.append(form)
    for p in tmp.iterdir():
        if p.suffix in (".out", ".err", ".log", ".pane") or p.name.endswith((".log.err", ".log.out")):
            if password in p.read_text(errors="replace"):
                res.leaks.append(p.name)
    return res


def served_lags(commits, seen):
    """``(commit time, first time served)`` of every trial committed after the prober's
    first look: trial k in commit order is served once an INFO answer's table holds k+1
    trials (the tables are built from the store's trials in commit-order prefixes: a late
    commit of a lower id is read in the follower's next look, RECHECK)."""
    j, out = 0, []
    for k, c in enumerate(commits):
        if not seen or c < seen[0][0]:
            continue   # before the prober's first look (the first table)
        while j < len(seen) and seen[j][1] < k + 1:
            j += 1
        if j == len(seen):
            break
        out.append((c, seen[j][0]))
    return out


def quantiles(xs) -> str:
    if not xs:
        return "none"
    xs = sorted(xs)
    return (f"median {statistics.median(xs) * 1e3:.0f} ms, p90 {xs[int(0.9 * (len(xs) - 1))] * 1e3:.0f} ms, "
            f"worst {xs[-1] * 1e3:.0f} ms (n={len(xs)})")
