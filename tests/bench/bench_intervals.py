"""Coverage of the stored credible intervals on simulated data with a known truth (issue 11).

For several simulator seeds: sample trials from the documented ground truth
(``graspaff.simulate``), learn the networks as ``graspaff build`` does (layering, the
default ESS), compute each network's 90 % interval of P(goal state | a, o), and count, over
every catalog object × action with support > 0, how often the interval contains the true
probability. A calibrated 90 % interval covers the truth in about 90 % of the entries; the
figure is printed per network with the mean width and, for comparison, the coverage of the
same interval built with the *true* parents (the well-specified case).

Run: ``.venv/bin/python tests/bench/bench_intervals.py [--seeds 6] [--trials 758]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main() -> int:
    from graspaff.compiler.build import learn_models
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.infer.inference import support_compact
    from graspaff.compiler.learn.params import fit_network
    from graspaff.compiler.infer.uncertainty import interval_compact
    from graspaff.schema import default_schema
    from graspaff.simulate import grasp_ground_truth, simulate_trials

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--trials", type=int, default=758)
    ap.add_argument("--level", type=float, default=0.9)
    args = ap.parse_args()
    schema = default_schema()
    truth = grasp_ground_truth(schema)
    tpa = [schema.index(p) for p in truth.parents]
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    actions = [(g, p) for g in range(schema.cards[schema.action_vars[0]])
               for p in range(schema.cards[schema.action_vars[1]])]
    tally: dict[str, list] = {}
    t0 = time.perf_counter()
    for seed in range(1, args.seeds + 1):
        trials = simulate_trials(schema, seed=seed, n_trials=args.trials)
        data = Dataset.from_trials(trials, schema)
        models = {n: m for n, (m, _, _) in learn_models(data, ("dp", "k2", "en"), seed=seed).items()}
        parents = [()] * schema.n
        parents[schema.goal_index] = tuple(tpa)
        models["true parents"] = fit_network(data, parents, name="truth", method="hand")
        for name, model in models.items():
            iv = interval_compact(model, level=args.level, seed=seed).compact
            sup = support_compact(model, data)
            hit = tally.setdefault(name, [])
            for obj in schema.catalog:
                for a in actions:
                    codes = tuple(obj.features) + a
                    if sup.at(codes) == 0:
                        continue
                    lo, hi = iv.at(codes)
                    p = truth.cpt[tuple(codes[q.index(v)] for v in tpa)][schema.goal_state]
                    hit.append((lo <= p <= hi, hi - lo))
    print(f"{args.seeds} simulated data sets of {args.trials} trials, {args.level:.0%} intervals, "
          f"entries = catalog objects x actions with support > 0 ({time.perf_counter() - t0:.0f} s)")
    print("network | entries | coverage | mean width")
    print("---|---|---|---")
    for name, rows in tally.items():
        cov = np.mean([h for h, _ in rows])
        print(f"{name} | {len(rows)} | {cov:.1%} | {np.mean([w for _, w in rows]):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
