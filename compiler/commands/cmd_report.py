"""``graspaff report``: the thesis's evaluation as ``report.md`` + figures + BIF/XMLBIF exports.

Heavy imports (numpy, pgmpy, matplotlib) happen inside :func:`run` only.
"""

from __future__ import annotations

import argparse

from graspaff.argtypes import Number, Whole

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Options of the ``report`` subcommand."""
    parser.add_argument("--data", metavar="FILE", default=None,
                        help="trial CSV or trial store (.sqlite or postgresql:// URL); default: the bundled simulated trials")
    parser.add_argument("--out", metavar="DIR", required=True, help="folder for report.md, figures, networks")
    parser.add_argument("--schema", metavar="FILE", default=None,
                        help="schema TOML (default: the store's schema for a .sqlite --data, "
                             "else the bundled grasp schema)")
    from graspaff.compiler.settings import DEFAULT_SETTINGS, LAYERING_HELP, add_mcmc_arguments
    from graspaff.compiler.commands.cmd_build import add_network_arguments
    add_network_arguments(parser, "accepted as graspaff build accepts it (so its advice can be "
                                  "pasted; default: the first of --networks); the report "
                                  "evaluates every network of --networks")
    parser.add_argument("--seed", type=Whole(0), default=0, help="seed of the DP+MCMC sampler (default 0)")
    parser.add_argument("--ess", type=Number(0, lo_open=True), default=None,
                        help="BDeu equivalent sample size for the parameters (default: 10%% of the training trials)")
    parser.add_argument("--structure-ess", type=Number(0, lo_open=True), default=None,
                        help=f"BDeu score ESS for structure learning (default "
                             f"{DEFAULT_SETTINGS.structure_ess:g}, as graspaff build)")
    add_mcmc_arguments(parser)
    parser.add_argument("--bma-mass", type=Number(0, 1, lo_open=True), default=0.99,
                        help="BMA keeps the most frequent sampled DAGs up to this share of the samples (default 0.99)")
    lay = parser.add_mutually_exclusive_group()
    lay.add_argument("--layering", dest="layering", action="store_true",
                     default=DEFAULT_SETTINGS.layering, help=LAYERING_HELP)
    lay.add_argument("--no-layering", dest="layering", action="store_false",
                     help="learn DP, DP+MCMC and K2 without the schema's layers")
    parser.add_argument("--ess-grid", metavar="LIST", default=None,
                        help="structure ESS values of the sensitivity section, comma-separated "
                             "(default 1,2,5,8,10,20,50,75.8; 'none' leaves it out)")
    parser.add_argument("--replicates", type=Whole(0), default=None,
                        help="robustness: replicate data sets of the design beside the given "
                             "trials (default 10; 0: the given trials only)")
    parser.add_argument("--no-robustness", action="store_true",
                        help="leave out the robustness section (seeds x ESS x protocol)")
    parser.add_argument("--pea-prior", choices=("design", "uniform"), default=None,
                        help="PEA's action prior P(a) (default: the one graspaff build ships for "
                             "the schema; the report names it when it differs)")
    parser.add_argument("--simulated", action="store_true",
                        help="the trials come from 'graspaff simulate' (implied for the bundled "
                             "trials): the report scores the simulator's true distribution too")
    parser.add_argument("--relearn", action="store_true",
                        help="re-learn every structure in each cross-validation fold "
                             "(default: as the thesis, structure from all data, parameters per fold)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    parser.add_argument("--plan", action="store_true",
                        help="print the plan (every stage's estimated time and memory) and exit")
    parser.add_argument("--max-memory", type=Number(0, lo_open=True), default=1024, metavar="MIB",
                        help="refuse, before learning, a report whose plan needs more (default 1024)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bar (it is shown on a terminal only)")


def _grid(text):
    if text is None:
        return None
    if text.strip().lower() == "none":
        return ()
    from graspaff.errors import GraspaffError
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise GraspaffError(f"--ess-grid: not a comma-separated list of numbers: {text!r}; "
                            f"allowed e.g. 1,2,5,10 or 'none'") from None
    if not vals or any(not v > 0 for v in vals):
        raise GraspaffError(f"--ess-grid: every ESS must be > 0 (got {text!r})")
    return vals


def run(args: argparse.Namespace) -> int:
    """Build the report; print where it went."""
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.report.assemble import build_report
    from graspaff.compiler.report.findings import is_thesis_schema, verdict_text
    from graspaff.compiler.settings import DEFAULT_SETTINGS, mcmc_options_from_args
    from pathlib import Path
    from importlib import resources

    from graspaff.compiler.commands.cmd_build import parse_networks
    from graspaff.sources import resolve_schema
    networks = parse_networks(args)
    if args.default not in networks:
        from graspaff.errors import GraspaffError
        raise GraspaffError(f"default network {args.default!r} is not among the networks to "
                            f"evaluate ({', '.join(networks)}); give --default one of them, or "
                            f"leave it out")
    schema = resolve_schema(args.schema, args.data)
    bundled = Path(str(resources.files("graspaff") / "data" / "trials.csv"))
    from graspaff.sources import is_store
    from graspaff.store.url import shown
    data_path = (args.data if is_store(args.data) else Path(args.data)) if args.data else bundled
    grid = _grid(args.ess_grid)
    from graspaff.compiler.measure.resolve import binning
    data = load_dataset(data_path, schema, transform=binning(schema))
    simulated = args.simulated or (is_thesis_schema(schema) and not isinstance(data_path, str)
                                   and data_path.is_file()
                                   and data_path.read_bytes() == bundled.read_bytes())
    truth = None
    if simulated and is_thesis_schema(schema):
        from graspaff.simulate import grasp_ground_truth
        truth = grasp_ground_truth(schema)
    settings = mcmc_options_from_args(args, DEFAULT_SETTINGS.replace(
        structure_ess=args.structure_ess, param_ess=args.ess)).replace(layering=args.layering)
    from graspaff.compiler.plan.report_plan import plan_report
    from graspaff.compiler.report.robustness import DEFAULT_PLAN
    rows_per_node = [int(x) for x in (~data.intervened).sum(axis=0)]
    bound_note, build_bound = "", None
    if "dpmcmc" in networks or "bma" in networks:
        # DP+MCMC's bound as `graspaff build --networks` (its default limits) chooses it for
        # these trials, so that the report evaluates the networks build would ship
        from graspaff.compiler.plan import plan_build
        bp = plan_build(schema, networks, data.n_rows, rows_per_node=rows_per_node,
                        layering=settings.layering, mcmc=settings.mcmc_options())
        # what a default build (no DP+MCMC options) records for these trials: the head's
        # "differs from the default build" compares with it, not with the unplanned default
        ref = plan_build(schema, networks, data.n_rows, rows_per_node=rows_per_node,
                         layering=DEFAULT_SETTINGS.layering, mcmc=DEFAULT_SETTINGS.mcmc_options())
        build_bound = None if ref.mcmc_max_samples is None else int(ref.mcmc_max_samples)
        if (args.max_samples is None and bp.mcmc_max_samples is not None
                and bp.mcmc_max_samples != settings.mcmc_max_samples):
            settings = settings.replace(mcmc_max_samples=int(bp.mcmc_max_samples))
            bound_note = (f"DP+MCMC doubles up to {bp.mcmc_max_samples:,} samples per chain, "
                          f"the bound build chooses for these trials (--max-samples to choose)")
    from graspaff.compiler.report.sensitivity import ESS_GRID
    from dataclasses import replace
    robustness = (False if args.no_robustness else
                  DEFAULT_PLAN if args.replicates is None
                  else replace(DEFAULT_PLAN, replicates=args.replicates))
    n_folds = len({o for o in data.objects if o})
    rob_points = len(robustness.points()) if robustness else 0
    # DP and K2 per (replicate, structure ESS, all data or held-out object)
    rob_learns = ((robustness.replicates + 1) * len(robustness.structure_ess) * (1 + n_folds)
                  if robustness else 0)
    plan = plan_report(schema, data.n_rows, n_folds, networks=networks,
                       grid=len(ESS_GRID) if grid is None else len(grid),
                       robustness_points=rob_points, robustness_learns=rob_learns,
                       figures=not args.no_figures, relearn=args.relearn,
                       layering=settings.layering, mcmc=settings.mcmc_options(),
                       rows_per_node=rows_per_node, max_bytes=int(args.max_memory * 2**20))
    if bound_note:
        plan.notes.append(bound_note)
    refusal = plan.refusal("report")
    if args.plan:
        for line in plan.lines():
            print(line)
        print(refusal if refusal else "the plan fits the limits")
        return 0
    if refusal:
        from graspaff.errors import GraspaffError
        raise GraspaffError(refusal)
    from graspaff.console import progress as progress_bar
    with progress_bar("report", quiet=args.quiet) as progress:
        for line in plan.lines():         # the plan at the start of progress, as build's
            progress(line.strip(), 1, 1)
        ctx = build_report(data, args.out, data_label=shown(data_path), seed=args.seed,
                           settings=settings, bma_mass=args.bma_mass,
                           figures=not args.no_figures, relearn=args.relearn, truth=truth,
                           simulated=simulated, sensitivity_grid=grid, progress=progress,
                           pea_prior=args.pea_prior, robustness=robustness,
                           networks=networks, observational=plan.observational,
                           why_missing=plan.why_missing, build_mcmc_max_samples=build_bound)
    tail = ""
    if ctx.facts["holds"]:
        from graspaff.compiler.report.render.markdown_robust import robustness_summary
        tail = "; thesis findings: " + verdict_text(ctx.facts["holds"],
                                                    ctx.facts.get("fixed_in_advance"),
                                                    robustness_summary(ctx))
    print(f"wrote {Path(args.out) / 'report.md'} and report.html ({len(ctx.figures)} figures, {len(ctx.exports)} "
          f"network files) in {ctx.elapsed:.1f} s{tail}")
    return 0
