"""Memory that follows the file, and raw lookups against a bare index (issues 20 and 24).

Run: ``.venv/bin/python tests/bench/bench_table_memory.py [--seeds 10] [--queries 100000]``

For the shipped table and generated tables of several shapes — the grasp schema with every
axis kept (multi-axis), 6–8 three-state object features with every axis kept (many parents;
up to the 16 MiB file limit) and 40 actions — it prints, per table:

* the file's size and the RSS a load adds, measured in a fresh process (``/proc/self/statm``
  before and after ``load_table``, after a ``gc.collect()``): bytes of RSS per file byte;
* ``stability_raw(o, a, net)`` on a seeded mix of full and partial queries (each object
  feature and action variable unknown with probability 0.3) against the bare ``lst[i]``
  with ``i`` precomputed, same loop shape, same run, interleaved over 7 rounds: per query
  seed the median round's ratio; printed, the worst seed and the spread over ``--seeds``;
* ``Table.stability(codes, action)`` against ``Table.stability(name, action)`` (by codes
  within 2x of by name).

Standard library + the runtime (numpy only to generate the tables, in the parent).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

CHILD = r"""
import gc, json, os, random, sys, time
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
import graspaff.runtime.table.lookup as L
path, seeds, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
gc.collect(); before = rss()
t = L.load_table(path)
gc.collect(); after = rss()
s = t.schema
oc, ac = t._obj_axes, t._act_axes
net = t.default_network
ratios = []
for seed in range(seeds):
    rng = random.Random(seed)
    pairs = []
    for _ in range(n):
        o = sum((card if rng.random() < 0.3 else rng.randrange(card)) * st for card, st in oc)
        a = sum((card if rng.random() < 0.3 else rng.randrange(card)) * st for card, st in ac)
        pairs.append((o, a))
    lst = list(range(n))
    idx = [(i, 0) for i in range(n)]
    f = t.stability_raw
    rounds = []
    for _round in range(7):
        t0 = time.perf_counter()
        for o, a in pairs:
            f(o, a, net)
        t1 = time.perf_counter()
        for i, _ in idx:
            lst[i]
        t2 = time.perf_counter()
        rounds.append((t1 - t0) / (t2 - t1))
    ratios.append(sorted(rounds)[3])   # the median round: a shared machine preempts either loop
name = next(iter(s.catalog), None)
codes = tuple(s.catalog[name]) if name else None
def timed(obj, k=20000):
    best = 1e9
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(k):
            t.stability(obj, 0)
        best = min(best, (time.perf_counter() - t0) / k)
    return best
by_name = timed(name) if name else None
by_codes = timed(codes) if name else None
print(json.dumps({"size": os.path.getsize(path), "rss": after - before, "ratios": ratios,
                  "by_name": by_name, "by_codes": by_codes}))
"""


def tables(tmp: Path) -> list[tuple[str, Path]]:
    from helpers import schema_from
    from proto_support import synthetic_table_bytes

    def schema(nf: int, states: int = 3, grips: int = 2, speeds: int = 2):
        vs = [(f"f{k}", "object", [f"s{j}" for j in range(states)]) for k in range(nf)]
        vs += [("grip", "action", [f"g{j}" for j in range(grips)]),
               ("speed", "action", [f"v{j}" for j in range(speeds)]),
               ("held", "effect", ["yes", "slips", "no"])]
        return schema_from("bench", vs, objects={"first": [1] * nf})

    out = [("shipped (bundled trials)", ROOT / "tables" / "grasp.msgpack")]
    for label, sch, nets in [("grasp, every axis kept (multi-axis)", None, 2),
                             ("6 features, every axis (many parents)", schema(6), 2),
                             ("7 features, every axis (many parents)", schema(7), 3),
                             ("8 features, every axis (many parents)", schema(8), 2),
                             ("3 features, 40 actions", schema(3, 3, 10, 4), 2)]:
        path = tmp / f"{len(out)}.msgpack"
        path.write_bytes(synthetic_table_bytes(seed=1, n_networks=nets, schema=sch))
        out.append((label, path))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--queries", type=int, default=100_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for label, path in tables(Path(tmp)):
            r = subprocess.run([sys.executable, "-c", CHILD, str(path), str(args.seeds),
                                str(args.queries)], capture_output=True, text=True, check=True)
            d = json.loads(r.stdout)
            rows.append((label, d))
            rat = d["ratios"]
            cn = (f"{d['by_codes'] / d['by_name']:.2f}x" if d["by_name"] else "-")
            print(f"{label:<40} {d['size']:>10,} B  RSS +{d['rss'] / 2**20:7.2f} MiB = "
                  f"{d['rss'] / d['size']:4.1f} B/B   raw/bare worst seed {max(rat):5.1f}x "
                  f"(seeds {min(rat):.1f}-{max(rat):.1f})   codes/name {cn}", flush=True)
        worst = max(rows, key=lambda x: max(x[1]["ratios"]))
        print(f"worst raw/bare: {max(worst[1]['ratios']):.1f}x on {worst[0]}; worst RSS per "
              f"file byte: {max(d['rss'] / d['size'] for _, d in rows):.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
