"""``graspaff report``: the thesis's evaluation as ``report.md`` + figures + BIF/XMLBIF exports.

Heavy imports (numpy, pgmpy, matplotlib) happen inside :func:`run` only.
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Options of the ``report`` subcommand."""
    parser.add_argument("--data", metavar="FILE", default=None,
                        help="trial CSV or trial store (.sqlite); default: the bundled simulated trials")
    parser.add_argument("--out", metavar="DIR", required=True, help="folder for report.md, figures, networks")
    parser.add_argument("--schema", metavar="FILE", default=None,
                        help="schema TOML (default: the store's schema for a .sqlite --data, "
                             "else the bundled grasp schema)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the DP+MCMC sampler (default 0)")
    parser.add_argument("--ess", type=_positive, default=None,
                        help="BDeu equivalent sample size for the parameters (default: 10%% of the training trials)")
    parser.add_argument("--samples", type=_count, default=5000,
                        help="DP+MCMC samples kept (default 5000, as in the thesis)")
    parser.add_argument("--burn-in", type=_count0, default=500, help="DP+MCMC burn-in steps (default 500)")
    parser.add_argument("--bma-mass", type=_unit, default=0.99,
                        help="BMA keeps the most frequent sampled DAGs up to this share of the samples (default 0.99)")
    parser.add_argument("--layering", action="store_true",
                        help="add the schema's layering constraint to DP, DP+MCMC and K2 (thesis 4.3.1)")
    parser.add_argument("--relearn", action="store_true",
                        help="re-learn every structure in each cross-validation fold "
                             "(default: as the thesis, structure from all data, parameters per fold)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bar (it is shown on a terminal only)")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return int(text)


def _count0(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return int(text)


def _unit(text: str) -> float:
    v = _positive(text)
    if v > 1:
        raise argparse.ArgumentTypeError(f"must lie in (0, 1], got {text}")
    return v


def run(args: argparse.Namespace) -> int:
    """Build the report; print where it went."""
    from graspaff.compiler.dataset import load_dataset
    from graspaff.compiler.report import build_report
    from pathlib import Path
    from importlib import resources

    from graspaff.sources import resolve_schema
    schema = resolve_schema(args.schema, args.data)
    data_path = Path(args.data) if args.data else Path(str(resources.files("graspaff") / "data" / "trials.csv"))
    data = load_dataset(data_path, schema)
    from graspaff.console import progress as progress_bar
    with progress_bar("report", quiet=args.quiet) as progress:
        ctx = build_report(data, args.out, data_label=str(data_path), seed=args.seed, ess=args.ess,
                           samples=args.samples, burn_in=args.burn_in, bma_mass=args.bma_mass,
                           figures=not args.no_figures, relearn=args.relearn, layering=args.layering,
                           progress=progress)
    held = sum(1 for h in ctx.facts["holds"] if h["holds"])
    print(f"wrote {Path(args.out) / 'report.md'} ({len(ctx.figures)} figures, {len(ctx.exports)} "
          f"network files) in {ctx.elapsed:.1f} s; {held}/{len(ctx.facts['holds'])} thesis findings hold")
    return 0
