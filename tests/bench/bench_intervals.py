"""Coverage of the stored credible intervals as a distribution over data seeds (issue 19).

For each data seed: simulate trials from a known truth, build the table exactly as
``graspaff build`` does (``rebuild``, default networks and settings, the structure bootstrap
included), and read each network's stored 90 % interval of P(goal state | a, o) back through
the runtime. Two sets of entries, per network and seed:

* **catalog** — a catalog object × an action that has trials of its own;
* **supported** — every fully known (object point, action) with support > 0.

Per network it prints, over the seeds, the **minimum** and the **spread** (min–max) of the
coverage of the true probability, the mean width and the share of flagged entries — never
an average alone — plus the per-seed rows with ``-v``. "true parents" is the well-specified
case: the goal's true parents fitted on the same trials, intervals as the build computes them
(no structure bootstrap: the structure is right by construction).

Data: the grasp schema with its documented truth (``graspaff.simulate``), seeds from
``--first`` on (default 101: not the seeds the defaults were chosen on), and ``--generated``
schemas of the conformance generator (``tests/conformance/generate.py``) with their random
truths.

"flagged" is the stored per-entry misfit flag (``Table.misfit``, INTERVAL's MISFIT bit:
the entry's own trials reject the stored point, :mod:`graspaff.compiler.infer.misfit`); for
"true parents" the build's check applied to that network. Beside each learned DAG network,
"<net> | found the true parents" pools the seeds on which its learned goal parents are
exactly the truth's (the issue's "a learned structure has the true parents"): coverage there
should be near the nominal 90 %, and the flag rare.

Run: ``.venv/bin/python tests/bench/bench_intervals.py [--seeds 12] [--generated 3] [-v]``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # tests/, for conformance
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))


def _full_points(schema):
    obj = list(itertools.product(*[range(schema.cards[i]) for i in schema.object_vars]))
    act = list(itertools.product(*[range(schema.cards[i]) for i in schema.action_vars]))
    return obj, act


def measure(schema, trials, p_true, *, bootstrap, seed, extra_nets=None, true_parents=None):
    """``({network: {"catalog": rows, "supported": rows}}, seconds)``, a row =
    (covered, width, flagged); with ``true_parents`` (goal parents, schema indices) also a
    network "<net> | found the true parents" for each learned DAG whose goal parents are they."""
    from graspaff.compiler.tabulate import DEFAULT_BUILD, rebuild
    from graspaff.trials import write_trials_csv
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "t.csv"
        write_trials_csv(csv, trials, schema)
        t0 = time.perf_counter()
        result, _ = rebuild(Path(tmp) / "t.msgpack", DEFAULT_BUILD.replace(interval_bootstrap=bootstrap),
                            data=csv, schema=schema, write=False)
        seconds = time.perf_counter() - t0
    table = result.table
    ov, av = schema.object_vars, schema.action_vars
    own: dict[tuple, int] = {}
    catalog_feats = {o.features for o in schema.catalog}
    for t in trials:
        f = tuple(t.codes[i] for i in ov)
        if t.object and f in catalog_feats:
            key = (f, tuple(t.codes[i] for i in av))
            own[key] = own.get(key, 0) + 1
    objs, acts = _full_points(schema)
    out = {}
    for k, name in enumerate(table.networks):
        rows = {"catalog": [], "supported": []}
        for o in objs:
            oi = table.object_index(list(o))
            for a in acts:
                ai = table.action_index(list(a))
                if table.support_raw(oi, ai, k) == 0:
                    continue
                lo, hi = (x / table.scale for x in table.interval_raw(oi, ai, k))
                p = p_true(o, a)
                row = (lo - 1e-9 <= p <= hi + 1e-9, hi - lo, bool(table.misfit_raw(oi, ai, k)))
                rows["supported"].append(row)
                if (o, a) in own:
                    rows["catalog"].append(row)
        out[name] = rows
    if true_parents is not None:
        g = schema.goal_index
        for net in result.payload["networks"]:
            st = net.get("structure", {})
            if st.get("kind") == "dag" and sorted(st["parents"][g]) == sorted(true_parents):
                out[f"{net['name']} | found the true parents"] = out[net["name"]]
    for name, (lo_hi, support, flagged) in (extra_nets or {}).items():
        rows = {"catalog": [], "supported": []}
        for o in objs:
            for a in acts:
                codes = tuple(o) + tuple(a)
                if support.at(codes) == 0:
                    continue
                lo, hi = lo_hi.at(codes)
                row = (lo - 1e-9 <= p_true(o, a) <= hi + 1e-9, hi - lo, codes in flagged)
                rows["supported"].append(row)
                if (o, a) in own:
                    rows["catalog"].append(row)
        out[name] = rows
    return out, seconds


def _true_parents_net(schema, trials, parents_of_goal, extra_parents=None):
    from graspaff.compiler.dataset import Dataset
    from graspaff.compiler.infer.inference import support_compact
    from graspaff.compiler.infer.uncertainty import interval_compact
    from graspaff.compiler.learn.params import fit_network
    data = Dataset.from_trials(trials, schema)
    parents = [()] * schema.n
    for e, pa in (extra_parents or {}).items():
        parents[e] = tuple(pa)
    parents[schema.goal_index] = tuple(parents_of_goal)
    net = fit_network(data, parents, name="true parents", method="hand")
    iv = interval_compact(net)
    from graspaff.compiler.tabulate.arrays import _hull
    from graspaff.compiler.infer.inference import stability_compact
    from graspaff.compiler.infer.misfit import misfit_points
    stab = stability_compact(net)
    flagged = set(misfit_points(data, stab).points)
    return _hull(iv.compact, stab, schema.goal_state), support_compact(net, data), flagged


def summarise(title: str, per_seed: dict, seeds, verbose: bool) -> None:
    print(f"\n## {title}\n")
    print("network | seeds | entries | coverage min | coverage spread | width (min–max of seed "
          "means) | flagged spread | neither covered nor flagged, max")
    print("---|---|---|---|---|---|---|---")
    for name in per_seed:
        for kind in ("catalog", "supported"):
            covs, widths, flags, bad, n = [], [], [], [], []
            for s in seeds:
                rows = per_seed[name].get(s, {}).get(kind, [])
                if not rows:
                    continue
                c = np.array([r[0] for r in rows])
                f = np.array([r[2] for r in rows])
                covs.append(c.mean())
                widths.append(np.mean([r[1] for r in rows]))
                flags.append(f.mean())
                bad.append((~c & ~f).mean())
                n.append(len(rows))
            if not covs:
                continue
            print(f"{name} ({kind}) | {len(covs)} | {min(n)}–{max(n)} | {min(covs):.1%} | "
                  f"{min(covs):.1%}–{max(covs):.1%} | {min(widths):.3f}–{max(widths):.3f} | "
                  f"{min(flags):.1%}–{max(flags):.1%} | {max(bad):.1%}")
    if verbose:
        print("\nper seed (coverage catalog / supported):")
        for name in per_seed:
            cells = []
            for s in seeds:
                r = per_seed[name].get(s)
                if r and r["catalog"]:
                    cells.append(f"{s}: {np.mean([x[0] for x in r['catalog']]):.0%}/"
                                 f"{np.mean([x[0] for x in r['supported']]):.0%}")
            print(f"  {name}: " + ", ".join(cells))


def main() -> int:
    from graspaff.schema import default_schema
    from graspaff.simulate import grasp_ground_truth, simulate_trials
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--first", type=int, default=101)
    ap.add_argument("--trials", type=int, default=758)
    ap.add_argument("--bootstrap", type=int, default=None,
                    help="--interval-bootstrap of the builds (default: the build's default)")
    ap.add_argument("--generated", type=int, default=3, help="generated schemas (0: none)")
    ap.add_argument("--gen-seeds", type=int, default=12)
    ap.add_argument("--fast-mcmc", action="store_true",
                    help="DP+MCMC with the conformance suite's short chains (2 x 300 samples) "
                         "instead of the build's convergence rule (minutes per seed here)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    if args.fast_mcmc:
        import graspaff.compiler.learn.structure as S
        from conformance.checks import FAST_MCMC
        S._MCMC_OPTIONS.update(FAST_MCMC)
    seeds = list(range(args.first, args.first + args.seeds))

    schema = default_schema()
    truth = grasp_ground_truth(schema)
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    tpa = [schema.index(p) for p in truth.parents]

    def p_grasp(o, a):
        codes = tuple(o) + tuple(a)
        return truth.cpt[tuple(codes[q.index(v)] for v in tpa)][schema.goal_state]

    per: dict = {}
    secs = []
    for s in seeds:
        trials = simulate_trials(schema, seed=s, n_trials=args.trials)
        extra = {"true parents": _true_parents_net(schema, trials, tpa)}
        got, sec = measure(schema, trials, p_grasp, bootstrap=args.bootstrap, seed=s,
                           extra_nets=extra, true_parents=tpa)
        secs.append(sec)
        for name, rows in got.items():
            per.setdefault(name, {})[s] = rows
        print(f"grasp seed {s}: built in {sec:.1f} s", file=sys.stderr, flush=True)
    print(f"# Interval coverage, {args.level if hasattr(args, 'level') else 0.9:.0%} intervals")
    print(f"\ngrasp schema, {len(seeds)} seeds {seeds[0]}–{seeds[-1]}, {args.trials} trials; "
          f"build {min(secs):.1f}–{max(secs):.1f} s per seed")
    summarise("grasp schema (simulate's documented truth)", per, seeds, args.verbose)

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
            per_g: dict = {}
            for s in range(1, args.gen_seeds + 1):
                tr = random_truth(gs, s)
                trials = random_trials(gs, s, 600, truth=tr, off_catalog=0.2)
                goal_pa = tr.parents[gs.goal_index]
                extra_pa = {e: pa for e, pa in tr.parents.items() if e != gs.goal_index}
                extra = {"true parents": _true_parents_net(gs, trials, goal_pa, extra_pa)}
                got, sec = measure(gs, trials, lambda o, a: true_goal_probability(gs, tr, o, a),
                                   bootstrap=args.bootstrap, seed=s, extra_nets=extra,
                                   true_parents=goal_pa)
                for name, rows in got.items():
                    per_g.setdefault(name, {})[s] = rows
                print(f"generated schema {gseed} seed {s}: built in {sec:.1f} s",
                      file=sys.stderr, flush=True)
            summarise(f"generated schema gen{gseed} ({len(gs.object_vars)} features, "
                      f"{gs.n_actions()} actions, {len(gs.effect_vars)} effects, "
                      f"{len(gs.catalog)} catalog objects), {args.gen_seeds} seeds, 600 trials",
                      per_g, range(1, args.gen_seeds + 1), args.verbose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
