"""Memory that follows the file, and raw lookups against a bare index (issues 20 and 24).

Run: ``nice -n 5 .venv/bin/python tests/bench/scale/bench_table_memory.py [--reps 5] [--seeds 10]
[--queries 50000] [--features 5,8,10,12,16] [--runs 1] [--tables shipped,...] [--old REV]``

Tables, in one run: generated ones of about 40, 60 and 100 KB (every axis kept), the shipped
table, the grasp schema with every axis kept (multi-axis), 6–8 three-state object features
with every axis kept (many parents; up to the 16 MiB file limit), 40 actions, and the grasp
schema plus 3-state features built by ``graspaff build`` (``--features``; the series of
``bench_scaling.py``). Per table it prints:

* the file's size and the RSS a load adds: ``/proc/self/statm`` of ``--reps`` fresh processes
  that import the runtime and load the table, minus the median of ``--reps`` processes that
  import the runtime and load nothing (both after a ``gc.collect()``); the median and the
  worst, and the worst per file byte. RSS moves by pages and with the heap's history, so
  beside it the bytes the load leaves allocated (``tracemalloc``, one more process; the
  decode's transient peak in brackets);
* ``stability_raw(o, a, net)`` on a seeded mix of full and partial queries (each object
  feature and action variable unknown with probability 0.3) against the bare ``lst[i]`` with
  ``i`` precomputed, same loop shape, same process, interleaved over 7 rounds; per query seed
  the median round's ratio; with ``--runs R`` the speed is measured in R fresh processes
  (interleaved with ``--old``'s) and each seed keeps its worst run. Printed: the ns of the
  default network and the worst seed's ratio with the spread over ``--seeds``, then the worst
  network's ratio (every network measured); after the table, every network of every table
  (worst seed, spread, ns), this tree's runtime beside ``--old``'s;
  Time is the thread's CPU time (``time.thread_time``): on a shared machine a wall clock
  charges other processes' time slices to whichever loop they interrupt;
* ``Table.stability(codes, action)``: µs per query and against by name (within 2x).

Standard library + the runtime in the children (numpy only to generate the tables, in the
parent; ``graspaff build`` for the ``--features`` series).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "support"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

CHILD = r"""
import gc, json, os, sys, time
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
import graspaff.runtime.table.lookup as L
mode, path = sys.argv[1], sys.argv[2]
if mode == "base":
    gc.collect(); print(json.dumps({"rss": rss()})); raise SystemExit
if mode == "trace":
    import tracemalloc
    tracemalloc.start()
    t = L.load_table(path)
    gc.collect()
    now, peak = tracemalloc.get_traced_memory()
    print(json.dumps({"traced": now, "peak": peak})); raise SystemExit
t0 = time.perf_counter()
t = L.load_table(path)
load = time.perf_counter() - t0
gc.collect()
out = {"rss": rss(), "load": load, "size": os.path.getsize(path),
       "tuple_blocks": getattr(t, "tuple_blocks", "-")}
if mode == "speed":
    import random, statistics
    seeds, n = int(sys.argv[3]), int(sys.argv[4])
    oc, ac = t._obj_axes, t._act_axes
    clock = time.thread_time
    per_net = {}
    for net in range(len(t.networks)):
        ratios, ns = [], []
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
                t0 = clock()
                for o, a in pairs:
                    f(o, a, net)
                t1 = clock()
                for i, _ in idx:
                    lst[i]
                t2 = clock()
                rounds.append(((t1 - t0) / (t2 - t1), (t1 - t0) / n))
            rounds.sort()
            ratios.append(rounds[3][0]); ns.append(rounds[3][1] * 1e9)   # the median round
        per_net[net] = {"ratios": ratios, "ns": statistics.median(ns)}
    out["nets"] = per_net
    out["default"] = t.default_network
    s = t.schema
    name = next(iter(s.catalog), None)
    codes = tuple(s.catalog[name]) if name else None
    def timed(obj, k=20000):
        best = 1e9
        for _ in range(7):
            t0 = clock()
            for _ in range(k):
                t.stability(obj, 0)
            best = min(best, (clock() - t0) / k)
        return best
    out["by_name"] = timed(name) if name else None
    out["by_codes"] = timed(codes) if name else None
print(json.dumps(out))
"""


def _schema(nf: int, states: int = 3, grips: int = 2, speeds: int = 2):
    from helpers import schema_from
    vs = [(f"f{k}", "object", [f"s{j}" for j in range(states)]) for k in range(nf)]
    vs += [("grip", "action", [f"g{j}" for j in range(grips)]),
           ("speed", "action", [f"v{j}" for j in range(speeds)]),
           ("held", "effect", ["yes", "slips", "no"])]
    return schema_from("bench", vs, objects={"first": [1] * nf})


def tables(tmp: Path, features: list[int]) -> list[tuple[str, Path]]:
    """(label, path) of every table measured; ``features`` are built with ``graspaff build``."""
    from proto_support import synthetic_table_bytes
    out = [("shipped (bundled trials)", ROOT / "tables" / "grasp.msgpack")]
    for label, sch, nets in [("~40 KB: 5 two-state features, every axis", _schema(5, 2), 2),
                             ("~60 KB: 4 features, 3 grips, every axis", _schema(4, 3, 3, 2), 2),
                             ("~100 KB: 4 features, 3 speeds, 3 nets", _schema(4, 3, 2, 3), 3),
                             ("grasp, every axis kept (multi-axis)", None, 2),
                             ("6 features, every axis (many parents)", _schema(6), 2),
                             ("7 features, every axis (many parents)", _schema(7), 3),
                             ("8 features, every axis (many parents)", _schema(8), 2),
                             ("3 features, 40 actions", _schema(3, 3, 10, 4), 2)]:
        path = tmp / f"{len(out)}.msgpack"
        path.write_bytes(synthetic_table_bytes(seed=1, n_networks=nets, schema=sch))
        out.append((label, path))
    if features:
        from bench_scaling import run_build
        from scaling import scaled_grasp
        for n in features:
            text, csv = scaled_grasp(n)
            (tmp / f"s{n}.toml").write_text(text)
            (tmp / f"t{n}.csv").write_text(csv)
            path = tmp / f"g{n}.msgpack"
            args = ["build", "--schema", str(tmp / f"s{n}.toml"), "--data", str(tmp / f"t{n}.csv"),
                    "--out", str(path), "-q"] + (["--no-protocol"] if n + 2 > 10 else [])
            print(f"building grasp + {n - 5} features ...", file=sys.stderr, flush=True)
            res = run_build(dict(os.environ), args, 600)
            if "error" in res:
                print(f"grasp + {n - 5} features: build failed: {res['error']}", file=sys.stderr)
                continue
            out.append((f"grasp + {n - 5} features ({n}), built", path))
    return out


def child(*args: str, env: dict | None = None) -> dict:
    from bench_scaling import PRELUDE     # with GRASPAFF_BENCH_TREE: that tree's runtime
    r = subprocess.run([sys.executable, "-c", PRELUDE + CHILD, *args], capture_output=True,
                       text=True, env=env)
    if r.returncode:
        raise SystemExit(f"bench child {args[:2]} failed: {r.stderr.strip()[-400:]}")
    return json.loads(r.stdout)


def speeds(path: Path, args, envs) -> list[dict]:
    """Per env, the speed child's answer over ``args.runs`` fresh processes (runs interleaved
    across envs, so both runtimes see the same load): each seed's worst run, ns the worst."""
    out: list[dict | None] = [None] * len(envs)
    for _ in range(args.runs):
        for k, (_tag, env, _base) in enumerate(envs):
            sp = child("speed", str(path), str(args.seeds), str(args.queries), env=env)
            if out[k] is None:
                out[k] = sp
                continue
            for net, d in sp["nets"].items():
                old = out[k]["nets"][net]
                old["ratios"] = [max(x, y) for x, y in zip(old["ratios"], d["ratios"])]
                old["ns"] = max(old["ns"], d["ns"])
            for key in ("by_name", "by_codes"):
                if sp[key] is not None:
                    out[k][key] = max(out[k][key], sp[key])
    return out


def measure(label: str, path: Path, args, env: dict | None, base: float, sp: dict) -> dict:
    """One table's row (printed) under the runtime of ``env``, ``sp`` its speeds."""
    loads = [child("load", str(path), env=env) for _ in range(args.reps)]
    deltas = [d["rss"] - base for d in loads]
    tr = child("trace", str(path), env=env)
    size = sp["size"]
    dflt = sp["nets"][str(sp["default"])]
    rat = dflt["ratios"]
    worst_net = max(sp["nets"].items(), key=lambda kv: max(kv[1]["ratios"]))
    d = {"label": label, "size": size, "rss_med": statistics.median(deltas),
         "rss_worst": max(deltas), "traced": tr["traced"], "peak": tr["peak"],
         "load": statistics.median(x["load"] for x in loads), "ratios": rat,
         "ns": dflt["ns"], "worst_net": (int(worst_net[0]), max(worst_net[1]["ratios"])),
         "by_codes": sp["by_codes"], "by_name": sp["by_name"], "old": env is not None,
         "nets": sp["nets"]}
    cn = f"{d['by_codes'] / d['by_name']:.2f}x" if d["by_name"] else "-"
    api = f"{d['by_codes'] * 1e6:.2f}" if d["by_codes"] else "-"
    print(f"{label} | {size:,} | {d['rss_med'] / 1024:,.0f} ({d['rss_worst'] / 1024:,.0f}) | "
          f"{d['rss_worst'] / size:.2f} | {d['traced'] / size:.2f} ({d['peak'] / size:.1f}) | "
          f"{d['load'] * 1e3:.1f} | {sp['tuple_blocks']} | {d['ns']:.0f} | "
          f"{max(rat):.2f}x ({min(rat):.2f}-{max(rat):.2f}) | net {d['worst_net'][0]}: "
          f"{d['worst_net'][1]:.2f}x | {api} | {cn}", flush=True)
    return d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5, help="fresh processes per RSS figure")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--queries", type=int, default=50_000)
    ap.add_argument("--features", default="5,8,10,12,16",
                    help="grasp-plus-features tables to build ('' for none)")
    ap.add_argument("--old", default="none", help="also measure this revision's runtime on "
                    "the same tables (e.g. 7fe1b9b, tuples for tables of <= 65536 values)")
    ap.add_argument("--runs", type=int, default=1, help="speed processes per table and runtime "
                    "(each seed keeps its worst)")
    ap.add_argument("--tables", default="", help="only tables whose label contains one of "
                    "these comma-separated words (e.g. shipped,many)")
    args = ap.parse_args()
    print(f"uptime: {os.popen('uptime').read().strip()}", flush=True)
    features = [int(x) for x in args.features.split(",") if x]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        todo = tables(Path(tmp), features)
        words = [w for w in args.tables.split(",") if w]
        todo = [(label, path) for label, path in todo
                if not words or any(w in label for w in words)]
        bases = [child("base", "-")["rss"] for _ in range(args.reps)]
        base = statistics.median(bases)
        print(f"\nbaseline: {base / 2**20:.2f} MiB RSS with the runtime imported (median of "
              f"{args.reps} processes; spread {(max(bases) - min(bases)) / 1024:.0f} KiB, so RSS "
              f"deltas of small tables are within noise: see allocated/file)\n")
        print("table | file B | RSS +KiB median (worst) | worst RSS/file | allocated/file "
              "(peak) | load ms | tuple blocks | raw ns | raw/bare worst seed (spread) | "
              "worst network | API µs by codes | codes/name")
        print("---|---|---|---|---|---|---|---|---|---|---|---")
        envs = [("", None, base)]
        if args.old != "none":
            from bench_scaling import old_tree
            env = dict(os.environ, GRASPAFF_BENCH_TREE=str(old_tree(args.old, Path(tmp) / "old")),
                       GRASPAFF_BENCH_ROOT=str(ROOT))
            old_base = statistics.median(child("base", "-", env=env)["rss"] for _ in range(args.reps))
            envs.append((f" (old {args.old})", env, old_base))
        for label, path in todo:
            for (tag, env, base), sp in zip(envs, speeds(path, args, envs)):
                rows.append(measure(label + tag, path, args, env, base, sp))
    print(f"\nper network ({args.runs} run(s) x {args.seeds} seeds; per seed its worst run): "
          "raw/bare worst seed (spread), ns per lookup (median seed, worst run)")
    for r in rows:
        for net, d in sorted(r["nets"].items(), key=lambda kv: int(kv[0])):
            print(f"{r['label']} | net {net} | {max(d['ratios']):.2f}x "
                  f"({min(d['ratios']):.2f}-{max(d['ratios']):.2f}) | {d['ns']:.0f} ns")
    rows = [r for r in rows if not r["old"]]          # the summary is this tree's runtime
    worst = max(rows, key=lambda x: max(x["ratios"]))
    worst_any = max(rows, key=lambda x: x["worst_net"][1])
    worst_mem = max(rows, key=lambda x: x["rss_worst"] / x["size"])
    print(f"\nworst raw/bare (default network): {max(worst['ratios']):.2f}x on {worst['label']}; "
          f"over every network: {worst_any['worst_net'][1]:.2f}x ({worst_any['label']}, net "
          f"{worst_any['worst_net'][0]}); worst RSS per file byte: "
          f"{worst_mem['rss_worst'] / worst_mem['size']:.2f} ({worst_mem['label']}); worst "
          f"allocated per file byte: {max(x['traced'] / x['size'] for x in rows):.2f}")
    print(f"uptime: {os.popen('uptime').read().strip()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
