"""Does choosing the trials save robot time? Held-out log loss against the number of trials
for the stored next-trial choice and its baselines, paired over data seeds.

    python tests/bench/learn/bench_exploration.py [--first 0] [--seeds 20]
        [--schemas grasp,gen:3,gen:11] [--structures k2,dp] [--every 50]
        [--policies design,round_robin,random,choice,oracle] [--oracle fluid|exact]
        [--draws 8]    (extra policies: thompson, evoi, thompson_mix, evoi_mix, thompson_hot,
                        choice_pass, plugin [--plugin-m 2], deep [--depth 20])
        [--out exploration.json] [--figure exploration.png]
    python tests/bench/learn/bench_exploration.py --merge a.json,b.json --out all.json --figure f.png

Setup (``exploration_sim.py``), the same for every policy — only the choice differs:

* **Truth.** ``grasp``: the bundled ground truth on the 21 catalog objects × 8 actions;
  ``gen:S``: the conformance generator's schema and truth of seed S on its catalog and
  pool of feature points.
* **Learner.** What ``follow`` serves: the structure re-learned (``--structures``: K2 or
  DP, layering on) every ``--every`` labels, BDeu parameters after every label (ESS 10 %
  of the trials); ``truth`` keeps the true parents (parameters only).
* **Held-out log loss.** Exact, not sampled: the mean over every candidate object × action
  of ``−Σ_s P_true(s | o, a) log₂ P(s | o, a)`` of the goal (bits); the truth's entropy is
  its floor.
* **Labels.** Common random numbers: the k-th trial of a pair gets the same label under
  every policy of a seed, so the policies are compared on the same luck.
* **Policies** (all in the same run): ``design`` — the thesis's design as ``graspaff
  simulate`` draws it (3..10 repetitions per pair summing to 758 on grasp, the same
  repetitions per pair elsewhere), shuffled; ``round_robin`` — one shuffled order of all
  pairs, repeated; ``random`` — uniform; ``choice`` — the stored choice
  (:mod:`graspaff.compiler.infer.choice.trial_value`: the expected reduction of the
  query-weighted held-out log loss averaged over the parent sets' posterior, a balanced
  share, the structure evidence, the learner's prior; computed by the table's own
  pipeline, ``trial_table``, quantised to the table's gain unit, lowest index on ties:
  what NEXT_SET answers over every candidate); ``oracle`` — knows the true network and
  picks, greedily, the trial whose label most reduces the learner's held-out loss against
  the truth, under the learner's current structure and prior, the label entered as its
  expected counts under the truth (``--oracle exact``: the exact one-step expectation over
  the label — myopic, it never labels an empty row because a row's first label sharpens it
  more than it teaches; on grasp with the true structure it stalls at 0.88 bits).

**Measured, not in the default run** (docs/follow.md §3: no better than round-robin): ``thompson``
— the exact oracle's pick under one network drawn from the learner's posterior (parent
sets from their exact modular BDeu posterior, CPT rows from their Dirichlet posterior under
the learner's prior; :class:`Posterior`), seeded from the trials' codes; ``evoi`` — the
exact oracle's expected loss averaged over ``--draws`` such draws; ``*_mix`` — the same
with the saturated parent set drawn with probability 0.25 (per-pair rows: the pairs'
outcomes differ in the drawn truth even when the data show no parent yet); ``*_hot`` —
the structure posterior's log-scores divided by 10 (optimism: larger parent sets drawn
long before the data support them).

Also measured and not better (docs/follow.md §3): ``choice_pass`` — the stored choice
restricted to the untried pairs until every pair has a label (an early schedule);
``plugin`` — the exact oracle's criterion against a plug-in truth (:class:`Plugin`: per
pair the learner's answer shrunk toward the pair's goal frequencies), after one label per
pair; ``deep`` — a diagnostic, not a candidate: round-robin's order with ``--depth``
labels per pair in a row (the exact oracle's concentration without its knowledge).

**Metrics.** The design length ``N`` (758 on grasp). Primary: the loss at equal trial counts
on the budget grid 25/50/100/150 % of ``N``, paired over seeds (Wilcoxon signed-rank,
choice vs round-robin and vs random). Trials to target: the target is round-robin's loss at
``N`` *averaged over the seeds* (not one noisy endpoint); ``n`` = the first checked count
(every ``--check`` trials, up to 150 % of ``N``) at which a curve is at or below it; saving
= 1 − n / N. The metric's own bias is shown on round-robin itself (its saving should be 0;
a noisy first crossing makes it positive). The last stdout line per schema × structure is
one JSON object (keys: schema, structure, seeds, design_length, target, policies{...},
wilcoxon_p, gap_closed).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import exploration_sim as S  # noqa: E402

BUDGETS = (0.25, 0.5, 1.0, 1.5)
SETTINGS = None       # a ChoiceSettings to try instead of the stored default (tuning)
OPTIONS: dict = {}


class Chooser:
    """The stored choice: the table's own pipeline (``trial_table.network_values`` over the
    dense grid, ``stored_values`` onto the kept axes, quantised to the gain unit) on the
    learner's current counts; the queries are the bench's held-out points."""

    def __init__(self, world: S.World, learner: S.Learner):
        from graspaff.compiler.infer.choice.trial_value import ChoiceSettings
        self.world, self.learner = world, learner
        self.settings = SETTINGS or ChoiceSettings()
        self.points = world.points()
        sch = world.schema
        self.queries = np.array([f for _, f in world.objects], dtype=np.int64)
        self.at = [tuple(p[list(sch.object_vars)]) + tuple(p[list(sch.action_vars)])
                   for p in self.points]

    def pick(self) -> int:
        from graspaff.compiler.infer.choice.next_trial import GAIN_UNIT
        q = np.minimum(65535, np.round(self.values() / GAIN_UNIT))
        return int(np.argmax(q))

    def values(self) -> np.ndarray:
        """``V`` at every candidate (bits), as the table stores it."""
        from graspaff.compiler.infer.choice.trial_table import network_values, stored_values
        L, sch = self.learner, self.world.schema
        grid, keep = network_values(sch, L.data, L.parents, L.cpt, L.ess(), self.settings,
                                    counts=L.counts, queries=self.queries)
        comp = stored_values(sch, L.data, [(1.0, grid, keep)])
        return np.array([comp.at(a)[0] for a in self.at])


class Oracle:
    """Greedy with the true network (see the module docstring): the trial whose label,
    entered as its expected counts under the truth, most lowers the learner's held-out loss
    (``--oracle exact``: the exact expectation over the label instead, one step)."""

    def __init__(self, world: S.World, learner: S.Learner, truth: np.ndarray, exact: bool = False):
        self.world, self.learner, self.truth, self.exact = world, learner, truth, exact
        self.points = world.points()
        self.codes, self.prob = world.outcomes()            # every full label of every pair

    def pick(self) -> int:
        if self.exact:
            return self._pick_exact()
        from graspaff.compiler.infer.choice.trial_value import fluid_values
        L, sch = self.learner, self.world.schema
        v = fluid_values(L.counts, L.parents, L.order, sch.cards, L.ess(L.n + 1), sch.goal_index,
                         self.codes, self.prob, self.points, self.truth)
        return int(np.argmax(v))

    def _pick_exact(self) -> int:
        return int(np.argmin(exact_losses(self.learner, self.points, self.codes, self.prob,
                                          self.truth)))


def exact_losses(L: S.Learner, points: np.ndarray, codes: np.ndarray, prob: np.ndarray,
                 truth: np.ndarray) -> np.ndarray:
    """Per candidate: the learner's held-out loss against ``truth`` after one more label of
    it, in expectation over the label (``codes`` (P, J, n), ``prob`` (P, J): the labels and
    their probabilities under the network taken as true); the exact oracle's criterion."""
    sch = L.world.schema
    keys = np.stack([S._keys(codes, L.parents[e], sch.cards) for e in L.order], -1)
    flat = keys.reshape(keys.shape[0], -1)
    sig, inv = np.unique(flat, axis=0, return_inverse=True)
    inv = inv.ravel()
    n1 = L.n + 1
    exp_loss = np.zeros(len(points))
    for s in range(len(sig)):
        members = np.flatnonzero(inv == s)
        p0 = members[0]
        for j in range(codes.shape[1]):
            w = prob[members, j]
            if not (w > 0).any():
                continue
            ov = {}
            for e in L.order:
                c = L.counts[e].copy()
                c[keys[p0, j, L.order.index(e)], codes[p0, j, e]] += 1.0
                ov[e] = c
            loss = S.log_loss(L.predict(points, ov, n1), truth)
            exp_loss[members] += w * loss
    return exp_loss


class Posterior:
    """The exact oracle without the truth: ``draws`` networks drawn from the learner's
    posterior — per effect (every effect, in the schema's order) a parent set from its
    exact modular BDeu posterior (``family_alternatives``: structure ESS 10, ≤ 3 parents,
    the ``top`` kept; candidates as the layering allows), then every CPT row from its
    Dirichlet posterior under the learner's own prior (counts + ESS / (q · r), ESS = 10 %
    of the trials) — and the trial of least expected held-out loss against the drawn
    truth, the learner's structure and prior kept as they are (the exact oracle's
    criterion). ``draws`` = 1: Thompson sampling of the oracle; more: the expected loss
    averaged over the draws (an expected value of information under the posterior). The
    random stream is seeded from the trials' codes, so the pick is a function of the data.
    """

    def __init__(self, world: S.World, learner: S.Learner, draws: int, top: int = 32,
                 saturated: float = 0.0, temperature: float = 1.0):
        self.world, self.learner, self.draws, self.top = world, learner, draws, top
        self.saturated, self.temperature = saturated, temperature
        self.points = world.points()
        self.tried = np.zeros(len(self.points))

    def _draw(self, rng: np.random.Generator):
        from graspaff.compiler.infer.choice.trial_value import family_alternatives, goal_marginal
        L, sch = self.learner, self.world.schema
        cards, data = sch.cards, L.data
        roots = sorted(set(sch.object_vars) | set(sch.action_vars))
        effects = list(sch.effect_vars)
        parents = [()] * sch.n
        cpts = {}
        for pos, e in enumerate(effects):
            cands = [j for j in roots + effects[:pos] if L.allowed[j, e]]
            alts = family_alternatives(data, cards, e, cands, structure_ess=10.0,
                                       max_parents=3, top=self.top,
                                       temperature=self.temperature)
            w = np.array([x for _, x in alts])
            pa = alts[int(rng.choice(len(alts), p=w / w.sum()))][0]
            if self.saturated > 0 and rng.random() < self.saturated:
                pa = tuple(j for j in roots if L.allowed[j, e])     # every root: per-point rows
            parents[e] = pa
            q = int(np.prod([cards[p] for p in pa], dtype=np.int64))
            r = int(cards[e])
            c = np.zeros((q, r))
            if L.n:
                np.add.at(c, (S._keys(data, pa, cards), data[:, e]), 1.0)
            g = rng.gamma(c + L.ess() / (q * r))
            g = np.maximum(g, 1e-300)
            cpts[e] = (g / g.sum(axis=1, keepdims=True)).reshape(
                tuple(cards[p] for p in pa) + (r,))
        from graspaff.compiler.infer.choice.trial_value import configurations
        codes, prob = configurations(cards, effects, parents, lambda e: cpts[e], self.points)
        return codes, prob, goal_marginal(codes, prob, sch.goal_index, cards[sch.goal_index])

    def pick(self) -> int:
        import zlib
        L = self.learner
        rng = np.random.default_rng([zlib.crc32(np.ascontiguousarray(L.data).tobytes()), L.n])
        total = np.zeros(len(self.points))
        for _ in range(self.draws):
            codes, prob, truth = self._draw(rng)
            total += exact_losses(L, self.points, codes, prob, truth)
        # near-ties (a drawn truth without parents makes every pair alike): the least-tried
        # pair, then the seeded stream — the lowest index would repeat one pair
        near = np.flatnonzero(total <= total.min() + 1e-9 * max(1.0, abs(total.min())))
        near = near[self.tried[near] == self.tried[near].min()]
        p = int(near[rng.integers(len(near))])
        self.tried[p] += 1
        return p


class Plugin:
    """The exact oracle's criterion without the truth: the one-step expected held-out loss
    (:func:`exact_losses`) against a *plug-in* truth estimated from the data — per pair, the
    learner's answer shrunk toward the pair's own labels, ``(N_p(k) + m · P_L(k | p)) /
    (N_p + m)`` (a per-pair saturated estimate with the learner's structure-based answer as
    its prior, ``m`` labels' worth); the labels' effects as the learner's network draws
    them. The learner's structure and prior are kept as they are (one step)."""

    def __init__(self, world: S.World, learner: S.Learner, m: float = 2.0):
        self.world, self.learner, self.m = world, learner, m
        self.points = world.points()
        sch = world.schema
        self.K = sch.cards[sch.goal_index]
        self.goal_counts = np.zeros((len(self.points), self.K))

    def label(self, p: int, codes: np.ndarray) -> None:
        self.goal_counts[p, codes[self.world.schema.goal_index]] += 1.0

    def plugin(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plug-in truth: every full label of every pair (codes (P, J·K, n), their
        probabilities) and its goal distribution (P, K)."""
        from graspaff.compiler.infer.choice.trial_value import configurations
        L, sch = self.learner, self.world.schema
        g, K = sch.goal_index, self.K
        pred = L.predict(self.points)                                   # (P, K)
        n_p = self.goal_counts.sum(axis=1, keepdims=True)
        truth = (self.goal_counts + self.m * pred) / (n_p + self.m)
        mids = [e for e in L.order if e != g]
        codes, prob = configurations(sch.cards, mids, L.parents, L.cpt, self.points)
        P, J, _ = codes.shape
        codes2 = np.repeat(codes, K, axis=1)
        codes2[:, :, g] = np.tile(np.arange(K), J)[None, :]
        prob2 = (prob[:, :, None] * truth[:, None, :]).reshape(P, J * K)
        return codes2, prob2, truth

    def pick(self) -> int:
        codes, prob, truth = self.plugin()
        return int(np.argmin(exact_losses(self.learner, self.points, codes, prob, truth)))


def run(world: S.World, policy: str, seed: int, structure: str, every: int, n_design: int,
        check: int, design: list[int], truth: np.ndarray) -> dict:
    """One learning curve: loss at every ``check`` trials (and at the budget points)."""
    pairs = len(world.objects) * len(world.actions)
    n_max = round(BUDGETS[-1] * n_design)
    rng = random.Random(f"{world.name}/{policy}/{seed}")
    labels = S.Labels(world, seed)
    learner = S.Learner(world, structure, every, n_max)
    rr = list(range(pairs))
    rng.shuffle(rr)
    chooser = Chooser(world, learner) if policy in ("choice", "choice_pass") else None
    if policy == "plugin":
        chooser = Plugin(world, learner, OPTIONS.get("plugin_m", 2.0))
    tried = np.zeros(pairs, dtype=bool)
    if policy.split("_")[0] in ("thompson", "evoi"):
        chooser = Posterior(world, learner,
                            1 if policy.startswith("thompson") else OPTIONS.get("draws", 8),
                            saturated=0.25 if policy.endswith("_mix") else 0.0,
                            temperature=10.0 if policy.endswith("_hot") else 1.0)
    oracle = Oracle(world, learner, truth, exact=OPTIONS.get("oracle") == "exact") \
        if policy == "oracle" else None
    points = world.points()
    marks = set(range(check, n_max + 1, check)) | {max(1, round(b * n_design)) for b in BUDGETS}
    curve = []
    for t in range(n_max):
        if policy == "design":
            p = design[t]
        elif policy == "round_robin":
            p = rr[t % pairs]
        elif policy == "random":
            p = rng.randrange(pairs)
        elif policy == "deep":
            # a diagnostic, not a candidate: round-robin's order, each pair ``--depth`` times
            # in a row (what the exact oracle's concentration looks like without the truth)
            p = rr[(t // OPTIONS.get("depth", 20)) % pairs]
        elif t == 0:
            p = rr[0]                  # no data: every choice is a tie
            if isinstance(chooser, Posterior):
                chooser.tried[p] += 1
        elif policy in ("choice_pass", "plugin") and not tried.all():
            # the early schedule: the balanced share at 1 until every pair has one label
            # (the untried pair of largest value; the plug-in's value needs a label per pair)
            if isinstance(chooser, Chooser):
                v = chooser.values()
                v[tried] = -np.inf
                p = int(np.argmax(v))
            else:
                p = int(np.flatnonzero(~tried)[0])
        else:
            p = (chooser or oracle).pick()
        tried[p] = True
        lab = labels.draw(p)
        if isinstance(chooser, Plugin):
            chooser.label(p, lab)
        learner.add(lab)
        if t + 1 in marks:
            curve.append((t + 1, S.log_loss(learner.predict(points), truth)))
    return {"curve": curve}


def _at(curve, n: int) -> float:
    return dict(curve)[n]


def reach(curve, target: float, check: int) -> int | None:
    for n, ll in curve:
        if n % check == 0 and ll <= target + 1e-12:
            return n
    return None


def _wilcoxon(a, b) -> float | None:
    from scipy.stats import wilcoxon
    d = np.asarray(a) - np.asarray(b)
    if len(d) < 5 or not np.any(d != 0):
        return None
    return float(wilcoxon(a, b, alternative="less").pvalue)


def stays(curve, target: float, check: int) -> int | None:
    """The first checked count from which the curve stays at or below ``target`` to its end
    (the robust twin of :func:`reach`: a noisy dip does not count)."""
    pts = [(n, ll) for n, ll in curve if n % check == 0]
    out = None
    for n, ll in reversed(pts):
        if ll > target + 1e-12:
            break
        out = n
    return out


def _savings(ns, n_design):
    sv = [None if n is None else 1 - n / n_design for n in ns]
    ok = [x for x in sv if x is not None]
    med = float(np.median([-math.inf if x is None else x for x in sv]))
    return {"median": None if math.isinf(med) else med,
            "worst": (min(ok) if len(ok) == len(sv) else None) if ok else None,
            "best": max(ok) if ok else None, "never": sum(x is None for x in sv), "per_seed": sv}


def summarise(name, structure, seeds, n_design, curves, floor, check) -> dict:
    """The metrics of the module docstring for one schema x structure."""
    budgets = [max(1, round(b * n_design)) for b in BUDGETS]
    keys = [f"{b:.0%}" for b in BUDGETS]
    target = float(np.mean([_at(c, n_design) for c in curves["round_robin"]]))
    out = {"schema": name, "structure": structure, "seeds": seeds, "design_length": n_design,
           "target": target, "entropy_floor": floor, "budgets": budgets, "policies": {}}
    loss = {p: np.array([[_at(c, n) for n in budgets] for c in cs]) for p, cs in curves.items()}
    rr_first = [reach(c, target, check) for c in curves["round_robin"]]
    for pol, cs in curves.items():
        first = [reach(c, target, check) for c in cs]
        stay = [stays(c, target, check) for c in cs]
        f, st = _savings(first, n_design), _savings(stay, n_design)
        # paired: 1 - n_policy / n_round_robin, seed by seed (first crossings)
        paired = [None if a is None or b is None else 1 - a / b for a, b in zip(first, rr_first)]
        ok = [x for x in paired if x is not None]
        entry = {"saving_median": f["median"], "saving_worst": f["worst"], "never": f["never"],
                 "savings": f["per_seed"], "saving_stays_median": st["median"],
                 "saving_stays_worst": st["worst"], "never_stays": st["never"],
                 "saving_vs_round_robin_median": float(np.median(ok)) if ok else None,
                 "loss_median": {k: float(np.median(loss[pol][:, j])) for j, k in enumerate(keys)},
                 "loss_worst": {k: float(np.max(loss[pol][:, j])) for j, k in enumerate(keys)}}
        if pol != "random":
            entry["at_or_below_random"] = {k: float(np.mean(loss[pol][:, j] <= loss["random"][:, j]))
                                           for j, k in enumerate(keys)}
        if pol != "round_robin":
            entry["below_round_robin"] = {k: float(np.mean(loss[pol][:, j] < loss["round_robin"][:, j]))
                                          for j, k in enumerate(keys)}
            entry["at_or_below_round_robin"] = {
                k: float(np.mean(loss[pol][:, j] <= loss["round_robin"][:, j])) for j, k in enumerate(keys)}
        out["policies"][pol] = entry
    # the metric's own bias: round-robin against its own averaged target should save 0
    out["bias_on_round_robin"] = {"first": out["policies"]["round_robin"]["saving_median"],
                                  "stays": out["policies"]["round_robin"]["saving_stays_median"]}
    out["wilcoxon_p"] = {f"{pol}<{against}": {k: _wilcoxon(loss[pol][:, j], loss[against][:, j])
                                              for j, k in enumerate(keys)}
                         for pol in ("choice", "oracle") + S.EXTRA_POLICIES if pol in loss
                         for against in ("round_robin", "random", "choice")
                         if against in loss and against != pol}
    if "oracle" in loss and "choice" in loss:
        def gap(metric):
            rr_b = out["policies"]["round_robin"][metric] or 0.0
            o, c = out["policies"]["oracle"][metric], out["policies"]["choice"][metric]
            return None if o is None or c is None or o <= rr_b else (c - rr_b) / (o - rr_b)
        out["gap_closed"] = gap("saving_median")
        out["gap_closed_stays"] = gap("saving_stays_median")
        # at equal trial counts: the share of the round-robin-to-oracle loss gap closed
        out["loss_gap_closed"] = {}
        for j, k in enumerate(keys):
            g = np.median(loss["round_robin"][:, j]) - np.median(loss["oracle"][:, j])
            c = np.median(loss["round_robin"][:, j]) - np.median(loss["choice"][:, j])
            out["loss_gap_closed"][k] = float(c / g) if g > 0 else None
    return out


def _line(summ: dict) -> dict:
    """The last stdout line of a schema x structure: the summary without per-seed lists."""
    line = dict(summ)
    line["policies"] = {p: {k: v for k, v in e.items() if k != "savings"}
                        for p, e in summ["policies"].items()}
    return line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--first", type=int, default=0, help="first data seed")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--schemas", default="grasp,gen:3,gen:11")
    ap.add_argument("--structures", default="k2,dp",
                    help="comma list of k2, dp (re-learned every --every labels) and truth")
    ap.add_argument("--every", type=int, default=50, help="labels between two structure learnings")
    ap.add_argument("--check", type=int, default=5, help="trials between two points of a curve")
    ap.add_argument("--policies", default=",".join(S.POLICIES))
    ap.add_argument("--oracle", choices=("fluid", "exact"), default="fluid",
                    help="fluid: the label entered as its expected counts (default); exact: the "
                         "exact one-step expectation over the label (myopic: never labels an "
                         "empty row)")
    ap.add_argument("--draws", type=int, default=8,
                    help="posterior draws the evoi policy averages over (thompson: 1)")
    ap.add_argument("--depth", type=int, default=20,
                    help="labels per pair in a row for the diagnostic policy deep")
    ap.add_argument("--plugin-m", type=float, default=2.0,
                    help="the plugin policy's shrinkage: labels' worth of the learner's answer")
    ap.add_argument("--out", default="exploration.json")
    ap.add_argument("--figure", default=None)
    ap.add_argument("--merge", default=None,
                    help="comma list of --out files of earlier runs: write their runs as one "
                         "--out (and --figure), run nothing")
    args = ap.parse_args(argv)
    if args.merge:
        parts = [json.loads(Path(f).read_text()) for f in args.merge.split(",")]
        merged = {"settings": [p["settings"] for p in parts], "runs": []}
        for part in parts:       # the summaries recomputed from the curves (this code's metrics)
            for r in part["runs"]:
                s0 = r["summary"]
                r["summary"] = summarise(s0["schema"], s0["structure"], s0["seeds"],
                                         s0["design_length"], r["curves"], s0["entropy_floor"],
                                         part["settings"]["check"])
                merged["runs"].append(r)
        Path(args.out).write_text(json.dumps(merged))
        for r in merged["runs"]:
            print(json.dumps(_line(r["summary"])))
        if args.figure:
            from graspaff.compiler.report.exploration import exploration_figure
            exploration_figure(merged, args.figure)
        return 0
    pols = [p for p in args.policies.split(",") if p]
    OPTIONS["oracle"] = args.oracle
    OPTIONS["draws"] = args.draws
    OPTIONS["depth"] = args.depth
    OPTIONS["plugin_m"] = args.plugin_m
    for p in pols:
        if p not in S.POLICIES + S.EXTRA_POLICIES:
            ap.error(f"--policies: unknown policy {p!r} (allowed: "
                     f"{', '.join(S.POLICIES + S.EXTRA_POLICIES)})")
    for need in ("round_robin", "random"):
        if need not in pols:
            ap.error(f"--policies must include {need} (the baselines the metrics compare to)")
    results = {"settings": vars(args), "runs": []}
    t0 = time.perf_counter()
    for spec in args.schemas.split(","):
        world = S.world_of(spec)
        truth = world.true_goal()
        floor = S.entropy_floor(truth)
        n_design = S.design_length(world)
        for structure in args.structures.split(","):
            curves = {p: [] for p in pols}
            seeds = list(range(args.first, args.first + args.seeds))
            for seed in seeds:
                drng = random.Random(f"{world.name}/design/{seed}")
                design = S.design_order(world, drng, n_design) + S.design_order(world, drng, n_design)
                for pol in pols:
                    curves[pol].append(run(world, pol, seed, structure, args.every, n_design,
                                           args.check, design, truth)["curve"])
                at = {p: _at(curves[p][-1], n_design) for p in pols}
                print(f"{world.name}/{structure} seed {seed}: loss at {n_design} trials "
                      + ", ".join(f"{p} {v:.4f}" for p, v in at.items())
                      + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
            summ = summarise(world.name, structure, seeds, n_design, curves, floor, args.check)
            results["runs"].append({"summary": summ, "curves": curves,
                                    "objects": len(world.objects), "actions": len(world.actions)})
            Path(args.out).write_text(json.dumps(results))
            print(json.dumps(_line(summ)), flush=True)
    if args.figure:
        from graspaff.compiler.report.exploration import exploration_figure
        exploration_figure(results, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
