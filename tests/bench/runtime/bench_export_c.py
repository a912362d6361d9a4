"""Benchmark: the C that ``graspaff export-c`` generates beside the Python runtime.

Run: .venv/bin/python tests/bench/runtime/bench_export_c.py [--points N] [--reps R]

One run, on this machine, on the shipped table (default network), both measured in the same
process run:

1. raw lookups: ``PREFIX_stability_ext(net, obj_ext, act_ext, out)`` in C (host gcc -O2,
   called through the generated API, timed with CLOCK_MONOTONIC around R passes over N
   precomputed pseudo-random points) against ``Table.stability_raw(obj_ext, act_ext, net)``
   in CPython over the *same* N points (indices precomputed into a list; the bare loop's
   cost is printed too and not subtracted). The two alternate for 3 rounds and each keeps
   its best, so a busy moment on a shared machine does not land on one side only. Printed as answers per second
   and the ratio C / Python.
2. whole frames: ``PREFIX_handle_frame`` over every valid request frame of the table (held in
   memory) against the Python :class:`Responder` (its compiled fast path) answering the same
   frames, also as answers per second and a ratio.

The points follow one LCG (x = x * 1103515245 + 12345 mod 2^31), drawn the same way on both
sides, so both answer the same questions. Build flags: ``c_toolchain.HOST_FLAGS``.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "support"))

import export_c_support as S  # noqa: E402
from graspaff.compiler.emit.export_c import generate, write_export  # noqa: E402
from graspaff.runtime.table import format as fmt  # noqa: E402
from graspaff.runtime.protocol.responder import Responder  # noqa: E402
from graspaff.runtime.table.lookup import Table, default_table_path  # noqa: E402


def points(n: int, n_obj: int, n_act: int) -> list[tuple[int, int]]:
    x, out = 1, []
    for _ in range(n):
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF
        o = x % n_obj
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF
        out.append((o, x % n_act))
    return out


def best_of(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=200_000)
    ap.add_argument("--reps", type=int, default=50, help="C passes over the points")
    args = ap.parse_args(argv)
    tc = S.compiler()
    if tc is None:
        print("skipped: no host C compiler (gcc)")
        return 0
    contents = fmt.decode_table(default_table_path().read_bytes())
    table = Table(contents)
    net = table.default_network
    with tempfile.TemporaryDirectory() as tmp:
        write_export(generate(contents, "grasp"), tmp)
        exe = S.build_harness(tc, Path(tmp), "grasp")

        # 1. raw lookups (C and Python alternate, best of 3 rounds each: the machine is shared)
        pts = points(args.points, table.n_object_points, table.n_action_points)
        f = table.stability_raw

        def py():
            for o, a in pts:
                f(o, a, net)

        def bare():
            for o, a in pts:
                pass
        c_rate = py_rate = 0.0
        for _ in range(3):
            secs, answers, _ = S.run(exe, "bench", str(args.points), str(args.reps)).split()
            c_rate = max(c_rate, int(answers) / float(secs))
            py_rate = max(py_rate, len(pts) / best_of(py, 3))
        bare_t = best_of(bare)
        print(f"raw stability lookup, {len(pts)} precomputed points, default network "
              f"({table.networks[net]}):")
        print(f"  C  {tc.version()} -O2: {c_rate / 1e6:8.1f} M answers/s  "
              f"({1e9 / c_rate:6.1f} ns each; {args.reps} passes)")
        print(f"  Python Table.stability_raw: {py_rate / 1e6:8.2f} M answers/s  "
              f"({1e9 / py_rate:6.1f} ns each; bare loop {1e9 * bare_t / len(pts):.1f} ns)")
        print(f"  ratio C / Python: {c_rate / py_rate:.0f}x")

        # 2. whole frames through the handler vs the responder
        frames = S.valid_frames(table, 0x600, random.Random(1))
        data = b"".join(S.RECORD.pack(i, d, bytes(x).ljust(8, b"\0")) for i, d, x in frames)
        resp = Responder(table)
        handle = resp.handle
        req = [(i - 0x600, bytes(x[:d])) for i, d, x in frames]

        def pyf():
            for off, payload in req:
                handle(off, payload)
        cf_rate = pf_rate = 0.0
        for _ in range(3):
            secs, answers, _ = S.run(exe, "bench_frames", "20", data=data).split()
            cf_rate = max(cf_rate, int(answers) / float(secs))
            pf_rate = max(pf_rate, len(req) / best_of(pyf, 1))
        print(f"every valid request frame ({len(req)}), answered to frames:")
        print(f"  C  handle_frame: {cf_rate / 1e6:8.2f} M frames/s")
        print(f"  Python Responder.handle (fast path): {pf_rate / 1e6:8.3f} M frames/s")
        print(f"  ratio C / Python: {cf_rate / pf_rate:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
