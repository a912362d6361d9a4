"""Simulated grasp trials shaped like the thesis's (Ellmer 2009, 4.1), from a documented BN.

Ground truth (printable with ``graspaff simulate --print-truth``):

* Object features are intervened: each trial's object is one of the 21 catalog objects, and
  its features are the catalog's. Actions are intervened too: every (grasp, probe) pair is
  applied to every object between ``min_reps`` and ``max_reps`` times (3..10), with counts
  drawn at random so that the total is exactly ``n_trials`` (758).
* Stability has the parents height, rigidity, texture and grasp — probe, shape and color have
  no influence (thesis 4.3.1, 4.5). Its CPT comes from an ordinal-logistic "grip quality"
  in which texture and rigidity carry the largest effects (smooth and hard objects slip out
  of iCub's smooth hand; textured and soft ones are easy), height interacts with the grasp
  size (large grasps suit tall objects), and a handful of parent configurations are set
  by hand so that the thesis's qualitative findings hold:

  - short / normal rigidity / smooth (dvd, cube): lost under every grasp except the large
    power grasp, which is mostly unstable; so for the cube the large power grasp beats the
    small power grasp it was tailored for (6.3.1);
  - tall / normal / normal (pump): mostly stable, 0.84, for the three larger grasps;
  - short / hard / normal (brush, drumsticks, taperoll): mostly lost, 0.476 on average over
    the three larger grasps (Table 7);
  - the tailored grasps of Table 2 are best for their reference objects: small precision for
    the marker (short / hard / smooth), large precision for the softball (tall / soft /
    normal), large power for the spindle (tall / hard / normal).

The simulator is pure standard library (``random.Random(seed)``), so the same seed gives the
same file on every platform and Python version.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from graspaff.errors import GraspaffError
from graspaff.schema import Schema
from graspaff.trials import Trial

__all__ = ["GroundTruth", "grasp_ground_truth", "simulate_trials", "trial_counts"]

DEFAULT_SEED = 2009
DEFAULT_TRIALS = 758


@dataclass(frozen=True)
class GroundTruth:
    """The generating network's stability CPT.

    ``parents`` are variable names; ``cpt`` maps a tuple of 0-based parent codes (in
    ``parents`` order) to the distribution over the effect's states.
    """

    effect: str
    parents: tuple[str, ...]
    cpt: dict[tuple[int, ...], tuple[float, ...]]
    overrides: dict[tuple[int, ...], str]

    def describe(self, schema: Schema) -> str:
        """A readable table of the CPT (the ``--print-truth`` output)."""
        ev = schema.variable(self.effect)
        pv = [schema.variable(p) for p in self.parents]
        head = " ".join(f"{p.name:>15}" for p in pv) + "  " + " ".join(f"{s.name:>9}" for s in ev.states)
        lines = [f"Ground truth: P({self.effect} | {', '.join(self.parents)}); "
                 f"every other variable is intervened and has no parents.",
                 "Objects: the schema's catalog; actions: every grasp x probe, 3-10 times each.",
                 "", head, "-" * len(head)]
        for key, dist in self.cpt.items():
            row = " ".join(f"{v.states[c].name:>15}" for v, c in zip(pv, key))
            row += "  " + " ".join(f"{x:9.3f}" for x in dist)
            if key in self.overrides:
                row += "   <- " + self.overrides[key]
            lines.append(row)
        return "\n".join(lines)


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


# Effects of the ordinal-logistic grip quality; texture and rigidity dominate (thesis 4.5).
_TEXTURE = {"smooth": -6.0, "normal": 1.0, "textured": 5.5}
_RIGIDITY = {"hard": -4.5, "normal": 0.75, "soft": 5.0}
# Height x grasp: large grasps suit tall objects, small grasps short ones.
_HEIGHT_GRASP = {
    "short": {"large-power": -3.5, "small-power": 3.0, "large-precision": -4.0, "small-precision": 2.5},
    "tall": {"large-power": 4.5, "small-power": -3.0, "large-precision": 2.5, "small-precision": -5.0},
}
_CUT_KEEP, _CUT_STABLE = 1.0, -0.6  # P(not lost) = σ(q + 1.0), P(stable) = σ(q - 0.6)

# Parent configurations (height, rigidity, texture) set by hand, per grasp.
_OVERRIDES = {
    ("short", "normal", "smooth"): ("dvd, cube: lost except under the large power grasp", {
        "large-power": (0.15, 0.60, 0.25), "small-power": (0.04, 0.11, 0.85),
        "large-precision": (0.03, 0.07, 0.90), "small-precision": (0.03, 0.09, 0.88)}),
    ("tall", "normal", "normal"): ("pump: mostly stable", {
        "large-power": (0.84, 0.12, 0.04), "small-power": (0.84, 0.09, 0.07),
        "large-precision": (0.84, 0.15, 0.01), "small-precision": (0.45, 0.30, 0.25)}),
    ("short", "hard", "normal"): ("brush, drumsticks, taperoll: mostly lost", {
        "large-power": (0.15, 0.45, 0.40), "small-power": (0.30, 0.17, 0.53),
        "large-precision": (0.255, 0.245, 0.50), "small-precision": (0.20, 0.30, 0.50)}),
    ("short", "hard", "smooth"): ("marker, bubbles: small precision grasp is best", {
        "large-power": (0.10, 0.25, 0.65), "small-power": (0.25, 0.25, 0.50),
        "large-precision": (0.08, 0.22, 0.70), "small-precision": (0.62, 0.23, 0.15)}),
    ("tall", "soft", "normal"): ("softball: large precision grasp is best", {
        "large-power": (0.55, 0.30, 0.15), "small-power": (0.35, 0.35, 0.30),
        "large-precision": (0.80, 0.15, 0.05), "small-precision": (0.30, 0.35, 0.35)}),
    ("tall", "hard", "normal"): ("spindle, specbox: large power grasp is best", {
        "large-power": (0.80, 0.15, 0.05), "small-power": (0.20, 0.30, 0.50),
        "large-precision": (0.40, 0.35, 0.25), "small-precision": (0.10, 0.25, 0.65)}),
}


def grasp_ground_truth(schema: Schema) -> GroundTruth:
    """The documented ground truth for the thesis grasp schema (see the module docstring)."""
    needed = ("height", "rigidity", "texture", "grasp", "stability")
    missing = [n for n in needed if n not in schema.names]
    if missing:
        raise GraspaffError(f"the simulator's ground truth is written for the grasp schema; "
                            f"schema {schema.name!r} lacks {', '.join(missing)}: import your own "
                            f"trials with 'graspaff store import CSV --schema FILE' instead")
    parents = ("height", "rigidity", "texture", "grasp")
    pv = [schema.variable(p) for p in parents]
    ev = schema.variable("stability")
    order = [ev.code_of(s) for s in ("stable", "unstable", "lost")]
    cpt: dict[tuple[int, ...], tuple[float, ...]] = {}
    notes: dict[tuple[int, ...], str] = {}
    for h in pv[0].states:
        for r in pv[1].states:
            for t in pv[2].states:
                for g in pv[3].states:
                    key = (pv[0].code_of(h.name), pv[1].code_of(r.name), pv[2].code_of(t.name),
                           pv[3].code_of(g.name))
                    over = _OVERRIDES.get((h.name, r.name, t.name))
                    if over:
                        notes[key] = over[0]
                        s, u, lost = over[1][g.name]
                    else:
                        q = _TEXTURE[t.name] + _RIGIDITY[r.name] + _HEIGHT_GRASP[h.name][g.name]
                        keep, s = _sigmoid(q + _CUT_KEEP), _sigmoid(q + _CUT_STABLE)
                        u, lost = keep - s, 1.0 - keep
                    dist = [0.0] * ev.card
                    for code, p in zip(order, (s, u, lost)):
                        dist[code] = round(p, 6)
                    cpt[key] = tuple(dist)
    return GroundTruth("stability", parents, cpt, notes)


def trial_counts(n_objects: int, n_actions: int, total: int, lo: int, hi: int,
                 rng: random.Random) -> list[list[int]]:
    """Repetitions per (object, action): each in [lo, hi], summing to ``total``."""
    cells = n_objects * n_actions
    if not (cells * lo <= total <= cells * hi):
        raise GraspaffError(f"cannot spread {total} trials over {n_objects} objects x "
                            f"{n_actions} actions with {lo}..{hi} repetitions each "
                            f"(possible: {cells * lo}..{cells * hi})")
    counts = [lo] * cells
    free = [k for k in range(cells)]
    for _ in range(total - cells * lo):
        k = rng.randrange(len(free))
        counts[free[k]] += 1
        if counts[free[k]] == hi:
            free[k] = free[-1]
            free.pop()
    return [counts[o * n_actions:(o + 1) * n_actions] for o in range(n_objects)]


def simulate_trials(schema: Schema, *, seed: int = DEFAULT_SEED, n_trials: int = DEFAULT_TRIALS,
                    min_reps: int = 3, max_reps: int = 10,
                    truth: GroundTruth | None = None) -> list[Trial]:
    """Sample a trial set: catalog objects x every action, ``min_reps``..``max_reps`` each.

    Trials are grouped by object (as an operator would run them) with actions shuffled
    within an object; ids run from 1.
    """
    if not schema.catalog:
        raise GraspaffError(f"schema {schema.name!r} has no object catalog to simulate")
    truth = truth or grasp_ground_truth(schema)
    rng = random.Random(seed)
    actions = _action_codes(schema)
    counts = trial_counts(len(schema.catalog), len(actions), n_trials, min_reps, max_reps, rng)
    effect = schema.index(truth.effect)
    pidx = [schema.index(p) for p in truth.parents]
    trials: list[Trial] = []
    for obj, row in zip(schema.catalog, counts):
        plan = [a for a, c in zip(actions, row) for _ in range(c)]
        rng.shuffle(plan)
        for action in plan:
            codes = [0] * schema.n
            for i, c in zip(schema.object_vars, obj.features):
                codes[i] = c
            for i, c in zip(schema.action_vars, action):
                codes[i] = c
            codes[effect] = draw_state(rng, truth.cpt[tuple(codes[i] for i in pidx)])
            trials.append(Trial(codes=tuple(codes), object=obj.name, trial_id=len(trials) + 1))
    return trials


def draw_state(rng: random.Random, dist) -> int:
    """One state drawn from ``dist`` with one ``rng.random()`` (the last state when rounding
    leaves the cumulative sum short of the uniform draw)."""
    u, acc = rng.random(), 0.0
    for k, p in enumerate(dist):
        acc += p
        if u < acc:
            return k
    return len(dist) - 1


def _action_codes(schema: Schema) -> list[tuple[int, ...]]:
    out: list[tuple[int, ...]] = [()]
    for i in schema.action_vars:
        out = [a + (c,) for a in out for c in range(schema.variables[i].card)]
    return out
