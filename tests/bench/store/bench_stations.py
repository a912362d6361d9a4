"""Benchmark: labels per second sustained by 4 station processes on one PostgreSQL, and
key→recorded latency (Session.label, the session API the TUI calls) on PostgreSQL against
the SQLite store, measured in the same run.

    .venv/bin/python tests/bench/store/bench_stations.py [--rounds 10] [--labels 100]

Throughput: each round starts 4 station processes (tests/support/stations/stations_drive.py, no pause) on a
fresh database and plan, and counts acknowledged labels per second between the first and
the last acknowledgement. Latency: per round, one in-process station labels ``--labels``
plan items on PostgreSQL (over TCP on 127.0.0.1, the lease and item lease included), then
the same on a SQLite store (with its writer lease), and on SQLite without any lease (the
session as it was before stations: the baseline). Worst case and spread over the rounds.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

import pg_cluster  # noqa: E402

DRIVE = str(Path(__file__).resolve().parents[2] / "support" / "stations" / "stations_drive.py")


def throughput(cluster, schema, tmp: Path, items_per_station: int, stations: int = 4) -> float:
    from graspaff.store import TrialStore
    from graspaff.tui.plan import Plan, PlanSettings
    url = cluster.new_db("bench")
    n_actions = schema.n_actions()
    objs = [o.name for o in schema.catalog]
    reps = max(1, -(-items_per_station * stations // (n_actions * 3)))
    with TrialStore(url, schema) as s:
        Plan.create(s, PlanSettings(tuple(objs[:3]), reps, reps))
    procs = [subprocess.Popen([sys.executable, DRIVE, "station", url, f"B{k}",
                               str(tmp / f"j{k}.sqlite"), str(tmp / f"B{k}.log"), "0"])
             for k in range(stations)]
    for p in procs:
        assert p.wait(timeout=600) == 0
    times = sorted(float(line.split()[2]) for k in range(stations)
                   for line in (tmp / f"B{k}.log").read_text().splitlines()
                   if line.startswith("ack "))
    return (len(times) - 1) / (times[-1] - times[0])


def latency(where, schema, n: int, tmp: Path, station: bool = True) -> list[float]:
    from graspaff.store import TrialStore
    from graspaff.tui.plan import Plan, PlanSettings
    from graspaff.tui.session import Session
    from graspaff.tui.station import Station
    objs = [o.name for o in schema.catalog]
    reps = max(1, -(-n // (schema.n_actions() * 2)))
    with TrialStore(where, schema) as s:
        plan = Plan.create(s, PlanSettings(tuple(objs[:2]), reps, reps))
        st = Station(s, name="L", holder="bench", journal=str(tmp / "jl.sqlite")) \
            if station else None
        x = Session(s, plan, operator="bench", station=st)
        out = []
        for k in range(n):
            t0 = time.perf_counter()
            x.label(k % 3)
            out.append((time.perf_counter() - t0) * 1000)
        if st is not None:
            st.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--labels", type=int, default=100, help="labels per latency round")
    ap.add_argument("--items", type=int, default=100, help="plan items per station per round")
    a = ap.parse_args()
    from graspaff.schema import default_schema
    schema = default_schema()
    why = pg_cluster.missing()
    if why:
        print(f"skipped: {why}")
        return 0
    cluster = pg_cluster.Cluster()
    try:
        rates, pg_med, lite_med, pg_all, lite_all, bare_all = [], [], [], [], [], []
        for r in range(a.rounds):
            with tempfile.TemporaryDirectory() as d:
                tmp = Path(d)
                rates.append(throughput(cluster, schema, tmp, a.items))
                pg = latency(cluster.new_db("lat"), schema, a.labels, tmp)
                lite = latency(tmp / "lat.sqlite", schema, a.labels, tmp)
                bare_all += latency(tmp / "bare.sqlite", schema, a.labels, tmp, station=False)
            pg_med.append(statistics.median(pg))
            lite_med.append(statistics.median(lite))
            pg_all += pg
            lite_all += lite
            print(f"round {r + 1}: {rates[-1]:.0f} labels/s by 4 stations; key→recorded median "
                  f"PostgreSQL {pg_med[-1]:.2f} ms, SQLite {lite_med[-1]:.2f} ms", flush=True)
    finally:
        cluster.close()

    def q(xs, p):
        return sorted(xs)[min(len(xs) - 1, int(p * len(xs)))]
    print(f"\n4 stations, PostgreSQL: {statistics.median(rates):.0f} labels/s median over "
          f"{a.rounds} rounds, worst {min(rates):.0f}, best {max(rates):.0f}")
    print(f"key→recorded PostgreSQL: median {statistics.median(pg_all):.2f} ms, p90 "
          f"{q(pg_all, .9):.2f}, worst {max(pg_all):.2f} (round medians {min(pg_med):.2f}–"
          f"{max(pg_med):.2f})")
    print(f"key→recorded SQLite:     median {statistics.median(lite_all):.2f} ms, p90 "
          f"{q(lite_all, .9):.2f}, worst {max(lite_all):.2f} (round medians {min(lite_med):.2f}–"
          f"{max(lite_med):.2f})")
    print(f"key→recorded SQLite without a lease (the session before stations): median "
          f"{statistics.median(bare_all):.2f} ms, p90 {q(bare_all, .9):.2f}, worst {max(bare_all):.2f}")
    print(f"ratio PostgreSQL / SQLite median latency: "
          f"{statistics.median(pg_all) / statistics.median(lite_all):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
