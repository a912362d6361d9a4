"""Does choosing the trials save robot time? Learning curves of held-out log loss against the
number of trials, for the thesis's plan, random trials and the exploring policy (NEXT).

    python tests/bench/bench_exploration.py [--seeds 10] [--schemas grasp,gen:3,gen:11]
        [--out exploration.json] [--figure exploration.png]

Setup, the same for every policy (only the choice of the next trial differs):

* **Truth and simulator.** ``grasp``: the bundled ground truth (``graspaff.simulate``,
  stability | height, rigidity, texture, grasp) on the 21 catalog objects × 8 actions.
  ``gen:S``: the conformance generator's random schema and truth of seed S
  (``tests/conformance/generate.py``: shuffled variable order, several effects, the goal
  often under another effect), on its catalog objects (or its pool of feature points).
* **The learner.** What ``graspaff follow`` serves: the structure re-learned (K2, layering,
  the schema's K2 order) every ``--structure-every`` labels, the BDeu parameters refit after
  every label (ESS = 10 % of the trials).
* **Held-out log loss.** The exact expectation, not a sample: the mean over every candidate
  object × action (uniform) of the cross-entropy ``−Σ_s P_true(s | o, a) log₂ P(s | o, a)``
  of the goal, in bits; the truth's own entropy is its floor.
* **Policies.** ``plan`` — the thesis's design: every object × action repeated r times,
  r drawn from 3..10 per pair as the simulator does, in rounds (one repetition of every pair
  per round, pairs shuffled). ``random`` — a uniformly random object and action. ``explore``
  — one round of every object × action first (so that K2 sees every pair once), then the
  NEXT_SET explore answer over every candidate: the (object, action) of largest expected
  information gain under the current network (``compiler/infer/next_trial.py``; lowest
  index on ties, as the runtime).
* **Trials saved.** For each seed: N_plan = the plan's length; its final log loss L; the
  first n at which the exploring policy's curve is at or below L (checked every
  ``--every`` trials, up to 2 N_plan); saved = 1 − n / N_plan. Median and spread over seeds.

Prints a table per schema and writes the curves as JSON (``--out``) for the report's
figure (``compiler/report/exploration.py``), and optionally the figure itself.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "support"))


@dataclass
class World:
    """A schema, its truth and the candidate trials (object feature points × actions)."""

    name: str
    schema: object
    parents: dict          # effect -> parent indices
    cpt: dict              # effect -> {parent codes: distribution}
    order: tuple           # effects, topological
    objects: list          # (name, feature codes)
    actions: list          # action codes

    def true_goal(self, obj, act) -> np.ndarray:
        """P_true(goal | o, a): enumerate the effects in order."""
        sch = self.schema
        codes = dict(zip(sch.object_vars, obj)) | dict(zip(sch.action_vars, act))
        dist = {(): 1.0}
        for pos, e in enumerate(self.order):
            nxt = {}
            for key, p in dist.items():
                ctx = codes | dict(zip(self.order[:pos], key))
                for s, q in enumerate(self.cpt[e][tuple(ctx[v] for v in self.parents[e])]):
                    nxt[key + (s,)] = nxt.get(key + (s,), 0.0) + p * q
            dist = nxt
        g = self.order.index(sch.goal_index)
        out = np.zeros(sch.cards[sch.goal_index])
        for key, p in dist.items():
            out[key[g]] += p
        return out

    def sample(self, rng: random.Random, obj, act) -> tuple:
        sch = self.schema
        codes = [0] * sch.n
        for i, c in zip(sch.object_vars, obj):
            codes[i] = c
        for i, c in zip(sch.action_vars, act):
            codes[i] = c
        for e in self.order:
            dist = self.cpt[e][tuple(codes[p] for p in self.parents[e])]
            u, acc, k = rng.random(), 0.0, len(dist) - 1
            for j, p in enumerate(dist):
                acc += p
                if u < acc:
                    k = j
                    break
            codes[e] = k
        return tuple(codes)


def _actions(schema) -> list:
    out = [()]
    for i in schema.action_vars:
        out = [a + (c,) for a in out for c in range(schema.cards[i])]
    return out


def grasp_world() -> World:
    from graspaff.schema import default_schema
    from graspaff.simulate import grasp_ground_truth
    sch = default_schema()
    gt = grasp_ground_truth(sch)
    g = sch.goal_index
    parents = {g: tuple(sch.index(p) for p in gt.parents)}
    return World("grasp", sch, parents, {g: dict(gt.cpt)}, (g,),
                 [(o.name, tuple(o.features)) for o in sch.catalog], _actions(sch))


def generated_world(seed: int) -> World:
    from conformance.generate import random_schema, random_truth, random_trials
    sch = random_schema(seed)
    truth = random_truth(sch, seed)
    objs = {}
    for t in random_trials(sch, seed, 400, truth=truth):   # the catalog and the off-catalog pool
        feats = tuple(t.codes[i] for i in sch.object_vars)
        objs.setdefault(feats, t.object or f"point{len(objs)}")
    objects = sorted(((n, f) for f, n in objs.items()), key=lambda x: x[1])
    return World(f"gen:{seed}", sch, dict(truth.parents), dict(truth.cpt), tuple(truth.order),
                 objects, _actions(sch))


class Learner:
    """Structure by K2 every ``every`` labels, parameters after every label."""

    def __init__(self, world: World, every: int, structure: str = "k2"):
        self.world, self.every, self.structure = world, every, structure
        sch = world.schema
        self.rows: list = []
        self.parents = tuple(() for _ in range(sch.n))
        if structure == "truth":    # parameter learning alone, on the true structure
            self.parents = tuple(tuple(world.parents.get(i, ())) for i in range(sch.n))
        self.net = None
        self._at_structure = -10**9
        self._flags = np.array([v.intervened for v in sch.variables], dtype=bool)

    def dataset(self):
        from graspaff.compiler.dataset import Dataset
        vals = np.asarray(self.rows, dtype=np.int64).reshape(-1, self.world.schema.n)
        return Dataset(self.world.schema, vals, np.broadcast_to(self._flags, vals.shape).copy(),
                       ("",) * len(vals))

    def add(self, codes) -> None:
        self.rows.append(codes)

    def fit(self):
        from graspaff.compiler.learn.params import fit_network
        from graspaff.compiler.learn.structure import learn_structure
        ds = self.dataset()
        if self.structure == "k2" and len(self.rows) - self._at_structure >= self.every:
            self.parents = tuple(tuple(p) for p in learn_structure(ds, "k2", layering=True).parents)
            self._at_structure = len(self.rows)
        self.net = fit_network(ds, self.parents, name="k2", method="k2")
        return self.net


def _stab_at(world: World, net, points) -> np.ndarray:
    """P(goal | o, a) of ``net`` at known points (object codes + action codes)."""
    from graspaff.compiler.infer.inference import stability_compact
    comp = stability_compact(net)
    return np.array([comp.at(o + a) for o, a in points])


def log_loss(world: World, net, points, truth: np.ndarray) -> float:
    q = np.clip(_stab_at(world, net, points), 1e-12, 1.0)
    return float(-(truth * np.log2(q)).sum(axis=1).mean())


def _pairs(world: World):
    return [(o, a) for o in range(len(world.objects)) for a in range(len(world.actions))]


def plan_order(world: World, rng: random.Random) -> list:
    """The thesis plan: 3..10 repetitions of every pair, in shuffled rounds."""
    pairs = _pairs(world)
    reps = {p: rng.randint(3, 10) for p in pairs}
    out = []
    for r in range(10):
        rnd = [p for p in pairs if reps[p] > r]
        rng.shuffle(rnd)
        out += rnd
    return out


def run_policy(world: World, policy: str, n: int, seed: int, every: int, check: int,
               plan: list | None = None, structure: str = "k2") -> list[tuple[int, float]]:
    from graspaff.compiler.infer.next_trial import gain_compact
    rng = random.Random(f"{world.name}/{policy}/{seed}")
    label_rng = random.Random(f"{world.name}/labels/{seed}/{policy}")
    learner = Learner(world, every, structure)
    points = [(world.objects[o][1], world.actions[a]) for o, a in _pairs(world)]
    truth = np.array([world.true_goal(o, a) for o, a in points])
    pairs = _pairs(world)
    first_round = list(pairs)
    rng.shuffle(first_round)
    curve = []
    net = None
    for t in range(n):
        if policy == "plan":
            o, a = plan[t]
        elif policy == "random":
            o, a = rng.choice(pairs)
        elif t < len(first_round):
            o, a = first_round[t]
        else:
            comp = gain_compact(net)
            gains = np.array([float(comp.at(o_ + a_)[0]) for o_, a_ in points])
            o, a = pairs[int(np.argmax(gains))]        # lowest index on ties, as NEXT_SET
        learner.add(world.sample(label_rng, world.objects[o][1], world.actions[a]))
        net = learner.fit()
        if (t + 1) % check == 0 or t + 1 == n:
            curve.append((t + 1, log_loss(world, net, points, truth)))
    return curve


def entropy_floor(world: World) -> float:
    pts = [(world.objects[o][1], world.actions[a]) for o, a in _pairs(world)]
    tr = np.array([world.true_goal(o, a) for o, a in pts])
    return float(-(tr * np.log2(np.clip(tr, 1e-300, 1))).sum(axis=1).mean())


def trials_to_reach(curve, target: float) -> int | None:
    for n, ll in curve:
        if ll <= target + 1e-12:
            return n
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--schemas", default="grasp,gen:3,gen:11")
    ap.add_argument("--structure-every", type=int, default=50)
    ap.add_argument("--structure", choices=("k2", "truth"), default="k2",
                    help="k2: re-learned every --structure-every labels (what follow serves); "
                         "truth: the true parents, parameters only (isolates the trial choice)")
    ap.add_argument("--every", type=int, default=10, help="trials between two points of a curve")
    ap.add_argument("--out", default="exploration.json")
    ap.add_argument("--figure", default=None)
    args = ap.parse_args(argv)
    results = {"settings": vars(args), "schemas": {}}
    results["plan_mean_loss_note"] = "log loss in bits, mean over candidate object x action"
    t0 = time.perf_counter()
    for spec in args.schemas.split(","):
        world = grasp_world() if spec == "grasp" else generated_world(int(spec.split(":")[1]))
        sch = world.schema
        floor = entropy_floor(world)
        per = {"plan": [], "random": [], "explore": []}
        saved, reached = [], []
        for seed in range(args.seeds):
            plan = plan_order(world, random.Random(f"{world.name}/plan/{seed}"))
            n_plan = len(plan)
            curves = {"plan": run_policy(world, "plan", n_plan, seed, args.structure_every,
                                         args.every, plan, args.structure)}
            for pol in ("random", "explore"):
                curves[pol] = run_policy(world, pol, 2 * n_plan, seed, args.structure_every,
                                         args.every, structure=args.structure)
            target = curves["plan"][-1][1]
            n_exp = trials_to_reach(curves["explore"], target)
            n_rand = trials_to_reach(curves["random"], target)
            saved.append(None if n_exp is None else 1 - n_exp / n_plan)
            reached.append({"n_plan": n_plan, "target": target, "explore": n_exp, "random": n_rand})
            for pol, c in curves.items():
                per[pol].append(c)
            print(f"{world.name} seed {seed}: plan {n_plan} trials -> {target:.4f} bits; "
                  f"explore reaches it at {n_exp}, random at {n_rand} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        ok = [s for s in saved if s is not None]
        summary = {
            "variables": len(sch.names), "objects": len(world.objects), "actions": len(world.actions),
            "truth_parents": {sch.names[e]: [sch.names[p] for p in pa] for e, pa in world.parents.items()},
            "entropy_floor": floor, "seeds": reached, "saved": saved,
            "saved_median": float(np.median(ok)) if len(ok) == len(saved) else None,
            "saved_min": min(ok) if ok else None, "saved_max": max(ok) if ok else None,
            "never_reached": sum(s is None for s in saved)}
        results["schemas"][world.name] = {"summary": summary, "curves": per}
        med = summary["saved_median"]
        print(f"== {world.name}: {len(sch.names)} variables, {len(world.objects)} objects x "
              f"{len(world.actions)} actions; truth floor {floor:.4f} bits; trials saved by "
              f"explore: median {'n/a' if med is None else f'{med:.0%}'}, spread "
              f"{'n/a' if not ok else f'{min(ok):.0%}..{max(ok):.0%}'}, never reached "
              f"{summary['never_reached']}/{len(saved)}", flush=True)
    Path(args.out).write_text(json.dumps(results))
    print(f"wrote {args.out}")
    if args.figure:
        from graspaff.compiler.report.exploration import exploration_figure
        exploration_figure(results, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
