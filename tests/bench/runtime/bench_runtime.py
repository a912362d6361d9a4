"""Benchmark: the runtime's table lookups beside pgmpy and beside a bare Python list index.

Run: .venv/bin/python tests/bench/runtime/bench_runtime.py [--queries N] [--pgmpy-queries M]

One run, side by side, on the shipped table (built from the bundled simulated trials):

1. query latency for the same random queries over the extended space (unknowns included):
   pgmpy ``VariableElimination`` on the same network (targets: runtime ≥ 1000× faster),
   the runtime's hot path ``stability_raw``, its full API ``stability(codes, codes)`` and
   ``pda(catalog name)``, and the floor: indexing a flat Python list of the same rows
   (target: ``stability_raw`` within 10× of it). Each is a Python loop over the query list;
   the loop's own cost (an empty loop over the same list) is printed and also subtracted;
2. table size per network (target ≤ 64 KiB each, unknown-value entries included) and the
   file size;
3. load time (bytes → Table, path → Table);
4. peak RSS of a fresh process that only loads the table and answers queries, beside a
   bare interpreter and one that imported numpy (for scale).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]


def best_of(fn, repeat: int = 5) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


RSS_CODE = r"""
import json, sys
mode = sys.argv[1]
if mode == "runtime":
    import graspaff.runtime as rt
    t = rt.load_table(rt.default_table_path())
    n = 0
    for o in range(t.n_object_points):
        for a in range(t.n_action_points):
            n += t.stability_raw(o, a, 0)[0]
        t.pda_raw(o, 0); t.best_raw(o, 0)
    for name in t.schema.catalog:
        t.stability(name, 0); t.pda(name); t.pea(name); t.best_action(name)
elif mode == "numpy":
    import numpy
kb = 0
with open("/proc/self/status") as fh:  # VmHWM: peak RSS of this process image (ru_maxrss
    for line in fh:                       # would carry the parent's peak across fork + exec)
        if line.startswith("VmHWM:"):
            kb = int(line.split()[1])
try:
    import psutil
    rss = psutil.Process().memory_info().rss // 1024
except ImportError:
    rss = None
print(json.dumps({"maxrss_kb": kb, "rss_kb": rss, "modules": len(sys.modules)}))
"""


def rss(mode: str) -> dict:
    res = subprocess.run([sys.executable, "-c", RSS_CODE, mode], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=200_000)
    ap.add_argument("--pgmpy-queries", type=int, default=300)
    ap.add_argument("--network", default="dp")
    args = ap.parse_args()

    import graspaff.runtime as rt
    from graspaff.compiler.tabulate import learn_models
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.pgmpy_adapter import variable_elimination_queries
    from graspaff.compiler.emit.tables import network_sizes
    from graspaff.runtime.table import format as fmt
    from graspaff.schema import default_schema

    path = rt.default_table_path()
    blob = path.read_bytes()
    t = rt.loads_table(blob)
    k = t.network_index(args.network)
    schema = default_schema()
    print(f"table {path} ({len(blob)} bytes, sha256 {t.checksum.hex()[:12]}), network {args.network!r}")

    # --- the queries: random extended points, each feature unknown with probability 1/(c+1)
    rng = np.random.default_rng(0)
    q = [(int(o), int(a)) for o, a in zip(rng.integers(0, t.n_object_points, args.queries),
                                          rng.integers(0, t.n_action_points, args.queries))]
    specs = [(list(t.ext_codes(o, "object")), list(t.ext_codes(a, "action"))) for o, a in q]
    names = list(t.schema.catalog)
    cat = [names[i % len(names)] for i in range(args.queries)]
    na = t.n_action_points
    flat = [t.stability_raw(o, a, k) for o in range(t.n_object_points) for a in range(na)]

    def empty():
        for o, a in q:
            pass

    def bare():
        rows = flat
        for o, a in q:
            rows[o * na + a]

    def raw():
        f = t.stability_raw
        for o, a in q:
            f(o, a, k)

    n_api = min(len(specs), 50_000)

    def api():
        f = t.stability
        for obj, act in specs[:n_api]:
            f(obj, act, k)

    def api_pda():
        f = t.pda
        for name in cat[:n_api]:
            f(name, k)

    n = len(q)
    loop = best_of(empty) / n
    per = {"bare list index": best_of(bare) / n, "runtime stability_raw": best_of(raw) / n,
           "runtime stability(codes)": best_of(api) / n_api,
           "runtime pda(catalog name)": best_of(api_pda) / n_api}

    # --- pgmpy VariableElimination on the same network, same queries (a sample)
    data = load_dataset(ROOT / "graspaff" / "data" / "trials.csv", schema)
    model = learn_models(data, (args.network,))[args.network][0]
    if not hasattr(model, "parents"):  # an ensemble: pgmpy gets its MAP member
        model = model.map_member
    qv = list(schema.object_vars) + list(schema.action_vars)
    evs = []
    for obj, act in specs[:args.pgmpy_queries]:
        evs.append({v: c for v, c in zip(qv, obj + act) if c is not None})
    variable_elimination_queries(model, evs[:5])  # import pgmpy and warm up
    t0 = time.perf_counter()
    ref = variable_elimination_queries(model, evs)
    pg = (time.perf_counter() - t0) / len(evs)
    got = np.array([t.stability_raw(o, a, k) for o, a in q[:len(evs)]]) / t.scale
    err = float(np.abs(got - ref).max()) if model is not None else float("nan")

    print(f"\n1. latency per query ({n} queries; full API on {n_api}; pgmpy on {len(evs)})")
    print(f"   {'':28s}{'per query':>12s}{'loop-free':>12s}{'vs bare':>10s}{'pgmpy / this':>14s}")
    print(f"   {'pgmpy VariableElimination':28s}{pg * 1e6:10.1f}us{'':12s}")
    for name, v in per.items():
        net = v - loop
        print(f"   {name:28s}{v * 1e9:10.0f}ns{net * 1e9:10.0f}ns"
              f"{v / per['bare list index']:9.1f}x{pg / v:13.0f}x")
    print(f"   (empty loop over the same list: {loop * 1e9:.0f} ns per item)")
    print(f"   loop-free ratio stability_raw / bare index: "
          f"{(per['runtime stability_raw'] - loop) / (per['bare list index'] - loop):.1f}x")
    print(f"   max |runtime - pgmpy| over those queries: {err:.2e} (resolution {t.resolution:.2e})")
    ok1 = pg / per["runtime stability_raw"] >= 1000
    ok2 = per["runtime stability_raw"] / per["bare list index"] <= 10
    print(f"   target ≥ 1000x faster than pgmpy: {'met' if ok1 else 'MISSED'}; "
          f"within 10x of a bare list index: {'met' if ok2 else 'MISSED'}")

    payload = msgpack_payload(blob)
    sizes = network_sizes(payload)
    print("\n2. table size per network (blocks incl. unknown-value entries + metadata)")
    for name, b in sizes.items():
        print(f"   {name:8s}{b:8d} bytes  {b / 1024:6.1f} KiB  {'ok' if b <= 65536 else 'OVER 64 KiB'}")
    print(f"   file with all {len(sizes)} networks, schema and provenance: {len(blob)} bytes")
    dense = 960 * 15 * 3 * 2 + 960 * 15 * 2 + 2 * 960 * 8 * 2
    print(f"   (one network without projection would need {dense} bytes of blocks)")

    loads = [best_of(lambda: rt.loads_table(blob), 1) for _ in range(20)]
    paths = [best_of(lambda: rt.load_table(path), 1) for _ in range(20)]
    dec = [best_of(lambda: fmt.decode_table(blob), 1) for _ in range(20)]
    print("\n3. load time (median of 20)")
    print(f"   decode + validate (format.decode_table): {statistics.median(dec) * 1e3:7.2f} ms")
    print(f"   bytes -> Table (loads_table):            {statistics.median(loads) * 1e3:7.2f} ms")
    print(f"   path  -> Table (load_table):             {statistics.median(paths) * 1e3:7.2f} ms")

    base, run_, npy = rss("bare"), rss("runtime"), rss("numpy")
    print("\n4. peak RSS of a fresh process")
    for label, r in (("bare interpreter", base), ("runtime: load + every query", run_),
                     ("interpreter + import numpy", npy)):
        print(f"   {label:30s}{r['maxrss_kb'] / 1024:7.1f} MiB  ({r['modules']} modules)")
    print(f"   runtime over bare interpreter: {(run_['maxrss_kb'] - base['maxrss_kb']) / 1024:.1f} MiB")
    return 0


def msgpack_payload(blob: bytes) -> dict:
    import msgpack
    return msgpack.unpackb(msgpack.unpackb(blob, raw=False)["payload"], raw=False)


if __name__ == "__main__":
    sys.exit(main())
