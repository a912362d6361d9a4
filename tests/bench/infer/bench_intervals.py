"""Coverage of the stored credible intervals as a distribution over data seeds (issues 19, 33).

For each data seed: simulate trials from a known truth, build the table exactly as
``graspaff build`` does (``rebuild``, default networks and settings, the structure bootstrap
included), and read each network's stored 90 % interval of P(goal state | a, o) back through
the runtime. Three kinds of entries, per network and seed:

* **catalog** — a catalog object × an action that has trials of its own;
* **novel** — a fully known (object point, action) with support > 0 and no trial at all:
  a feature combination the robot never tried (what it meets with a new object);
* **unknown** — an object point with at least one unknown feature (every action variable
  known) and support > 0. Its truth is the `independent` meaning's: the true P averaged over
  the unknown features, each weighted by how often the trials had each of its values.

Per network and kind it prints, over the seeds: the **mean** coverage of the true
probability, the **worst seed** and the **spread** (SD over seeds), the mean width, the
width **relative to the true parents' exact posterior** on the same entries (mean of the
per-seed ratios of mean widths), the **flagged** share and the share **neither covered nor
flagged** (mean and worst seed). ``-v`` adds the per-seed coverages; ``--json`` prints one
JSON object per (schema, network, kind) instead, with the keys ``schema``, ``network``,
``kind``, ``seeds``, ``entries``, ``mean_coverage``, ``worst_seed``, ``spread``,
``width``, ``width_relative``, ``flagged_share``, ``neither_covered_nor_flagged``,
``neither_worst_seed``, ``pooled_coverage`` (every seed's entries together) and
``per_seed`` (coverage per seed).

"true parents" is the well-specified case: the goal's true parents fitted on the same
trials, the intervals as the build computes them for such a network (exact Beta quantiles
where the answer is one CPT row; no structure average: the structure is right by
construction). Beside each learned DAG network, "<net> | found the true parents" pools the
seeds on which its learned goal parents are exactly the truth's — the seeds the issue's
width criterion (catalog width ≤ 1.25 × the true parents') is about.

"flagged" is the stored per-entry misfit flag (``Table.misfit``, INTERVAL's MISFIT bit:
the entry's own trials reject the stored point, :mod:`graspaff.compiler.infer.misfit`); for
"true parents" the build's check applied to that network. Only entries with trials of their
own can be flagged, so on novel and unknown entries "neither covered nor flagged" is the
miss rate.

Data: the grasp schema with its documented truth (``graspaff.simulate``), 758 trials per
seed, seeds ``--first`` .. ``--first + --seeds − 1`` (default 101–112: not the seeds the
method was developed on, 1–12; docs/method.md quotes a run with ``--first 9000``), and
``--generated N`` schemas of the conformance generator (``tests/conformance/generate.py``,
the first N with a catalog of ≥ 4 objects) with their random truths, ``--gen-seeds`` seeds
each from ``--gen-first`` (default 1: a judged run picks fresh ones; ``--gen-only 1 3 8``
keeps only those of them, e.g. gen3 alone for a fast loop), 600 trials; their
per-schema figures also pool the entries of every seed
(``pooled_coverage``). ``--fast-mcmc`` builds DP+MCMC (and BMA, its average) with the
conformance suite's short chains (2 × 300 samples, no convergence rounds): less time where
the chains need more rounds (seeds 8000–8011: grasp builds 4–24 s by default, 4–6 s with it;
DP+MCMC's coverage the same to the seed there, BMA's members and figures not), so a sweep
fits a shared machine; the other networks are unchanged by it.

Run: ``.venv/bin/python tests/bench/infer/bench_intervals.py [--seeds 12] [--first 101]
[--generated 3] [--gen-first 1] [--gen-only N ...] [--no-grasp] [--fast-mcmc] [-v | --json]``
(docs/method.md's run: ``--first 9000 --generated 8 --gen-only 1 3 8 --gen-first 9000``; a
judged run picks seeds nobody has used).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # tests/, for conformance
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))

KINDS = ("catalog", "novel", "unknown")
TRUE = "true parents"


def _extended_truth(schema, trials, p_true):
    """The true P(goal state | o, a) over every extended object point (unknown = the code
    ``card``) × known action, as an array ``[*ext object cards, n actions]``: a known point's
    truth, an unknown feature averaged by the trials' frequencies of its values."""
    ov = schema.object_vars
    cards = [schema.cards[i] for i in ov]
    acts = list(itertools.product(*[range(schema.cards[i]) for i in schema.action_vars]))
    dense = np.empty(tuple(cards) + (len(acts),))
    for o in itertools.product(*[range(c) for c in cards]):
        for j, a in enumerate(acts):
            dense[o + (j,)] = p_true(o, a)
    codes = np.array([[t.codes[i] for i in ov] for t in trials])
    for ax, c in enumerate(cards):
        freq = np.bincount(codes[:, ax], minlength=c).astype(float)
        freq /= freq.sum()
        avg = np.tensordot(dense, freq, axes=([ax], [0]))
        dense = np.concatenate([dense, np.expand_dims(avg, ax)], axis=ax)
    return dense, acts


def _entries(schema, trials, dense, acts, support):
    """``{kind: [(object ext codes, action codes, truth)]}``; ``support(o, a)`` > 0 filters
    novel and unknown entries (catalog entries have trials, so support)."""
    ov, av = schema.object_vars, schema.action_vars
    catalog_feats = {o.features for o in schema.catalog}
    tried, own = set(), set()
    for t in trials:
        key = (tuple(t.codes[i] for i in ov), tuple(t.codes[i] for i in av))
        tried.add(key)
        if t.object and key[0] in catalog_feats:
            own.add(key)
    cards = [schema.cards[i] for i in ov]
    out = {k: [] for k in KINDS}
    for o in itertools.product(*[range(c + 1) for c in cards]):
        unknown = any(x == c for x, c in zip(o, cards))
        for j, a in enumerate(acts):
            p = float(dense[o + (j,)])
            if not unknown and (o, a) in own:
                out["catalog"].append((o, a, p))
            elif (o, a) in tried:
                continue
            elif support(o, a) > 0:
                out["unknown" if unknown else "novel"].append((o, a, p))
    return out


def measure(schema, trials, p_true, *, bootstrap, seed, true_parents=None, extra_nets=None,
            settings=None):
    """``({network: {kind: {(o, a): (covered, width, flagged)}}}, seconds, parents_found)``
    for every network of a default build of ``trials`` (``settings``: another
    BuildSettings), ``extra_nets`` (name → (interval compact, support compact, flagged
    points)) on the same entries; with ``true_parents`` (the goal's, schema indices) also
    "<net> | found the true parents" for each learned DAG whose goal parents are they."""
    from graspaff.compiler.tabulate import DEFAULT_BUILD, rebuild
    from graspaff.trials import write_trials_csv
    settings = settings or DEFAULT_BUILD
    if bootstrap is not None:
        settings = settings.replace(interval_bootstrap=bootstrap)
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "t.csv"
        write_trials_csv(csv, trials, schema)
        t0 = time.perf_counter()
        result, _ = rebuild(Path(tmp) / "t.msgpack", settings, data=csv, schema=schema, write=False)
        seconds = time.perf_counter() - t0
    table = result.table
    dense, acts = _extended_truth(schema, trials, p_true)
    out = {}

    def rows_of(entries, interval, flagged):
        rows = {}
        for o, a, p in entries:
            lo, hi = interval(o, a)
            rows[(o, a)] = (lo - 1e-9 <= p <= hi + 1e-9, hi - lo, flagged(o, a))
        return rows
    cards = [schema.cards[i] for i in schema.object_vars]
    index: dict = {}

    def at(o, a):                       # (object, action) extended indices, None = unknown
        key = (o, a)
        if key not in index:
            index[key] = (table.object_index([None if x == c else x for x, c in zip(o, cards)]),
                          table.action_index(list(a)))
        return index[key]
    for k, name in enumerate(table.networks):
        def sup(o, a, k=k):
            return table.support_raw(*at(o, a), k)

        def iv(o, a, k=k):
            return tuple(x / table.scale for x in table.interval_raw(*at(o, a), k))

        def flag(o, a, k=k):
            return bool(table.misfit_raw(*at(o, a), k))
        ent = _entries(schema, trials, dense, acts, sup)
        out[name] = {kind: rows_of(ent[kind], iv, flag) for kind in KINDS}
    for name, (lo_hi, support, flagged) in (extra_nets or {}).items():
        ent = _entries(schema, trials, dense, acts, lambda o, a: support.at(tuple(o) + tuple(a)))
        out[name] = {kind: rows_of(ent[kind], lambda o, a: tuple(lo_hi.at(tuple(o) + tuple(a))),
                                   lambda o, a: tuple(o) + tuple(a) in flagged)
                     for kind in KINDS}
    if true_parents is not None:
        g = schema.goal_index
        for net in result.payload["networks"]:
            st = net.get("structure", {})
            if st.get("kind") == "dag" and sorted(st["parents"][g]) == sorted(true_parents):
                out[f"{net['name']} | found the true parents"] = out[net["name"]]
    return out, seconds


def _true_parents_net(schema, trials, parents_of_goal, extra_parents=None):
    from graspaff.compiler.tabulate.arrays import _hull
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.infer.inference import stability_compact, support_compact
    from graspaff.compiler.infer.misfit import misfit_points
    from graspaff.compiler.infer.uncertainty import interval_compact
    from graspaff.compiler.learn.params import fit_network
    data = Dataset.from_trials(trials, schema)
    parents = [()] * schema.n
    for e, pa in (extra_parents or {}).items():
        parents[e] = tuple(pa)
    parents[schema.goal_index] = tuple(parents_of_goal)
    net = fit_network(data, parents, name=TRUE, method="hand")
    iv = interval_compact(net)
    stab = stability_compact(net)
    flagged = set(misfit_points(data, stab).points)
    return _hull(iv.compact, stab, schema.goal_state), support_compact(net, data), flagged


def figures(per_seed: dict, name: str, kind: str, seeds) -> dict | None:
    """The issue's figures of one network and kind over ``seeds`` (``per_seed[name][seed]
    [kind]`` = {entry: (covered, width, flagged)}); ``None`` without entries."""
    covs, widths, rel, flags, bad, n, used, pooled = [], [], [], [], [], [], [], []
    for s in seeds:
        rows = per_seed.get(name, {}).get(s, {}).get(kind)
        if not rows:
            continue
        v = np.array(list(rows.values()), dtype=float)
        c, w, f = v[:, 0].astype(bool), v[:, 1], v[:, 2].astype(bool)
        covs.append(c.mean())
        widths.append(w.mean())
        flags.append(f.mean())
        bad.append((~c & ~f).mean())
        n.append(len(rows))
        used.append(s)
        pooled.extend(c.tolist())
        ref = per_seed.get(TRUE, {}).get(s, {}).get(kind, {})
        same = [ref[e][1] for e in rows if e in ref]
        if same and len(same) == len(rows) and np.mean(same) > 0:
            rel.append(w.mean() / np.mean(same))
    if not covs:
        return None
    return {"seeds": len(covs), "entries": [min(n), max(n)],
            "mean_coverage": float(np.mean(covs)), "worst_seed": float(min(covs)),
            "spread": float(np.std(covs, ddof=1)) if len(covs) > 1 else 0.0,
            "width": float(np.mean(widths)),
            "width_relative": float(np.mean(rel)) if rel else None,
            "flagged_share": float(np.mean(flags)),
            "neither_covered_nor_flagged": float(np.mean(bad)),
            "neither_worst_seed": float(max(bad)),
            "pooled_coverage": float(np.mean(pooled)),
            "per_seed": {str(s): round(float(c), 4) for s, c in zip(used, covs)}}


def summarise(title: str, schema_name: str, per_seed: dict, seeds, *, verbose: bool,
              as_json: bool) -> list[dict]:
    """Print the figures of every network × kind (a table, or JSON lines); return them."""
    out = []
    for name in per_seed:
        for kind in KINDS:
            fig = figures(per_seed, name, kind, seeds)
            if fig:
                out.append({"schema": schema_name, "network": name, "kind": kind, **fig})
    if as_json:
        for row in out:
            print(json.dumps(row, sort_keys=False))
        return out
    print(f"\n## {title}\n")
    print("network | kind | seeds | entries | coverage: mean | worst seed | SD | pooled | width "
          "| ÷ true parents | flagged | neither covered nor flagged: mean | worst seed")
    print("---|---|---|---|---|---|---|---|---|---|---|---|---")
    for r in out:
        rel = "–" if r["width_relative"] is None else f"{r['width_relative']:.2f}"
        print(f"{r['network']} | {r['kind']} | {r['seeds']} | {r['entries'][0]}–{r['entries'][1]} | "
              f"{r['mean_coverage']:.1%} | {r['worst_seed']:.1%} | {r['spread']:.1%} | "
              f"{r['pooled_coverage']:.1%} | {r['width']:.3f} | {rel} | {r['flagged_share']:.1%} | "
              f"{r['neither_covered_nor_flagged']:.1%} | {r['neither_worst_seed']:.1%}")
    if verbose:
        print("\nper seed (coverage catalog / novel / unknown):")
        for name in per_seed:
            cells = []
            for s in seeds:
                r = per_seed[name].get(s)
                if r and r["catalog"]:
                    cells.append(f"{s}: " + "/".join(
                        f"{np.mean([x[0] for x in r[k].values()]):.0%}" if r[k] else "–"
                        for k in KINDS))
            print(f"  {name}: " + ", ".join(cells))
    return out


def fast_mcmc_settings():
    """The default build with DP+MCMC's short chains (the conformance suite's FAST_MCMC)."""
    from conformance.checks import FAST_MCMC
    from graspaff.compiler.tabulate import DEFAULT_BUILD
    learning = DEFAULT_BUILD.learning.replace(
        mcmc_chains=FAST_MCMC["chains"], mcmc_samples=FAST_MCMC["samples"],
        mcmc_max_samples=FAST_MCMC["samples"], mcmc_tol=FAST_MCMC["tol"],
        mcmc_burn_in=FAST_MCMC["burn_in"])
    return DEFAULT_BUILD.replace(learning=learning, mcmc_max_given=True)


def main() -> int:
    from graspaff.schema import default_schema
    from graspaff.simulate import grasp_ground_truth, simulate_trials
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--first", type=int, default=101, help="the first data seed (default 101)")
    ap.add_argument("--trials", type=int, default=758)
    ap.add_argument("--bootstrap", type=int, default=None,
                    help="--interval-bootstrap of the builds (default: the build's default)")
    ap.add_argument("--generated", type=int, default=3, help="generated schemas (0: none)")
    ap.add_argument("--gen-seeds", type=int, default=12)
    ap.add_argument("--gen-first", type=int, default=1,
                    help="the first data seed of each generated schema (default 1)")
    ap.add_argument("--no-grasp", action="store_true", help="only the generated schemas")
    ap.add_argument("--gen-only", type=int, nargs="+", default=None, metavar="N",
                    help="of the --generated schemas, only genN (e.g. --gen-only 3)")
    ap.add_argument("--fast-mcmc", action="store_true",
                    help="DP+MCMC with the conformance suite's short chains (2 x 300 samples) "
                         "instead of the build's convergence rule")
    ap.add_argument("--json", action="store_true",
                    help="one JSON object per schema x network x entry kind, no table")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    settings = fast_mcmc_settings() if args.fast_mcmc else None
    seeds = list(range(args.first, args.first + args.seeds))

    schema = default_schema()
    truth = grasp_ground_truth(schema)
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    tpa = [schema.index(p) for p in truth.parents]

    def p_grasp(o, a):
        codes = tuple(o) + tuple(a)
        return truth.cpt[tuple(codes[q.index(v)] for v in tpa)][schema.goal_state]

    if not args.json:
        print("# Interval coverage, 90 % intervals")
    if not args.no_grasp:
        per: dict = {}
        secs = []
        for s in seeds:
            trials = simulate_trials(schema, seed=s, n_trials=args.trials)
            extra = {TRUE: _true_parents_net(schema, trials, tpa)}
            got, sec = measure(schema, trials, p_grasp, bootstrap=args.bootstrap, seed=s,
                               extra_nets=extra, true_parents=tpa, settings=settings)
            secs.append(sec)
            for name, rows in got.items():
                per.setdefault(name, {})[s] = rows
            print(f"grasp seed {s}: built in {sec:.1f} s", file=sys.stderr, flush=True)
        if not args.json:
            print(f"\ngrasp schema, {len(seeds)} seeds {seeds[0]}–{seeds[-1]}, {args.trials} "
                  f"trials; build {min(secs):.1f}–{max(secs):.1f} s per seed"
                  + (" (DP+MCMC: short chains)" if args.fast_mcmc else ""))
        summarise("grasp schema (simulate's documented truth)", "grasp", per, seeds,
                  verbose=args.verbose, as_json=args.json)

    if args.generated:
        from conformance.generate import (random_schema, random_trials, random_truth,
                                          true_goal_probability)
        found = 0
        gseed = 0
        while found < args.generated and gseed < 200:
            gseed += 1
            gs = random_schema(gseed, objects=(2, 4), actions=(1, 2), max_object_points=120,
                               max_actions=12)
            if not gs.catalog or len(gs.catalog) < 4:
                continue
            found += 1
            if args.gen_only and gseed not in args.gen_only:
                continue
            per_g: dict = {}
            gseeds = range(args.gen_first, args.gen_first + args.gen_seeds)
            for s in gseeds:
                tr = random_truth(gs, s)
                trials = random_trials(gs, s, 600, truth=tr, off_catalog=0.2)
                goal_pa = tr.parents[gs.goal_index]
                extra_pa = {e: pa for e, pa in tr.parents.items() if e != gs.goal_index}
                extra = {TRUE: _true_parents_net(gs, trials, goal_pa, extra_pa)}
                got, sec = measure(gs, trials, lambda o, a: true_goal_probability(gs, tr, o, a),
                                   bootstrap=args.bootstrap, seed=s, extra_nets=extra,
                                   true_parents=goal_pa, settings=settings)
                for name, rows in got.items():
                    per_g.setdefault(name, {})[s] = rows
                print(f"generated schema {gseed} seed {s}: built in {sec:.1f} s",
                      file=sys.stderr, flush=True)
            summarise(f"generated schema gen{gseed} ({len(gs.object_vars)} features, "
                      f"{gs.n_actions()} actions, {len(gs.effect_vars)} effects, "
                      f"{len(gs.catalog)} catalog objects), {args.gen_seeds} seeds, 600 trials",
                      f"gen{gseed}", per_g, gseeds, verbose=args.verbose, as_json=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
