"""Benchmark: exact structure DP (scores + edge marginals + MAP DAG) against pgmpy.

Run: .venv/bin/python tests/bench/learn/bench_structure.py [--quick]

Data: forward samples of a random discrete BN (2–3 states, ≤ 2 parents per node). Prints
1. our exact DP for n = 8, 12, 16, 20 (max fan-in 4) split into scoring and DP time, with
   peak memory, and the growth factor per step of 4 variables;
2. growth with the number of rows (n = 16);
3. beside pgmpy's ExhaustiveSearch (n = 4, 5): time ratio and whether the optimum agrees;
4. beside pgmpy's HillClimbSearch (BDeu, same fan-in): time ratio and the score it reaches
   against the exact optimum (the DP's MAP without the structure prior).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import warnings

import numpy as np

from graspaff.compiler.learn.bdeu import build_family_table
from graspaff.compiler.learn.dp import exact_dp, map_dag

ESS = 10.0


def simulate(n: int, rows: int, seed: int = 0) -> tuple[np.ndarray, tuple[int, ...]]:
    """Rows from a random BN: node order 0..n−1, each node ≤ 2 random earlier parents."""
    rng = np.random.default_rng(seed)
    cards = tuple(int(c) for c in rng.integers(2, 4, n))
    X = np.zeros((rows, n), dtype=np.int64)
    for i in range(n):
        k = int(min(i, rng.integers(0, 3)))
        pa = rng.choice(i, size=k, replace=False) if k else np.zeros(0, dtype=np.int64)
        q = int(np.prod([cards[p] for p in pa])) if k else 1
        cpt = rng.dirichlet(np.full(cards[i], 0.5), size=q)           # peaked CPTs
        cfg = np.zeros(rows, dtype=np.int64)
        for p in pa:
            cfg = cfg * cards[p] + X[:, p]
        u = rng.random(rows)[:, None]
        X[:, i] = (u > np.cumsum(cpt[cfg], axis=1)).sum(axis=1).clip(0, cards[i] - 1)
    # Keep only the states that occur: pgmpy takes a variable's states from the data, so
    # both sides then score the same state spaces.
    out = np.zeros_like(X)
    for i in range(n):
        _, out[:, i] = np.unique(X[:, i], return_inverse=True)
    return out, tuple(int(c) for c in out.max(axis=0) + 1)


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def ours(X, cards, k):
    n = X.shape[1]
    t0 = time.perf_counter()
    table = build_family_table(X, np.zeros_like(X, dtype=bool), cards, ess=ESS, max_parents=k,
                               allowed=~np.eye(n, dtype=bool))
    t1 = time.perf_counter()
    res = exact_dp(table)
    t2 = time.perf_counter()
    return table, res, t1 - t0, t2 - t1


def frame(X):
    import pandas as pd
    return pd.DataFrame(X, columns=[f"x{j}" for j in range(X.shape[1])])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n up to 16 and fewer rows")
    args = ap.parse_args(argv)
    sizes = [8, 12, 16] if args.quick else [8, 12, 16, 20]
    rows = 758
    k = 4
    print(f"exact DP, max fan-in {k}, {rows} rows, ESS {ESS}")
    print(f"{'n':>3} {'families':>9} {'scores s':>9} {'DP+MAP s':>9} {'total s':>8} {'x prev':>7} {'peak MB':>8}")
    prev = None
    for n in sizes:
        X, cards = simulate(n, rows, seed=n)
        table, res, ts, td = ours(X, cards, k)
        tot = ts + td
        grow = f"{tot / prev:7.1f}" if prev else "      -"
        print(f"{n:>3} {table.n_families:>9} {ts:>9.2f} {td:>9.2f} {tot:>8.2f} {grow} {rss_mb():>8.0f}")
        prev = tot

    n_rows = 16
    print(f"\nrows scaling, n = {n_rows}, max fan-in {k}")
    print(f"{'rows':>6} {'scores s':>9} {'DP+MAP s':>9} {'x prev (scores)':>16}")
    prev = None
    for N in ([250, 1000, 4000] if args.quick else [250, 500, 1000, 2000, 4000, 8000]):
        X, cards = simulate(n_rows, N, seed=1)
        _, _, ts, td = ours(X, cards, k)
        grow = f"{ts / prev:16.2f}" if prev else "               -"
        print(f"{N:>6} {ts:>9.2f} {td:>9.2f} {grow}")
        prev = ts

    warnings.filterwarnings("ignore")
    import logging
    logging.disable(logging.WARNING)
    from pgmpy.estimators import BDeu, ExhaustiveSearch, HillClimbSearch

    print("\nbeside pgmpy ExhaustiveSearch (BDeu, no structure prior), 758 rows")
    print(f"{'n':>3} {'ours s':>8} {'pgmpy s':>8} {'pgmpy/ours':>10} {'our best':>11} {'pgmpy best':>11}")
    for n in (4, 5):
        X, cards = simulate(n, rows, seed=100 + n)
        t0 = time.perf_counter()
        table, res, ts, td = ours(X, cards, n - 1)
        _, best = map_dag(table, prior=False)
        t_ours = time.perf_counter() - t0
        df = frame(X)
        sc = BDeu(df, equivalent_sample_size=ESS)
        t0 = time.perf_counter()
        dag = ExhaustiveSearch(df, scoring_method=sc).estimate()
        t_pg = time.perf_counter() - t0
        print(f"{n:>3} {t_ours:>8.3f} {t_pg:>8.2f} {t_pg / t_ours:>10.0f} {best:>11.3f} {sc.score(dag):>11.3f}")

    print(f"\nbeside pgmpy HillClimbSearch (BDeu, max in-degree {k}), 758 rows")
    print(f"{'n':>3} {'ours s':>8} {'HC s':>8} {'HC/ours':>8} {'optimum':>11} {'HC score':>11} {'gap nats':>9}")
    for n in sizes:
        X, cards = simulate(n, rows, seed=n)
        t0 = time.perf_counter()
        table, res, ts, td = ours(X, cards, k)
        _, best = map_dag(table, prior=False)
        t_ours = time.perf_counter() - t0
        df = frame(X)
        sc = BDeu(df, equivalent_sample_size=ESS)
        t0 = time.perf_counter()
        dag = HillClimbSearch(df).estimate(scoring_method=sc, max_indegree=k, show_progress=False)
        t_hc = time.perf_counter() - t0
        hs = sc.score(dag)
        print(f"{n:>3} {t_ours:>8.2f} {t_hc:>8.2f} {t_hc / t_ours:>8.2f} {best:>11.2f} {hs:>11.2f} "
              f"{best - hs:>9.2f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
