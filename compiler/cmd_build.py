"""``graspaff build`` — rebuild the compiled table from a trial CSV or store.

The new table is written atomically and only after it has been loaded back through the
runtime and checked entry by entry against the exact inference; the old file stays in
place until then. Same inputs, parameters and seed give a byte-identical file. A summary of
what changed against the previous table goes to stdout; progress to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time

DEFAULT_OUT = "tables/grasp.msgpack"


def configure(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--data", metavar="FILE",
                     help="trial CSV or .sqlite store (default: the bundled simulated trials)")
    src.add_argument("--store", metavar="FILE", help="trial store (.sqlite); same as --data")
    p.add_argument("--schema", metavar="FILE",
                   help="schema TOML (default: the store's, or the bundled grasp schema)")
    p.add_argument("--out", metavar="FILE", default=DEFAULT_OUT,
                   help=f"table to write (default: {DEFAULT_OUT})")
    p.add_argument("--networks", default="dp,dpmcmc,k2,en,bma",
                   help="comma-separated networks: dp, dpmcmc, k2, en, bma (default: all)")
    p.add_argument("--default", default="dp", help="the network queries use by default (dp)")
    p.add_argument("--seed", type=int, default=0, help="DP+MCMC seed (default 0)")
    p.add_argument("--ess", type=float, default=None,
                   help="parameter prior ESS (default: 10%% of the trials, thesis 4.4)")
    from graspaff.compiler.settings import DEFAULT_SETTINGS, LAYERING_HELP
    p.add_argument("--structure-ess", type=float, default=DEFAULT_SETTINGS.structure_ess,
                   help=f"BDeu score ESS for structure learning (default {DEFAULT_SETTINGS.structure_ess:g})")
    p.add_argument("--no-layering", dest="layering", action="store_false",
                   default=DEFAULT_SETTINGS.layering, help=LAYERING_HELP)
    p.add_argument("--built-at", type=int, default=None, metavar="UNIX",
                   help="build time to record (default: SOURCE_DATE_EPOCH, else the newest trial)")
    p.add_argument("--dry-run", action="store_true",
                   help="build, verify and summarise, but do not write the table")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    from graspaff.compiler.build import BuildError, rebuild
    from graspaff.schema import load_schema

    networks = [n.strip() for n in args.networks.split(",") if n.strip()]
    if not networks:
        raise BuildError("--networks: no network given; allowed: dp, dpmcmc, k2, en, bma")
    if args.ess is not None and not args.ess > 0:
        raise BuildError(f"--ess must be positive (got {args.ess})")
    start = time.monotonic()

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[{time.monotonic() - start:5.1f}s] {msg}", file=sys.stderr, flush=True)

    schema = load_schema(args.schema) if args.schema else None
    result, lines = rebuild(args.out, data=args.store or args.data, schema=schema,
                            networks=networks, default=args.default, seed=args.seed,
                            ess=args.ess, structure_ess=args.structure_ess,
                            layering=args.layering, built_at=args.built_at,
                            write=not args.dry_run, progress=progress)
    print(("dry run, not written: " if args.dry_run else "wrote ") + str(args.out))
    for line in lines:
        print(line)
    return 0
