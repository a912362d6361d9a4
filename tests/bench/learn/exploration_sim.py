"""The simulated trial loop of ``bench_exploration.py``: truths, the learner ``follow``
serves (made cheap: counts kept per label, closed-form BDeu answers), and the policies.

The learner: the structure re-learned every ``every`` labels by the project's own
``learn_structure`` (K2 or DP, layering on, the structure score's ESS 10, as ``graspaff
build`` and ``follow``), the BDeu parameters after every label with ESS = 10 % of the trials
(``fit_network``'s default); the answers ``P(goal | o, a)`` exactly, by summing over the
effects between the actions and the goal. ``tests/compile/follow/test_trial_value.py`` checks
the answers against ``fit_network`` + the compiler's variable elimination.
"""

from __future__ import annotations

import random
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
for _p in (ROOT / "tests", ROOT / "tests" / "support"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

POLICIES = ("design", "round_robin", "random", "choice", "oracle")
# measured, not run by default: posterior sampling of the exact oracle (bench_exploration.Posterior)
EXTRA_POLICIES = ("thompson", "evoi", "thompson_mix", "evoi_mix", "thompson_hot",
                  "choice_pass", "plugin", "deep")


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

    def points(self) -> np.ndarray:
        """(P, n) codes of every object × action (effects 0), pair index o * A + a."""
        sch = self.schema
        out = np.zeros((len(self.objects) * len(self.actions), sch.n), dtype=np.int64)
        for o, (_, feats) in enumerate(self.objects):
            for a, act in enumerate(self.actions):
                out[o * len(self.actions) + a, list(sch.object_vars)] = feats
                out[o * len(self.actions) + a, list(sch.action_vars)] = act
        return out

    def cpt_array(self, e: int) -> np.ndarray:
        sch = self.schema
        shape = tuple(sch.cards[p] for p in self.parents[e]) + (sch.cards[e],)
        arr = np.zeros(shape)
        for key, dist in self.cpt[e].items():
            arr[tuple(key)] = dist
        return arr

    def outcomes(self) -> tuple[np.ndarray, np.ndarray]:
        """Every full label of every pair: codes (P, J, n) and true probabilities (P, J)."""
        from graspaff.compiler.infer.choice.trial_value import configurations
        sch = self.schema
        pa = [tuple(self.parents.get(i, ())) for i in range(sch.n)]
        return configurations(sch.cards, self.order, pa, self.cpt_array, self.points())

    def true_goal(self) -> np.ndarray:
        codes, prob = self.outcomes()
        g = self.schema.goal_index
        out = np.zeros((codes.shape[0], self.schema.cards[g]))
        for k in range(out.shape[1]):
            out[:, k] = (prob * (codes[:, :, g] == k)).sum(axis=1)
        return out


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
    from conformance.generate import random_schema, random_trials, random_truth
    sch = random_schema(seed)
    truth = random_truth(sch, seed)
    objs = {}
    for t in random_trials(sch, seed, 400, truth=truth):   # the catalog and the off-catalog pool
        feats = tuple(t.codes[i] for i in sch.object_vars)
        objs.setdefault(feats, t.object or f"point{len(objs)}")
    objects = sorted(((n, f) for f, n in objs.items()), key=lambda x: x[1])
    return World(f"gen:{seed}", sch, dict(truth.parents), dict(truth.cpt), tuple(truth.order),
                 objects, _actions(sch))


def world_of(spec: str) -> World:
    return grasp_world() if spec == "grasp" else generated_world(int(spec.split(":")[1]))


class Labels:
    """Common random numbers: the k-th label of pair p is the same for every policy."""

    def __init__(self, world: World, seed: int):
        self.codes, prob = world.outcomes()
        self.cum = np.cumsum(prob, axis=1)
        self.world, self.seed = world, seed
        self.streams: dict[int, random.Random] = {}

    def draw(self, p: int) -> np.ndarray:
        rng = self.streams.get(p)
        if rng is None:
            rng = self.streams[p] = random.Random(f"{self.world.name}/labels/{self.seed}/{p}")
        j = int(np.searchsorted(self.cum[p], rng.random() * self.cum[p, -1], side="right"))
        return self.codes[p, min(j, self.codes.shape[1] - 1)]


class Learner:
    """What ``follow`` serves, incrementally: see the module docstring."""

    def __init__(self, world: World, structure: str, every: int, max_rows: int):
        sch = world.schema
        self.world, self.structure, self.every = world, structure, every
        self.values = np.zeros((max_rows, sch.n), dtype=np.int64)
        self.n = 0
        self.effects = tuple(sch.effect_vars)
        self.parents = [tuple(world.parents.get(i, ())) if structure == "truth" else ()
                        for i in range(sch.n)]
        self._at = 0 if structure == "truth" else -10**9
        self.allowed = np.asarray(sch.allowed_edges(True), dtype=bool)
        self._recount()

    @property
    def data(self) -> np.ndarray:
        return self.values[:self.n]

    def _recount(self) -> None:
        from graspaff.compiler.infer.choice.trial_value import relevant_effects
        sch = self.world.schema
        self.order = relevant_effects(self.effects, sch.goal_index, self.parents)
        self.counts = {}
        for e in self.order:
            q = int(np.prod([sch.cards[p] for p in self.parents[e]], dtype=np.int64))
            c = np.zeros((q, sch.cards[e]))
            if self.n:
                key = _keys(self.data, self.parents[e], sch.cards)
                np.add.at(c, (key, self.data[:, e]), 1.0)
            self.counts[e] = c

    def relearn(self) -> None:
        from graspaff.compiler.dataset import Dataset
        from graspaff.compiler.learn.structure import learn_structure
        sch = self.world.schema
        flags = np.array([v.intervened for v in sch.variables], dtype=bool)
        ds = Dataset(sch, self.data.copy(), np.broadcast_to(flags, self.data.shape).copy(),
                     ("",) * self.n)
        res = learn_structure(ds, self.structure, layering=True, ess=10.0)
        self.parents = [tuple(p) for p in res.parents]
        self._recount()

    def add(self, codes: np.ndarray) -> None:
        self.values[self.n] = codes
        self.n += 1
        if self.structure != "truth" and self.n - self._at >= self.every:
            self._at = self.n
            self.relearn()
            return
        sch = self.world.schema
        for e in self.order:
            self.counts[e][_keys(codes, self.parents[e], sch.cards), codes[e]] += 1.0

    def ess(self, n: int | None = None) -> float:
        return 0.1 * max(self.n if n is None else n, 1)

    def cpt(self, e: int, counts: np.ndarray | None = None, n: int | None = None) -> np.ndarray:
        c = self.counts[e] if counts is None else counts
        post = c + self.ess(n) / c.size
        return post / post.sum(axis=1, keepdims=True)

    def predict(self, points: np.ndarray, override: dict | None = None, n: int | None = None
                ) -> np.ndarray:
        """P(goal | point) for ``points`` (P, n); ``override``: effect -> counts to use."""
        from graspaff.compiler.infer.choice.trial_value import configurations
        sch = self.world.schema
        g = sch.goal_index
        ov = override or {}
        mids = [e for e in self.order if e != g]
        codes, prob = configurations(sch.cards, mids, self.parents,
                                     lambda e: self.cpt(e, ov.get(e), n), points)
        cg = self.cpt(g, ov.get(g), n)
        pg = cg[_keys(codes, self.parents[g], sch.cards)]            # (P, J, K)
        return (prob[:, :, None] * pg).sum(axis=1)


def _keys(codes, parents, cards):
    from graspaff.compiler.infer.choice.trial_value import _keys as k
    return k(np.asarray(codes), parents, cards)


def log_loss(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(-(truth * np.log2(np.clip(pred, 1e-12, 1.0))).sum(axis=1).mean())


def entropy_floor(truth: np.ndarray) -> float:
    return float(-(truth * np.log2(np.clip(truth, 1e-300, 1.0))).sum(axis=1).mean())


def design_order(world: World, rng: random.Random, total: int) -> list[int]:
    """The thesis's design as ``graspaff simulate`` draws it (``trial_counts``: 3..10
    repetitions per pair summing to ``total``), run in a shuffled order; past its length,
    another draw."""
    from graspaff.simulate import trial_counts
    n_o, n_a = len(world.objects), len(world.actions)
    out = []
    counts = trial_counts(n_o, n_a, total, 3, 10, rng)
    for o in range(n_o):
        for a in range(n_a):
            out += [o * n_a + a] * counts[o][a]
    rng.shuffle(out)
    return out


def design_length(world: World) -> int:
    """758 on the grasp catalog (thesis, ``simulate``); elsewhere the same repetitions per
    pair (758 / (21 × 8) ≈ 4.51)."""
    pairs = len(world.objects) * len(world.actions)
    return 758 if world.name == "grasp" else int(round(758 / (21 * 8) * pairs))
