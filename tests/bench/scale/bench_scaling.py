"""Build and runtime cost against the number of object features (issue 10).

For 5, 8, 10, 12, 14 and 16 object features — the grasp schema plus 3-state ``extra*``
features that the goal does not depend on (``tests/support/scaling.py``) — this prints, per size:

* build wall time and peak RSS of ``graspaff build`` (all five networks; ``--no-protocol``
  past the wire's 10 variables), measured on the child process (``ru_maxrss``);
* the table file's size;
* runtime load time and the RSS the load adds (``/proc/self/statm`` before and after
  ``load_table`` in a fresh process that has imported the runtime);
* the median time of ``Table.stability(name, action)`` (the query API) and of
  ``Table.stability_raw(o, a, net)`` with ``o, a`` precomputed, against the bare operation
  ``lst[i]`` with ``i`` precomputed, all three timed in the same process with the same loop
  shape (``for x, y in pairs: f(x, y, k)`` vs ``for i, _ in pairs: lst[i]``), interleaved over
  7 rounds, each figure the median round.

With ``--old REV`` (default ``377cbc7``, the last commit before this work) the same is
measured for that revision's code where it still runs within ``--old-timeout`` seconds and
``--old-max-features`` features, and the ratios old / new are printed. The old code is taken
with ``git archive`` into a temporary folder laid out as the installed package.

Run: ``.venv/bin/python tests/bench/scale/bench_scaling.py [--sizes 5,8,10] [--old none]``.
Memory per file byte and raw lookups against a bare index over every table shape (this series
among them, RSS against processes that load nothing, every network, seeded partial queries):
``tests/bench/scale/bench_table_memory.py``.
The build planner's estimates against the measured builds (on generated schemas, default
command lines): ``tests/bench/scale/bench_plan.py``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "support"))

from scaling import scaled_grasp  # noqa: E402

# Prepended to both child scripts: with GRASPAFF_BENCH_TREE set, import graspaff from that
# folder only (the editable install of this checkout would otherwise win).
PRELUDE = r"""
import os, sys
_tree = os.environ.get("GRASPAFF_BENCH_TREE")
if _tree:
    _root = os.environ["GRASPAFF_BENCH_ROOT"]
    sys.path[:] = [_tree] + [p for p in sys.path if p and not (p.startswith(_root) and "site-packages" not in p)]
    sys.meta_path[:] = [f for f in sys.meta_path if "ditable" not in repr(f)]
"""

BUILD = PRELUDE + r"""
import resource, sys, time
from graspaff.cli import main
t0 = time.perf_counter()
code = main(sys.argv[1:])
wall = time.perf_counter() - t0
print("BENCH", code, wall, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
"""

PROBE = PRELUDE + r"""
import json, os, random, statistics, sys, time
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
import graspaff.runtime as rt
r0 = rss(); t0 = time.perf_counter()
t = rt.load_table(sys.argv[1])
assert (os.environ.get("GRASPAFF_BENCH_TREE") or "/") in rt.__file__ or not os.environ.get("GRASPAFF_BENCH_TREE")
load = time.perf_counter() - t0; r1 = rss()
rnd = random.Random(0)
pairs = [(rnd.randrange(t.n_object_points), rnd.randrange(t.n_action_points)) for _ in range(20000)]
names = sorted(t.schema.catalog)
api_pairs = [(names[rnd.randrange(len(names))], rnd.randrange(t.n_actions)) for _ in range(20000)]
lst = list(range(20000)); bare_pairs = [(i, 0) for i in range(20000)]
f = t.stability_raw; g = t.stability; k = t.default_network
def raw():
    for o, a in pairs: f(o, a, k)
def api():
    for o, a in api_pairs: g(o, a)
def bare():
    for i, _ in bare_pairs: lst[i]
res = {"raw": [], "api": [], "bare": []}
for _ in range(7):
    for name, fn in (("raw", raw), ("api", api), ("bare", bare)):
        s = time.perf_counter(); fn(); res[name].append((time.perf_counter() - s) / 20000)
print(json.dumps({"load": load, "rss": r1 - r0, "size": os.path.getsize(sys.argv[1]),
                  **{k: statistics.median(v) for k, v in res.items()}}))
"""


def old_tree(rev: str, dest: Path) -> Path:
    """``rev``'s code laid out as the installed package (graspaff/, graspaff/compiler, ...)."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                          capture_output=True).stdout
    src = dest / "src"
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(src, filter="data")
    pkg = dest / "site"
    (pkg).mkdir()
    os.symlink(src / "graspaff", pkg / "graspaff")
    for sub in ("compiler", "runtime", "tui", "tables"):
        if (src / sub).exists() and not (src / "graspaff" / sub).exists():
            os.symlink(src / sub, src / "graspaff" / sub)
    return pkg


def run_build(env: dict, args: list[str], timeout: float) -> dict:
    try:
        p = subprocess.run([sys.executable, "-c", BUILD, *args], env=env, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"did not finish in {timeout:.0f} s"}
    for line in p.stderr.splitlines():
        if line.startswith("BENCH "):
            _, code, wall, maxrss = line.split()
            if int(code) != 0:
                last = [x for x in p.stderr.splitlines() if not x.startswith("BENCH")][-1:]
                return {"error": f"exit {code}: {' '.join(last)[:120]}"}
            return {"wall": float(wall), "peak_mb": int(maxrss) / 1024}
    tail = p.stderr.strip().splitlines()[-1:] or ["no output"]
    return {"error": tail[0][:120]}


def probe(env: dict, table: Path) -> dict:
    p = subprocess.run([sys.executable, "-c", PROBE, str(table)], env=env, capture_output=True,
                       text=True, timeout=600)
    if p.returncode:
        return {"error": (p.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return json.loads(p.stdout)


def measure(env: dict, work: Path, n: int, timeout: float, protocol_flag: bool) -> dict:
    text, csv = scaled_grasp(n)
    (work / f"s{n}.toml").write_text(text)
    (work / f"t{n}.csv").write_text(csv)
    out = work / f"g{n}.msgpack"
    args = ["build", "--schema", str(work / f"s{n}.toml"), "--data", str(work / f"t{n}.csv"),
            "--out", str(out), "-q"]
    if protocol_flag and n + 2 > 10:
        args.append("--no-protocol")
    res = run_build(env, args, timeout)
    if "error" not in res:
        res.update(probe(env, out))
    return res


def fmt(res: dict, key: str, spec: str, scale: float = 1.0) -> str:
    return format(res[key] * scale, spec) if key in res else "—"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="5,8,10,12,14,16")
    ap.add_argument("--old", default="377cbc7", help="revision to compare with, or 'none'")
    ap.add_argument("--old-max-features", type=int, default=8)
    ap.add_argument("--old-timeout", type=float, default=300)
    ap.add_argument("--timeout", type=float, default=600)
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    env = dict(os.environ)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for n in sizes:
            print(f"[new] {n} object features ...", file=sys.stderr, flush=True)
            rows[n] = {"new": measure(env, work, n, args.timeout, True)}
        if args.old != "none":
            old_env = dict(env, GRASPAFF_BENCH_TREE=str(old_tree(args.old, work / "old")),
                           GRASPAFF_BENCH_ROOT=str(ROOT))
            for n in sizes:
                if n > args.old_max_features:
                    rows[n]["old"] = {"error": f"not run (> --old-max-features {args.old_max_features})"}
                    continue
                print(f"[old {args.old}] {n} object features ...", file=sys.stderr, flush=True)
                old_work = work / "oldrun"
                old_work.mkdir(exist_ok=True)
                rows[n]["old"] = measure(old_env, old_work, n, args.old_timeout, False)
    print("\nobject features | build s | build peak MB | file B | load ms | load RSS MB | "
          "RSS / file | query API µs | raw ns | bare lst[i] ns | raw / bare")
    print("---|---|---|---|---|---|---|---|---|---|---")
    for n in sizes:
        for tag in ("new", "old"):
            r = rows[n].get(tag)
            if r is None:
                continue
            if "error" in r and "wall" not in r:
                print(f"{n} ({tag}) | {r['error']} ||||||||||")
                continue
            ratio = f"{r['raw'] / r['bare']:.1f}" if "raw" in r else "—"
            print(f"{n} ({tag}) | {fmt(r, 'wall', '.1f')} | {fmt(r, 'peak_mb', '.0f')} | "
                  f"{fmt(r, 'size', '.0f')} | {fmt(r, 'load', '.1f', 1e3)} | {fmt(r, 'rss', '.1f', 1 / 2**20)} | "
                  f"{r['rss'] / r['size'] if 'size' in r else float('nan'):.2f} | "
                  f"{fmt(r, 'api', '.2f', 1e6)} | {fmt(r, 'raw', '.0f', 1e9)} | {fmt(r, 'bare', '.0f', 1e9)} | {ratio}")
    base = rows[sizes[0]]["new"]
    print("\nper size, new code: query time / the smallest size's (API and raw), "
          "and old / new where the old code ran")
    for n in sizes:
        r, o = rows[n]["new"], rows[n].get("old", {})
        if "api" not in r or "api" not in base:
            continue
        line = (f"{n}: API {r['api'] / base['api']:.2f}x, raw {r['raw'] / base['raw']:.2f}x of "
                f"{sizes[0]} features")
        if "wall" in o and "wall" in r:
            line += (f"; old/new build {o['wall'] / r['wall']:.1f}x time, "
                     f"{o['peak_mb'] / r['peak_mb']:.1f}x peak RSS")
        if "load" in o:
            line += f", load {o['load'] / r['load']:.1f}x, load RSS {o['rss'] / max(r['rss'], 1):.1f}x"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
