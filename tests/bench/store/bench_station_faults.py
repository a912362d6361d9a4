"""The station fault sweep over several seeds: worst case and spread of what it checks.

    .venv/bin/python tests/bench/store/bench_station_faults.py [--seeds 10] [--reps 6] [--faults 3]

Each seed: 4 station processes and an importer on one PostgreSQL (tests/support/stations_faults.py),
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

import pg_cluster  # noqa: E402
from stations_faults import sweep  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--reps", type=int, default=6, help="plan: 3 objects × actions × reps")
    ap.add_argument("--faults", type=int, default=3)
    ap.add_argument("--outage", type=float, default=2.0)
    a = ap.parse_args()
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


if __name__ == "__main__":
    sys.exit(main())
