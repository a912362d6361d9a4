"""Learned cut points against the truth's own thresholds and four peers, on the same data.

    nice -n 10 .venv/bin/python tests/bench/learn/bench_measured.py [--seeds 10] [--sizes 300,800,1500]
                                                              [--build-time]

For each schema (two: one and two measured features), size and seed: a hidden truth
(:mod:`graspaff.simulate_measured`, 30 training objects), ``size`` training trials, and 3000
held-out trials of 60 *new* objects of the same world. Every method bins the training
values (the learned ones from the training trials alone), the held-out values are binned
with the same cut points (:func:`graspaff.runtime.table.bins.bin_value`, the runtime's
rule), and the goal's family P(goal | object features, actions) — the EN network's answer —
is fitted as the build fits it (BDeu posterior mean, ESS 10 % of the trials). The figure is
the held-out log loss (nats per trial), printed as a ratio to the loss with the truth's own
thresholds ("truth"), per method: median, worst case and spread over the seeds, and how
many seeds ours (``held-out``, as the build runs it) beats each peer (paired, same data)
with the paired ratio ours / peer (median and worst over the seeds). ``plain-k`` is the
ablation of the nested loss: ours with the number of bins by the plain held-out loss
(``held_out.NESTED_BINS`` off); ``placed-all`` the ablation of weigh-first: every object
feature whose cells keep their objects placed with, none left to the fixed factor
(``resolve.WEIGH_FIRST`` off). ``bdeu`` is the other ablation: the BDeu segment DP's
partitions with the number of bins by held-out loss (the method before ``held-out``, still
a schema method). ``oracle-gap`` is not a method but the metric's own bias: it knows the
truth's number of bins and which gap between adjacent training objects holds each
threshold, and cuts at the gap's midpoint — what a learner that found every right gap would
get; the ratio it pays over 1 comes from where inside the gaps the truth's thresholds lie,
which no trial shows. For ours and the oracle a 95 % bootstrap interval of the median over
the seeds is printed: at 300 trials it spans a few per cent.

Peers: equal-width and equal-frequency bins (as many as the states), MDLP (Fayyad & Irani,
written here: compiler/measure/cuts.py), and ``optbinning``'s ``MulticlassOptimalBinning``
/ ``OptimalBinning`` (``max_n_bins`` = the states) when it is installed (``pip install
optbinning``; never a dependency of graspaff) — a line says so when it is not.

``--build-time``: ``graspaff build`` (default networks) of a measured schema with learned
cut points against the same schema with the feature declared as a plain discrete variable
and the trials pre-binned with the very cut points the first build learned: the ratio of
the two wall-clock times (the fastest of 2 interleaved builds each: the machine may be
shared), at each size.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from graspaff.compiler.measure.cuts import learn_cuts, object_medians  # noqa: E402
from graspaff.compiler.measure.resolve import conditioning  # noqa: E402
from graspaff.runtime.table.bins import bin_value  # noqa: E402
from graspaff.schema import parse_schema  # noqa: E402
from graspaff.simulate_measured import fresh_objects, measured_truth, simulate_measured  # noqa: E402
from tests.measured.schemas import LEARNED  # noqa: E402

# the one-feature schema is the tests' own (tests/measured/schemas.py): one place to change it
ONE = LEARNED

TWO = """
[schema]
name = "bench-two-measured"
[[variable]]
name = "width"
role = "object"
states = ["narrow", "medium", "wide", "huge"]
unit = "mm"
range = [10.0, 150.0]
learn = { method = "held-out" }
[[variable]]
name = "mass"
role = "object"
states = ["light", "medium", "heavy"]
unit = "g"
range = [0.0, 1000.0]
learn = { method = "held-out" }
[[variable]]
name = "rigidity"
role = "object"
states = ["hard", "soft"]
[[variable]]
name = "grasp"
role = "action"
states = ["power", "precision", "pinch"]
[[variable]]
name = "probe"
role = "action"
states = ["rotate", "lift"]
[[variable]]
name = "stability"
role = "effect"
states = ["stable", "unstable", "lost"]
"""

METHODS = ("equal-width", "equal-frequency", "mdlp")
ABLATIONS = ("plain-k", "placed-all")


def _optbinning_cuts(x, y, max_states, r):
    try:
        from optbinning import MulticlassOptimalBinning, OptimalBinning
    except ImportError:
        return None
    if r == 2:
        ob = OptimalBinning(dtype="numerical", max_n_bins=max_states, solver="cp")
    else:
        ob = MulticlassOptimalBinning(max_n_bins=max_states)
    ob.fit(np.asarray(x), np.asarray(y))
    return tuple(float(c) for c in ob.splits)


def _codes(trials, schema, cuts):
    """Trials as a code matrix, measured columns binned with ``cuts`` (name → cut points)."""
    rows = []
    for t in trials:
        row = list(t.codes)
        for i in schema.measured_vars:
            m = schema.variables[i].measure
            c = bin_value(t.values[i], cuts[schema.names[i]], m.lo, m.hi)
            row[i] = 0 if c is None else c
        rows.append(row)
    return np.asarray(rows, dtype=np.int64)


def _logloss(train, test, schema):
    """Held-out log loss of P(goal | objects, actions), BDeu posterior mean (ESS 10 % N)."""
    par = list(schema.object_vars) + list(schema.action_vars)
    cards = [schema.variables[j].card for j in par]
    g = schema.goal_index
    r = schema.variables[g].card
    q = int(np.prod(cards))
    ess = 0.1 * len(train)
    a = ess / (q * r)

    def key(m):
        k = np.zeros(len(m), dtype=np.int64)
        for j, c in zip(par, cards):
            k = k * c + m[:, j]
        return k
    counts = np.bincount(key(train) * r + train[:, g], minlength=q * r).reshape(q, r).astype(float)
    probs = (counts + a) / (counts.sum(axis=1, keepdims=True) + a * r)
    p = probs[key(test), test[:, g]]
    return float(-np.log(p).mean())


def _learned(method, trials, schema, cuts0):
    """Cut points of every measured feature by ``method`` (one sweep each, the others at
    their equal-width provisional codes, as the build's first sweep)."""
    if method == "truth":
        return cuts0
    out = {}
    codes = np.asarray([t.codes for t in trials], dtype=np.int64)
    y = codes[:, schema.goal_index]
    r = schema.variables[schema.goal_index].card
    for i in schema.measured_vars:
        v = schema.variables[i]
        x = np.asarray([t.values[i] for t in trials])
        if method == "optbinning":
            c = _optbinning_cuts(x, y, v.card, r)
            if c is None:
                return None
        else:
            par = conditioning(schema, i, len(trials))
            z = np.zeros(len(trials), dtype=np.int64)
            q0 = 1
            for j in par:
                z = z * schema.variables[j].card + codes[:, j]
                q0 *= schema.variables[j].card
            c = learn_cuts(method, x, y, z, r=r, q0=q0, n_states=v.card, max_states=v.card,
                           ess=10.0)
        out[v.name] = tuple(cc for cc in c if v.measure.lo < cc < v.measure.hi)
    return out


def _ours(trials, schema, method=None):
    """Ours exactly as the build runs it (coordinate ascent included):
    compiler.measure.resolve with the schema's method (``held-out``); ``method`` overrides
    it for every measured feature (the ablation ``bdeu``: the BDeu segment DP's partitions,
    the number of bins by held-out loss — the method before this one)."""
    from graspaff.compiler.measure import resolve
    methods = {schema.names[i]: method for i in schema.measured_vars} if method else None
    return resolve.resolve_measured(trials, schema, ess=10.0, methods=methods).cuts


def _oracle_gap(trials, schema, truth):
    """The floor of the metric itself (not a method: it knows the answer): the truth's
    number of bins, and each of the truth's thresholds replaced by the midpoint between the
    two training objects whose median measurements bracket it — the candidate gap a learner
    would have to find. No learner can know where *inside* that gap the truth's threshold
    lies (no training trial falls there), so the loss this oracle pays over the truth's own
    thresholds is a bias of the ratio, not of the method."""
    names, inv = np.unique([t.object for t in trials], return_inverse=True)
    out = {}
    for i, th in truth.thresholds.items():
        x = np.asarray([t.values[i] for t in trials], dtype=np.float64)
        medians = np.sort(object_medians(x, inv.reshape(-1), len(names)))
        at = np.searchsorted(medians, th, side="right")   # objects at or below each threshold
        cuts = {float((medians[j - 1] + medians[j]) / 2.0) for j in at if 0 < j < len(medians)}
        out[schema.names[i]] = tuple(sorted(cuts))
    return out


def _median_interval(xs, draws=2000):
    """A 95 % bootstrap interval of the median of ``xs`` (seeds resampled; a fixed rng, so
    the bench prints the same figures for the same seeds)."""
    rng = np.random.default_rng(0)
    x = np.asarray(xs)
    meds = np.sort(np.median(x[rng.integers(0, len(x), (draws, len(x)))], axis=1))
    return float(meds[int(0.025 * draws)]), float(meds[int(0.975 * draws) - 1])


def _ablation_loss(train, test, schema, switch):
    """Ours with one of the method's switches off: ``plain-k`` (held_out.NESTED_BINS, the
    number of bins by the plain leave-one-object-out loss of each k's placement: the
    method before the nested loss) or ``placed-all`` (resolve.WEIGH_FIRST, every object
    feature whose cells keep their objects placed with, none left to the fixed factor the
    trials could fit: the method before weigh-first)."""
    from graspaff.compiler.measure import held_out, resolve
    module, attr = {"plain-k": (held_out, "NESTED_BINS"),
                    "placed-all": (resolve, "WEIGH_FIRST")}[switch]
    setattr(module, attr, False)
    try:
        c = _ours(train, schema)
    finally:
        setattr(module, attr, True)
    return _logloss(_codes(train, schema, c), _codes(test, schema, c), schema)


def run_losses(seeds, sizes):
    try:
        import optbinning  # noqa: F401
        peers = METHODS + ("optbinning",)
    except ImportError:
        print("optbinning is not installed (pip install optbinning): its column is left out")
        peers = METHODS
    for text in (ONE, TWO):
        schema = parse_schema(text)
        for n in sizes:
            ratios = {m: [] for m in ("ours", "oracle-gap") + ABLATIONS + ("bdeu",) + peers}
            wins = {m: 0 for m in ("oracle-gap",) + ABLATIONS + ("bdeu",) + peers}
            ties = {m: 0 for m in wins}
            paired = {m: [] for m in wins}
            t_ours = 0.0
            for seed in seeds:
                truth = measured_truth(schema, seed=seed)
                train = simulate_measured(truth, seed=seed, n_trials=n)
                test = simulate_measured(fresh_objects(truth, seed=seed, n_objects=60),
                                         seed=seed + 1000, n_trials=3000)
                cuts0 = {schema.names[i]: th for i, th in truth.thresholds.items()}
                base = _logloss(_codes(train, schema, cuts0), _codes(test, schema, cuts0), schema)
                t0 = time.perf_counter()
                ours_cuts = _ours(train, schema)
                t_ours += time.perf_counter() - t0
                loss = {"ours": _logloss(_codes(train, schema, ours_cuts),
                                         _codes(test, schema, ours_cuts), schema)}
                gap = _oracle_gap(train, schema, truth)
                loss["oracle-gap"] = _logloss(_codes(train, schema, gap), _codes(test, schema, gap),
                                              schema)
                for m in ABLATIONS:
                    loss[m] = _ablation_loss(train, test, schema, m)
                bdeu_cuts = _ours(train, schema, "bdeu")
                loss["bdeu"] = _logloss(_codes(train, schema, bdeu_cuts),
                                        _codes(test, schema, bdeu_cuts), schema)
                for m in peers:
                    c = _learned(m, train, schema, cuts0)
                    loss[m] = _logloss(_codes(train, schema, c), _codes(test, schema, c), schema)
                for m, v in loss.items():
                    ratios[m].append(v / base)
                for m in wins:
                    paired[m].append(loss["ours"] / loss[m])
                    wins[m] += loss["ours"] < loss[m]
                    ties[m] += loss["ours"] == loss[m]
            print(f"\n{schema.name}, {n} trials, {len(seeds)} seeds: held-out log loss / loss "
                  f"with the truth's thresholds (median, worst, min..max); ours took "
                  f"{t_ours / len(seeds) * 1000:.0f} ms a build")
            for m, rs in ratios.items():
                line = (f"  {m:16s} median {statistics.median(rs):.4f}  worst {max(rs):.4f}  "
                        f"spread {min(rs):.4f}..{max(rs):.4f}")
                if m in ("ours", "oracle-gap"):
                    lo, hi = _median_interval(rs)
                    line += f"  median's 95 % bootstrap interval {lo:.4f}..{hi:.4f}"
                if m in wins:
                    line += (f"  ours better in {wins[m]}/{len(seeds)} seeds"
                             f" (equal in {ties[m]}); ours/it median "
                             f"{statistics.median(paired[m]):.4f} worst {max(paired[m]):.4f}")
                print(line)


REPEATS = 2


def run_build_time(sizes, seeds):
    """Wall-clock of `graspaff build` with learned cuts against the pre-binned schema."""
    from graspaff.compiler.tabulate import BuildSettings, rebuild
    from graspaff.trials import Trial, write_trials_csv
    print("\nbuild time, measured (cut points learned) / the same schema pre-binned:")
    for text in (ONE, TWO):
        schema = parse_schema(text)
        plain = parse_schema("\n".join(line for line in text.splitlines()
                                       if not line.startswith(("unit", "range", "learn"))))
        for n in sizes:
            rs = []
            for seed in seeds:
                truth = measured_truth(schema, seed=seed)
                trials = simulate_measured(truth, seed=seed, n_trials=n)
                with tempfile.TemporaryDirectory() as d:
                    d = Path(d)
                    write_trials_csv(d / "m.csv", trials, schema)
                    res, _ = rebuild(d / "m.msgpack", BuildSettings(built_at=0), data=d / "m.csv",
                                     schema=schema)
                    coded = [Trial(codes=tuple(int(c) for c in row), trial_id=t.trial_id,
                                   object=t.object)
                             for t, row in zip(trials, _codes(trials, schema, {
                                 k: tuple(v["cuts"]) for k, v in res.payload["measured"].items()}))]
                    write_trials_csv(d / "p.csv", coded, plain)
                    # interleaved repeats, the fastest of each: the machine is shared, and a
                    # neighbour's burst must not land on one side of the ratio only
                    tm = tp = math.inf
                    for _ in range(REPEATS):
                        t0 = time.perf_counter()
                        rebuild(d / "m.msgpack", BuildSettings(built_at=0), data=d / "m.csv",
                                schema=schema)
                        tm = min(tm, time.perf_counter() - t0)
                        t0 = time.perf_counter()
                        rebuild(d / "p.msgpack", BuildSettings(built_at=0), data=d / "p.csv",
                                schema=plain)
                        tp = min(tp, time.perf_counter() - t0)
                rs.append(tm / tp)
            print(f"  {schema.name}, {n} trials: ratio median {statistics.median(rs):.3f}, "
                  f"worst {max(rs):.3f} over {len(seeds)} seeds (fastest of {REPEATS} "
                  f"interleaved builds each)", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first", type=int, default=0, help="first seed (default %(default)s)")
    ap.add_argument("--sizes", default="300,800,1500")
    ap.add_argument("--build-time", action="store_true")
    args = ap.parse_args(argv)
    seeds = list(range(args.first, args.first + args.seeds))
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.build_time:
        run_build_time(sizes, seeds[:3])
        return 0
    run_losses(seeds, sizes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
