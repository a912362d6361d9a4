"""Label-to-answer latency of ``graspaff serve --store S --follow`` at 10 000 stored trials,
and the NEXT query time against a bare index.

    python tests/bench/serve/bench_follow.py [--trials 10000] [--labels 10] [--networks ...]

1. A store of ``--trials`` simulated grasp trials; ``graspaff serve --store S --follow --tcp
   127.0.0.1:0`` as a subprocess (it starts ``graspaff follow`` as its child).
2. A JSON-lines client asks one stability question in a loop; a label is committed from
   another connection to the store; the latency is from the commit's return to the first
   answer whose table generation is new (the new table includes the label: it is written
   after the commit was read). ``--labels`` labels, one at a time.
3. In-process: NEXT through the fast path and the reference responder, BEST through the
   fast path, and the bare operations (a tuple index, the table's generated lookup), per call.

Prints median, worst and spread; ratios against the bare index of the same run.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path


def make_store(path: Path, n: int) -> None:
    from graspaff.schema import default_schema
    from graspaff.simulate import simulate_trials
    from graspaff.store import TrialStore
    sch = default_schema()
    reps = n / (len(sch.catalog) * sch.n_actions())
    trials = simulate_trials(sch, n_trials=n, seed=1, min_reps=int(reps) - 5, max_reps=int(reps) + 5)
    with TrialStore(path, sch) as st:
        st.add_trials(trials)


def latency(args) -> None:
    from graspaff.store import TrialStore
    with tempfile.TemporaryDirectory(prefix="bench-follow-") as tmp:
        store = Path(tmp) / "trials.sqlite"
        make_store(store, args.trials)
        log = open(Path(tmp) / "serve.log", "w+")
        t_start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--store", str(store),
                                 "--follow", "--tcp", "127.0.0.1:0",
                                 "--structure-every", str(10 ** 6)],
                                stdout=subprocess.PIPE, stderr=log, text=True)
        try:
            line = ""
            while "listening" not in line:
                line = proc.stdout.readline()
                if not line and proc.poll() is not None:
                    raise SystemExit(f"serve stopped: {Path(tmp, 'serve.log').read_text()[-2000:]}")
            port = int(re.search(r"(\d+)\)", line.split("tcp")[1]).group(1))
            print(f"served after {time.perf_counter() - t_start:.1f} s (first structure learning)")
            sock = socket.create_connection(("127.0.0.1", port), timeout=10)
            f = sock.makefile("rwb")
            q = b'{"q":"stability","object":"dvd","grasp":"large-power","probe":"rotate"}\n'

            def ask():
                f.write(q)
                f.flush()
                return json.loads(f.readline())
            lat = []
            with TrialStore.open(store) as st:
                dvd = tuple(st.schema.catalog_object("dvd").features)
                for k in range(args.labels):
                    gen = ask()["generation"]
                    st.add_trial(dvd + (0, 0, k % 3), object="dvd")
                    t0 = time.perf_counter()
                    deadline = t0 + 30
                    while ask()["generation"] == gen and time.perf_counter() < deadline:
                        pass
                    lat.append(time.perf_counter() - t0)
                    time.sleep(0.3)
            sock.close()
        finally:
            proc.terminate()
            proc.wait(timeout=20)
        log.seek(0)
        steps = [float(m) / 1e3 for m in re.findall(r"parameters update: \d+ trials, (\d+) ms", log.read())]
    print(f"label -> first answer that reflects it, {args.trials} trials, {args.labels} labels: "
          f"median {statistics.median(lat) * 1e3:.0f} ms, worst {max(lat) * 1e3:.0f} ms, "
          f"best {min(lat) * 1e3:.0f} ms")
    if steps:
        print(f"  of which the follower's update (refit, answers, write): median "
              f"{statistics.median(steps) * 1e3:.0f} ms, worst {max(steps) * 1e3:.0f} ms")


def query_time(_args) -> None:
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.protocol.responder import Responder
    from graspaff.runtime.table.lookup import default_table_path, load_table
    t = load_table(default_table_path())
    fast, ref = Responder(t), Responder(t, fast_path=False, cache_size=0)
    nxt = bytes([1, 0xFF, 8, 0xFF, 0xFF, 0x0F, 0, 0x10])
    best = bytes([1, 0xFF, 8, 0xFF, 0xFF, 0x0F, 0, 0])
    nset = bytes([1, 0xFF, 1, 0, 0xFF, 0xFF, 0x1F, 0])
    rows = tuple(range(1000))
    o = t.object_index("dvd")
    cases = {"bare tuple index": lambda: rows[417],
             "Table.next_raw (generated lookup)": lambda: t.next_raw(o, 0),
             "BEST, fast path": lambda: fast.handle(P.BEST, best),
             "NEXT, fast path": lambda: fast.handle(P.NEXT, nxt),
             "NEXT, reference responder": lambda: ref.handle(P.NEXT, nxt),
             "NEXT_SET of 21 objects, reference": lambda: ref.handle(P.NEXT_SET, nset)}
    res = {}
    for name, fn in cases.items():
        runs = [min(timeit.repeat(fn, number=2000, repeat=5)) / 2000 for _ in range(3)]
        res[name] = runs
    base = statistics.median(res["bare tuple index"])
    for name, runs in res.items():
        med = statistics.median(runs)
        print(f"  {name:<38} {med * 1e6:7.2f} µs  (x{med / base:6.1f} the bare index; "
              f"spread {min(runs) * 1e6:.2f}..{max(runs) * 1e6:.2f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--labels", type=int, default=10)
    ap.add_argument("--skip-latency", action="store_true")
    args = ap.parse_args(argv)
    print("NEXT query time (per call, min of 5 repeats, 3 runs):")
    query_time(args)
    if not args.skip_latency:
        latency(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
