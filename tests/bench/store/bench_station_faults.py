"""The station fault sweep over several seeds: worst case and spread of what it checks.

    .venv/bin/python tests/bench/store/bench_station_faults.py [--seeds 10] [--reps 6] [--faults 3]
    .venv/bin/python tests/bench/store/bench_station_faults.py --judged [--seeds 3]   # issue 35

``--judged`` runs the judged sweep of tests/support/stations/stations_sweep.py instead: 4 stations and
an importer, ``serve --store URL --follow`` throughout, two 30 s outages, 12 SIGKILLs
(stations, the follower twice, the server twice), every station's backend terminated once;
it prints per seed and over the seeds the label checks, progress-to-SQL after reconnects,
the follower's restarts, commit → served latency and the password grep. ``--tmux``: the 4
stations are real TUIs in tmux windows (tests/support/stations/stations_tmux.py), their progress and
acknowledgements read from the screens, the screens grepped for the password too.

Commit → served, the judged figure: for every trial, from its commit
(``pg_xact_commit_timestamp``) to the first INFO answer (asked every 50 ms) whose served
table holds it; when the database was down between the commit and that answer (a label
committed just before ``pg_ctl stop``), from the database's return instead. A label
committed while the *server* is killed and restarting counts from its commit: the sweep
issues the restart the moment the killed server is reaped, so "the later of the commit and
the restart being issued" is the commit for every such label — the strict measure, no
window excused. Printed also split into the labels committed from 1 s before a server kill
to its new follower's first table, and the others.

Each seed: 4 station processes and an importer on one PostgreSQL (tests/support/stations/stations_faults.py),
``--faults`` faults at random moments (SIGKILLs and server restarts, the last one an
outage of ``--outage`` seconds). Prints per seed: labels, acknowledged, journaled, lost,
duplicates, double-labelled plan items, count mismatches; then the worst over the seeds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support" / "stations"))

import pg_cluster  # noqa: E402
from stations_faults import sweep  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--reps", type=int, default=6, help="plan: 3 objects × actions × reps")
    ap.add_argument("--faults", type=int, default=3)
    ap.add_argument("--outage", type=float, default=2.0)
    ap.add_argument("--judged", action="store_true", help="the issue-35 sweep (see the module)")
    ap.add_argument("--pause", type=float, default=0.3, help="--judged: seconds between labels")
    ap.add_argument("--first-seed", type=int, default=0, help="--judged: the first seed")
    ap.add_argument("--keep", help="--judged: keep each seed's logs in KEEP/seed-N")
    ap.add_argument("--tmux", action="store_true",
                    help="--judged: the stations are TUIs in tmux (tests/support/stations/stations_tmux.py)")
    a = ap.parse_args()
    if a.judged:
        return judged(a)
    from graspaff.schema import default_schema
    schema = default_schema()
    if pg_cluster.missing():
        print(f"skipped: {pg_cluster.missing()}")
        return 0
    cluster = pg_cluster.Cluster()
    rows = []
    try:
        for seed in range(a.seeds):
            n = a.faults - 1
            with tempfile.TemporaryDirectory() as d:
                r = sweep(cluster, Path(d), schema, objects=("cup", "dvd", "pump"), reps=a.reps,
                          kills=(n + 1) // 2, restarts=n // 2, outages=1, outage_s=a.outage,
                          seed=seed, pause=0.03, gap=(0.2, 0.6))
            rows.append(r)
            print(f"seed {seed}: {r.labels} labels, {r.acked} acknowledged, {r.journaled_acks} "
                  f"journaled, lost {r.lost}, duplicates {r.duplicates}, double items "
                  f"{r.double_items}, count mismatches {len(r.count_mismatch)}, import "
                  f"{'ok' if r.import_ok else 'WRONG'}, faults {dict(r.faults)}, "
                  f"{r.seconds:.0f} s", flush=True)
    finally:
        cluster.close()
    print(f"\nover {len(rows)} seeds: worst lost {max(r.lost for r in rows)}, worst duplicates "
          f"{max(r.duplicates for r in rows)}, worst double items "
          f"{max(r.double_items for r in rows)}, count mismatches "
          f"{sum(len(r.count_mismatch) for r in rows)}, imports wrong "
          f"{sum(not r.import_ok for r in rows)}; journaled per seed "
          f"{min(r.journaled_acks for r in rows)}–{max(r.journaled_acks for r in rows)}")
    return 0



def judged(a) -> int:
    from graspaff.schema import default_schema
    from stations_sweep import judged_sweep, quantiles
    if pg_cluster.missing():
        print(f"skipped: {pg_cluster.missing()}")
        return 0
    schema = default_schema()
    cluster = pg_cluster.Cluster()
    rows = []
    try:
        cluster.admin("ALTER SYSTEM SET track_commit_timestamp = on")  # commit → served times
        cluster.restart()
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            with tempfile.TemporaryDirectory(dir=a.keep) as d:
                where = Path(d) if not a.keep else Path(a.keep) / f"seed-{seed}"
                where.mkdir(exist_ok=True)
                r = judged_sweep(cluster, where, schema, seed=seed, reps=a.reps,
                                 outage_s=a.outage, pause=a.pause, tmux=a.tmux)
            rows.append(r)
            print(f"seed {seed}: {r.labels} labels ({r.acked} acknowledged, {r.journaled} "
                  f"journaled offline, {r.extra_trials} extra trials), lost {r.lost}, "
                  f"duplicate uids {r.duplicates}, items linked twice {r.double_linked}, items "
                  f"labelled by two stations {r.two_stations}; waits offline {r.waits}; "
                  f"progress = SQL after {len(r.syncs)} reconnects, worst "
                  f"{max(r.syncs, default=0):.2f} s, failed {r.sync_fail}; follower killed "
                  f"{r.follower_kills}, back (serving) after each: "
                  f"{', '.join(f'{x:.1f} s' for x in r.follower_back)}; server killed, answering "
                  f"again after {', '.join(f'{x:.2f} s' for x in r.server_answer)}, its follower's "
                  f"first table after {', '.join(f'{x:.1f} s' for x in r.server_back)}; "
                  f"faults {dict(r.faults)}; "
                  f"password found in {r.leaks or 'nothing'}; station crashes {r.crashes or 'none'}; "
                  f"{r.seconds:.0f} s", flush=True)
            print(f"  commit → served, raw (outages included): {quantiles(r.lag)}", flush=True)
            print(f"  JUDGED commit (or the database's return) → served: {quantiles(r.lag_db_up)}",
                  flush=True)
            print(f"    … committed from 1 s before a server kill to its new follower's first "
                  f"table: {quantiles(r.lag_restart)}", flush=True)
            print(f"    … the others: {quantiles(r.lag_up)}", flush=True)
    finally:
        cluster.close()
    allsync = [x for r in rows for x in r.syncs]
    print(f"\nover {len(rows)} seeds: lost {sum(r.lost for r in rows)}, duplicate uids "
          f"{sum(r.duplicates for r in rows)}, items linked twice "
          f"{sum(r.double_linked for r in rows)}, items labelled by two stations "
          f"{sum(r.two_stations for r in rows)}, extra trials {sum(r.extra_trials for r in rows)}; "
          f"progress = SQL within {max(allsync, default=0):.2f} s of every reconnect "
          f"({len(allsync)}), failures {sum(r.sync_fail for r in rows)}; follower kills "
          f"{sum(r.follower_kills for r in rows)}, each restarted (worst back after "
          f"{max((x for r in rows for x in r.follower_back), default=0):.1f} s); "
          f"password leaks {sum(len(r.leaks) for r in rows)}")
    print(f"JUDGED commit (or the database's return) → served: "
          f"{quantiles([x for r in rows for x in r.lag_db_up])}; per seed worst "
          f"{', '.join(f'{max(r.lag_db_up, default=0):.2f} s' for r in rows)}")
    print(f"  … around server restarts: {quantiles([x for r in rows for x in r.lag_restart])}; "
          f"the server answering again after a kill: worst "
          f"{max((x for r in rows for x in r.server_answer), default=0):.2f} s")
    print(f"  … the others: {quantiles([x for r in rows for x in r.lag_up])}")
    print(f"commit → served, raw (outages included): {quantiles([x for r in rows for x in r.lag])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
