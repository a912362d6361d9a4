"""``graspaff simulate`` — write a seeded synthetic trial set shaped like the thesis's."""

from __future__ import annotations

import argparse
import sys

from graspaff import simulate as sim
from graspaff.argtypes import Number, Whole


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
    p.add_argument("--objects", type=Whole(1), default=None,
                   help="a schema with measured features: how many objects the truth draws "
                        "(default 30)")
    p.add_argument("--noise", type=Number(0.0, 0.5), default=None,
                   help="a schema with measured features: the measurement noise's standard "
                        "deviation as a fraction of each declared range (default 0.01)")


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
    if schema.measured_vars:
        return _run_measured(args, schema)
    if args.objects is not None or args.noise is not None:
        raise InputError("only for a schema with measured features", column="--objects/--noise",
                         allowed="a --schema whose [[variable]] tables declare unit/range/cuts or learn")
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


def _run_measured(args: argparse.Namespace, schema) -> int:
    """A schema with measured features: the documented truth of graspaff.simulate_measured
    (objects with true values, hidden thresholds, per-trial measurement noise)."""
    from graspaff import simulate_measured as simm
    from graspaff.errors import InputError
    from graspaff.trials import write_trials_csv
    n_objects = simm.DEFAULT_OBJECTS if args.objects is None else args.objects
    noise = simm.DEFAULT_NOISE if args.noise is None else args.noise
    if n_objects < 1:
        raise InputError("must be at least 1", column="--objects", value=n_objects)
    if not 0.0 <= noise <= 0.5:
        raise InputError("out of range", column="--noise", value=noise,
                         allowed="a fraction of the range, 0 .. 0.5")
    truth = simm.measured_truth(schema, seed=args.seed, n_objects=n_objects, noise=noise)
    if args.print_truth:
        print(truth.describe())
        return 0
    if not args.out and not args.store:
        print("graspaff simulate: give --out FILE and/or --store FILE (or --print-truth)",
              file=sys.stderr)
        return 2
    trials = simm.simulate_measured(truth, seed=args.seed, n_trials=args.trials)
    if args.out:
        write_trials_csv(args.out, trials, schema, names=args.names)
        print(f"wrote {len(trials)} measured trial{'s' * (len(trials) != 1)} ({n_objects} "
              f"object{'s' * (n_objects != 1)}, noise {noise:.1%}, "
              f"seed {args.seed}) to {args.out}")
    if args.store:
        from graspaff.store import TrialStore
        with TrialStore(args.store, schema) as store:
            n = store.add_trials(trials)
            where = store.path
        print(f"stored {n} trials in {where}")
    return 0
