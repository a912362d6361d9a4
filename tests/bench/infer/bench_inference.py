"""Benchmark: the full extended-space table per topology vs pgmpy VariableElimination.

For each topology (DP, K2, EN learned on the bundled trials, and the simulator's ground
truth) we time :func:`~graspaff.compiler.infer.inference.stability_table` — every query of the
extended space, 960 object points × 15 action points = 14 400 — against issuing the same
queries one by one through pgmpy's ``VariableElimination`` (one engine per network, built
once). The answers are compared as well. Run:

    .venv/bin/python tests/bench/infer/bench_inference.py [--queries N] [--repeat R]

``--queries N`` times pgmpy on a seeded random sample of N of the 14 400 queries and
scales its time to the whole space (per-query cost × 14 400); the default 0 issues all.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.infer.inference import ext_shape, query_axes, stability_table
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.pgmpy_adapter import variable_elimination_queries
from graspaff.compiler.learn.structure import learn_structure
from graspaff.schema import default_schema, default_schema_path, iter_points


def topologies(schema, data):
    out = {m.upper(): learn_structure(data, m).parents for m in ("dp", "k2", "en")}
    truth = [()] * schema.n
    truth[schema.goal_index] = tuple(schema.index(n) for n in ("height", "rigidity", "texture", "grasp"))
    out["TRUTH"] = tuple(truth)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=0, help="pgmpy sample size (0 = all 14 400)")
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of our table build (best of)")
    args = ap.parse_args()
    schema = default_schema()
    data = load_dataset(default_schema_path().parent / "trials.csv", schema)
    axes = query_axes(schema)
    points = list(iter_points(ext_shape(schema)))
    rng = np.random.default_rng(0)
    chosen = (points if args.queries <= 0 else
              [points[i] for i in sorted(rng.choice(len(points), args.queries, replace=False))])
    queries = [{v: c for v, c in zip(axes, pt) if c < schema.cards[v]} for pt in chosen]
    print(f"extended space: {len(points)} queries per network; pgmpy issues {len(queries)}")
    print(f"{'network':8} {'ours (ms)':>10} {'pgmpy VE (s)':>13} {'per query (ms)':>15} "
          f"{'ratio':>9} {'max |diff|':>11}")
    nets = {name: fit_network(data, pa, name=name, method=name.lower())
            for name, pa in topologies(schema, data).items()}
    variable_elimination_queries(nets["DP"], queries[:3])  # warm-up: pgmpy's import
    for name, net in nets.items():
        best = min(_timed(lambda: stability_table(net)) for _ in range(args.repeat))
        table = stability_table(net)
        t0 = time.perf_counter()
        ref = variable_elimination_queries(net, queries)
        ve = time.perf_counter() - t0
        ve_full = ve / len(queries) * len(points)
        ours = np.array([table[pt] for pt in chosen])
        diff = float(np.abs(ours - ref).max())
        print(f"{name:8} {best * 1e3:10.2f} {ve_full:13.2f} {ve / len(queries) * 1e3:15.3f} "
              f"{ve_full / best:9.0f}x {diff:11.2e}")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
