"""``graspaff simulate`` — write a seeded synthetic trial set shaped like the thesis's."""

from __future__ import annotations

import argparse
import sys

from graspaff import simulate as sim
from graspaff.argtypes import Whole


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="trial CSV to write (atomically; default: none — give --out, --store or both)")
    p.add_argument("--store", help="also (or instead) import the trials into this SQLite store (default: none)")
    p.add_argument("--schema", help="schema TOML (default: the --store's schema if it exists, "
                                    "else the bundled grasp schema)")
    p.add_argument("--seed", type=Whole(0), default=sim.DEFAULT_SEED, help="random seed (default %(default)s)")
    p.add_argument("--trials", type=Whole(1), default=sim.DEFAULT_TRIALS,
                   help="total number of trials (default %(default)s, as in the thesis)")
    p.add_argument("--min-reps", type=Whole(1), default=3,
                   help="fewest repetitions per object x action (default %(default)s, >= 1)")
    p.add_argument("--max-reps", type=Whole(1), default=10,
                   help="most repetitions per object x action (default %(default)s, >= --min-reps)")
    p.add_argument("--names", action="store_true", help="write state names instead of 1-based codes")
    p.add_argument("--print-truth", action="store_true", help="print the ground-truth network and exit")


def run(args: argparse.Namespace) -> int:
    from graspaff.errors import InputError
    from graspaff.sources import resolve_schema
    from graspaff.trials import write_trials_csv
    if args.min_reps < 1:
        raise InputError("must be at least 1", column="--min-reps", value=args.min_reps)
    if args.min_reps > args.max_reps:
        raise InputError("--min-reps is larger than --max-reps", column="--min-reps",
                         value=f"{args.min_reps} > {args.max_reps}",
                         allowed="--min-reps <= --max-reps")
    if args.trials < 1:
        raise InputError("must be at least 1", column="--trials", value=args.trials)
    schema = resolve_schema(args.schema, args.store)
    truth = sim.grasp_ground_truth(schema)
    if args.print_truth:
        print(truth.describe(schema))
        return 0
    if not args.out and not args.store:
        print("graspaff simulate: give --out FILE and/or --store FILE (or --print-truth)",
              file=sys.stderr)
        return 2
    trials = sim.simulate_trials(schema, seed=args.seed, n_trials=args.trials,
                                 min_reps=args.min_reps, max_reps=args.max_reps, truth=truth)
    if args.out:
        write_trials_csv(args.out, trials, schema, names=args.names)
        print(f"wrote {len(trials)} trials ({len(schema.catalog)} objects, "
              f"{schema.n_actions()} actions, seed {args.seed}) to {args.out}")
    if args.store:
        from graspaff.store import TrialStore
        with TrialStore(args.store, schema) as store:
            n = store.add_trials(trials)  # new ids: simulated ids carry no identity
            where = store.path  # a URL is shown without its password
        print(f"stored {n} trials in {where}")
    return 0
