"""Benchmark: the two meanings of an unknown object feature, by held-out log loss.

Leave one object out with one object feature masked at a time
(:func:`graspaff.compiler.evaluate.unknown_eval.masked_loo`): structures learned once on all trials
(``graspaff build``'s defaults), parameters re-fit per fold; every held-out trial predicted
with each of its object features unknown in turn, under ``independent`` and ``catalog``
(the fold's training objects). Prints the mean log loss (nats) per network and meaning,
the loss with nothing masked, and catalog − independent (negative: catalog predicts
better). Run:

    .venv/bin/python tests/bench/learn/bench_unknowns.py [--data FILE] [--schema FILE]
        [--networks dp,dpmcmc,k2,en,bma] [--relearn] [--by-feature]

``--relearn`` learns the structures afresh in every fold (slower; the stricter reading).
"""

from __future__ import annotations

import argparse
import time

from graspaff.compiler.tabulate import learn_models, load_trials
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.evaluate.unknown_eval import masked_loo
from graspaff.compiler.infer.unknowns import DEFAULT_UNKNOWN, UNKNOWN_MEANINGS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="trial CSV or store (default: the bundled trials)")
    ap.add_argument("--schema", help="schema TOML (default: the store's or the grasp schema)")
    ap.add_argument("--networks", default="dp,dpmcmc,k2,en,bma")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--relearn", action="store_true", help="re-learn structures per fold")
    ap.add_argument("--by-feature", action="store_true", help="also the loss per masked feature")
    args = ap.parse_args()
    schema = None
    if args.schema:
        from graspaff.schema import load_schema
        schema = load_schema(args.schema)
    trials, schema = load_trials(args.data, schema)
    data = Dataset.from_trials(trials, schema)
    nets = [n.strip() for n in args.networks.split(",") if n.strip()]
    t0 = time.perf_counter()
    learned = learn_models(data, nets, seed=args.seed)
    models = {n: m for n, (m, _, _) in learned.items()}
    relearn = None
    if args.relearn:
        def relearn(train):
            return {n: m for n, (m, _, _) in learn_models(train, nets, seed=args.seed).items()}
    res = masked_loo(data, models, relearn=relearn)
    dt = time.perf_counter() - t0
    print(f"schema {schema.name!r}: {data.n_rows} trials, {res.settings['objects']} objects; "
          f"{res.settings['structure']}; {len(res.matched)} (trial, masked feature) pairs, "
          f"{res.matched.mean():.1%} with a training object sharing the known features")
    print(f"mean log loss of the held-out outcome, nats ({dt:.1f} s)")
    head = ["network", "known", *UNKNOWN_MEANINGS, "catalog-indep"]
    print("  ".join(f"{h:>13}" for h in head))
    for row in res.rows():
        print("  ".join([f"{row[0]:>13}"] + [f"{x:>13.4f}" for x in row[1:]]))
    if args.by_feature:
        for n in res.names:
            parts = [f"{f}: {res.by_feature[n]['independent'][f]:.4f} / "
                     f"{res.by_feature[n]['catalog'][f]:.4f}"
                     for f in res.by_feature[n]["independent"]]
            print(f"  {n} (independent / catalog) " + "; ".join(parts))
    print(f"better over all networks: {res.better()}; build default now: {DEFAULT_UNKNOWN}")


if __name__ == "__main__":
    main()
