"""``graspaff build`` — rebuild the compiled table from a trial CSV or store.

The new table is written atomically and only after it has been loaded back through the
runtime and checked entry by entry against the exact inference; the old file stays in
place until then. Same inputs, parameters and seed give a byte-identical file. A summary of
what changed against the previous table goes to stdout; progress to stderr (a terminal only).

Where the table goes follows the one rule of :mod:`graspaff.runtime.table.location`: ``--table``
(or ``--out``), else ``GRASPAFF_TABLE``, else the per-user data directory, so ``query``,
``serve`` and ``tui`` answer from the table just built, from any working directory.
"""

from __future__ import annotations

import argparse

from graspaff.argtypes import Number, Whole


def configure(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--data", metavar="FILE",
                     help="trial CSV or .sqlite store (default: the bundled simulated trials)")
    src.add_argument("--store", metavar="FILE", help="trial store (.sqlite or postgresql:// URL); "
                                                     "same as --data (default: --data's)")
    p.add_argument("--schema", metavar="FILE",
                   help="schema TOML (default: the store's, or the bundled grasp schema)")
    p.add_argument("--table", "--out", dest="out", metavar="FILE", default=None,
                   help="table to write (default: $GRASPAFF_TABLE, else "
                        "$XDG_DATA_HOME/graspaff/table.msgpack, the table query/serve/tui read)")
    add_network_arguments(p)
    p.add_argument("--seed", type=Whole(0), default=0, help="DP+MCMC seed (default 0)")
    p.add_argument("--ess", type=Number(0, lo_open=True), default=None,
                   help="parameter prior ESS (default: 10%% of the trials, thesis 4.4)")
    from graspaff.compiler.settings import DEFAULT_SETTINGS, LAYERING_HELP
    p.add_argument("--structure-ess", type=Number(0, lo_open=True), default=DEFAULT_SETTINGS.structure_ess,
                   help=f"BDeu score ESS for structure learning (default {DEFAULT_SETTINGS.structure_ess:g})")
    p.add_argument("--no-layering", dest="layering", action="store_false",
                   default=DEFAULT_SETTINGS.layering, help=LAYERING_HELP)
    p.add_argument("--built-at", type=Whole(0, 2**32 - 1), default=None, metavar="UNIX",
                   help="build time to record (default: SOURCE_DATE_EPOCH, else the newest trial)")
    p.add_argument("--no-protocol", dest="protocol", action="store_false",
                   help="build a table the CAN/socket protocol cannot carry (too many variables, "
                        "states, actions or catalog objects) for in-process use only; it is "
                        "marked so and 'graspaff serve' refuses it")
    p.add_argument("--no-next-trial", dest="next_trial", action="store_false",
                   help="store no next-trial choice (no NEXT answers; for runtimes that "
                        "predate the optional 'next' block)")
    p.add_argument("--no-intervals", dest="intervals", action="store_false",
                   help="do not store the 90%% credible interval of P(goal state | action, "
                        "object) per entry (smaller, faster build)")
    p.add_argument("--interval-level", type=Number(0, 1, lo_open=True, hi_open=True), default=0.9, metavar="P",
                   help="credible level of the stored intervals (default 0.9)")
    p.add_argument("--interval-bootstrap", type=Whole(0), default=None, metavar="B",
                   help="bootstrap resamples of the trials whose structures the intervals "
                        "average over (structure uncertainty; default 12, 0: off; costs B "
                        "structure searches)")
    p.add_argument("--unknown", choices=("independent", "catalog"), default=None,
                   help="what an unknown object feature means: independent (the network's own "
                        "marginal) or catalog (the trials' objects sharing the known features); "
                        "default independent, the better one on held-out objects (docs/method.md)")
    p.add_argument("--pea-prior", choices=("uniform", "design"), default=None,
                   help="PEA's P(a): uniform (rank by P(goal state | o, a)) or design (the "
                        "trials' action frequencies); default: the schema's [goal] pea_prior, "
                        "else uniform")
    p.add_argument("--max-parents", type=Whole(1), default=None, metavar="K",
                   help="fan-in of the learned networks (dp, dpmcmc, k2, bma); default: the "
                        "largest whose families to score stay within 2^16 (docs/schema.md)")
    from graspaff.compiler.settings import add_mcmc_arguments
    add_mcmc_arguments(p)
    p.add_argument("--mcmc-budget", type=Number(0, lo_open=True), default=None, metavar="SECONDS",
                   help="DP+MCMC: start no doubling round that would end after SECONDS "
                        "(default: no clock bound; the sample count then depends on the "
                        "machine's speed, so the table is reproducible only without it)")
    p.add_argument("--max-memory", type=Number(0, lo_open=True), default=1024, metavar="MIB",
                   help="refuse, before learning, a build whose plan needs more (default 1024)")
    p.add_argument("--max-time", type=Number(0, lo_open=True), default=60, metavar="SECONDS",
                   help="refuse, before learning, a build whose plan takes longer (default 60)")
    p.add_argument("--plan", action="store_true",
                   help="print the plan (every stage's estimated time and memory) and exit")
    p.add_argument("--dry-run", action="store_true",
                   help="build, verify and summarise, but do not write the table")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress on stderr (it is shown on a terminal only)")


NETWORKS_HELP = ("comma-separated networks: dp, dpmcmc, k2, en, bma (default: all, "
                 "%(default)s)")


def add_network_arguments(p: argparse.ArgumentParser, default_help: str | None = None) -> None:
    """``--networks`` and ``--default``, shared by ``build`` and ``report``."""
    p.add_argument("--networks", default="dp,dpmcmc,k2,en,bma", metavar="A,B", help=NETWORKS_HELP)
    p.add_argument("--default", default=None, metavar="NETWORK",
                   help=default_help or
                   "the network queries use by default: a name or a 1-based index into "
                   "--networks (default: the first of --networks, so dp by default and "
                   "k2 for --networks k2)")


def parse_networks(args: argparse.Namespace) -> list[str]:
    """``args.networks`` as a list (and ``args.default`` resolved to a name), or a
    :class:`~graspaff.compiler.tabulate.BuildError` naming what is wrong."""
    from graspaff.compiler.tabulate import NETWORK_METHODS, BuildError
    networks = [n.strip() for n in args.networks.split(",") if n.strip()]
    if not networks:
        raise BuildError("--networks: no network given; allowed: dp, dpmcmc, k2, en, bma")
    unknown = [n for n in networks if n not in NETWORK_METHODS]
    if unknown:
        raise BuildError(f"unknown network {unknown[0]!r}; allowed: {', '.join(NETWORK_METHODS)}")
    if len(set(networks)) != len(networks):
        raise BuildError(f"a network is listed twice: {', '.join(networks)}")
    if args.default is None:
        args.default = networks[0]    # a single --networks choice is its own default
    elif args.default.isdigit():
        if not 1 <= int(args.default) <= len(networks):
            raise BuildError(f"--default {args.default}: allowed 1..{len(networks)} (the "
                             f"networks {', '.join(networks)}) or a network name")
        args.default = networks[int(args.default) - 1]  # 1-based, as every code on the line
    return networks


def run(args: argparse.Namespace) -> int:
    from graspaff.compiler.tabulate import BuildError, rebuild
    from graspaff.compiler.settings import DEFAULT_SETTINGS, BuildSettings

    networks = parse_networks(args)
    if args.ess is not None and not args.ess > 0:
        raise BuildError(f"--ess must be positive (got {args.ess})")
    if args.max_parents is not None and args.max_parents < 0:
        raise BuildError(f"--max-parents must be a whole number >= 0 (got {args.max_parents})")
    for flag, v in (("--max-memory", args.max_memory), ("--max-time", args.max_time),
                    ("--mcmc-budget", args.mcmc_budget)):
        if v is not None and not v > 0:
            raise BuildError(f"{flag} must be positive (got {v:g})")
    from graspaff.compiler.settings import mcmc_options_from_args
    from graspaff.console import stage_progress
    from graspaff.runtime.table.location import table_for_writing
    from graspaff.sources import resolve_schema

    data = args.store or args.data
    schema = resolve_schema(args.schema, data) if args.schema else None
    where = table_for_writing(args.out)
    if where.source != "user data dir" and not args.dry_run:
        from graspaff.atomic import check_writable_file
        try:  # a mistyped path fails now, not after the build
            check_writable_file(where.path)
        except OSError as exc:
            raise BuildError(f"{exc.filename}: cannot write the table ({exc.strerror}); "
                             f"nothing was built") from None
    from graspaff.compiler.tabulate import NETWORK_METHODS
    methods = {NETWORK_METHODS.get(n, n) for n in networks}
    # The stages rebuild() announces: the data, each structure, inference, encoding, writing.
    stages = 1 + len(methods) + 2 + (not args.dry_run)
    settings = BuildSettings(
        networks=tuple(networks), default=args.default, seed=args.seed,
        learning=mcmc_options_from_args(args, DEFAULT_SETTINGS.replace(
            param_ess=args.ess, structure_ess=args.structure_ess, layering=args.layering)),
        unknown=args.unknown, pea_prior=args.pea_prior, intervals=args.intervals,
        interval_level=args.interval_level, protocol=args.protocol, built_at=args.built_at,
        max_parents=args.max_parents, mcmc_max_given=args.max_samples is not None,
        mcmc_budget=args.mcmc_budget, max_bytes=int(args.max_memory * 2**20),
        max_seconds=args.max_time, next_trial=args.next_trial,
        interval_bootstrap=args.interval_bootstrap)
    if args.plan:
        plan = rebuild(where.path, settings, data=data, schema=schema, plan_only=True)
        for line in plan.lines():
            print(line)
        refusal = plan.refusal()
        print(refusal if refusal else "the plan fits the limits")
        return 0
    with stage_progress("build", stages, quiet=args.quiet) as say:
        result, lines = rebuild(where.path, settings, data=data, schema=schema,
                                write=not args.dry_run, progress=say)
    print(("dry run, not written: " if args.dry_run else "wrote ") + str(where))
    for line in lines:
        print(line)
    return 0
