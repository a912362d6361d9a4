"""``graspaff learn`` — learn a network structure from trials (thesis 4.3).

``--json`` prints exactly one JSON object on stdout (``StructureResult.to_json()``);
otherwise a readable summary. ``--plot FILE`` writes the edge-marginal heat map (Fig. 13).
A progress bar goes to stderr on a terminal (not with ``--quiet``).
"""

from __future__ import annotations

import argparse
import json

from graspaff.argtypes import Number, Whole


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="trial CSV or trial store (.sqlite or postgresql:// URL)")
    p.add_argument("--schema", help="schema TOML (default: the store's schema for a .sqlite "
                                    "--data, else the bundled grasp schema)")
    p.add_argument("--method", default="dp", choices=("dp", "dpmcmc", "k2", "en"),
                   help="structure learner (default %(default)s)")
    p.add_argument("--observational", action="store_true",
                   help="treat every variable as observed (ignore interventions, thesis 4.3.4)")
    from graspaff.compiler.settings import DEFAULT_SETTINGS, LAYERING_HELP, add_mcmc_arguments
    lay = p.add_mutually_exclusive_group()
    lay.add_argument("--layering", dest="layering", action="store_true",
                     default=DEFAULT_SETTINGS.layering, help=LAYERING_HELP)
    lay.add_argument("--no-layering", dest="layering", action="store_false",
                     help="learn without the schema's layers")
    p.add_argument("--ess", type=Number(0, lo_open=True), default=10.0,
                   help="BDeu equivalent sample size of the structure score (default %(default)s)")
    p.add_argument("--max-parents", type=Whole(1), default=None,
                   help="fan-in bound (default: as large as a 2^16-family budget allows)")
    p.add_argument("--seed", type=Whole(0), default=0, help="DP+MCMC seed (default %(default)s)")
    add_mcmc_arguments(p)
    p.add_argument("--thin", type=Whole(1), default=1, help="DP+MCMC steps per kept sample (default %(default)s)")
    p.add_argument("--global-fraction", type=Number(0, 1), default=0.1,
                   help="DP+MCMC share of global proposals (default %(default)s)")
    p.add_argument("--k2-order", metavar="NAMES",
                   help="K2 node order, comma-separated (default: the schema's)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="FILE", help="write the edge-marginal heat map (PNG; default: no plot)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar (it is shown on a terminal only)")


def summary(result, threshold: float = 0.5) -> str:
    """Readable summary: edges with P > threshold, the chosen DAG, the settings."""
    names = result.names
    lines = [f"method {result.method} on {result.settings.get('rows')} rows "
             f"({result.settings.get('treatment')})", "", f"edges with P > {threshold}:"]
    e = result.edges
    pairs = sorted(((e[j, i], j, i) for j in range(len(names)) for i in range(len(names))
                    if e[j, i] > threshold), reverse=True)
    width = max(len(x) for x in names)
    lines += [f"  {names[j]:>{width}} -> {names[i]:<{width}}  {p:.4f}" for p, j, i in pairs] or ["  (none)"]
    lines += ["", "chosen DAG (parents):"]
    for i, pa in enumerate(result.parents):
        lines.append(f"  {names[i]:>{width}} <- {', '.join(names[j] for j in pa) or '(none)'}")
    if result.spread is not None:
        st = result.settings
        verdict = ("converged" if st.get("converged") else
                   "NOT converged: the bound on samples per chain was hit" if st.get("bound_hit")
                   else "fixed sample size")
        lines += ["", f"DP+MCMC: {st.get('chains')} chains x {st.get('samples_per_chain')} samples, "
                      f"largest between-chain spread of an edge frequency "
                      f"{float(result.spread.max()):.4f} (target < {st.get('tol')}; {verdict})"]
    lines += ["", "settings:"]
    for k, v in result.settings.items():
        lines.append(f"  {k}: {v}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.learn.structure import learn_structure
    from graspaff.console import progress
    from graspaff.sources import resolve_schema

    if args.plot:
        from graspaff.atomic import check_writable_file
        check_writable_file(args.plot)  # before the learning, not after it
    schema = resolve_schema(args.schema, args.data)
    from graspaff.compiler.measure.resolve import binning
    data = load_dataset(args.data, schema, transform=binning(schema))
    opts = {}
    if args.method == "dpmcmc":
        from graspaff.compiler.settings import mcmc_options_from_args
        opts = dict(mcmc_options_from_args(args).mcmc_options(), thin=args.thin,
                    global_fraction=args.global_fraction)
    elif args.method == "k2" and args.k2_order:
        opts = dict(order=[x.strip() for x in args.k2_order.split(",") if x.strip()])
    with progress(f"learn {args.method}", quiet=args.quiet) as bar:
        result = learn_structure(data, args.method, layering=args.layering,
                                 observational=args.observational, ess=args.ess,
                                 max_parents=args.max_parents, seed=args.seed,
                                 progress=bar, **opts)
    if args.plot:
        from graspaff.compiler.report.heatmap import plot_edge_marginals
        title = f"{args.method.upper()} edge marginals ({result.settings['treatment']})"
        plot_edge_marginals(result.edges, result.names, args.plot, title=title)
    if args.json:
        print(json.dumps(result.to_json(), separators=(",", ":")))
    else:
        print(summary(result))
        if args.plot:
            print(f"\nheat map written to {args.plot}")
    return 0
