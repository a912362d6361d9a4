"""Simulated trials for a schema with measured features, from a documented truth whose own
thresholds are hidden from the learner (``graspaff simulate`` on such a schema).

The truth (``--print-truth`` prints it), all drawn from ``random.Random(seed)``:

* **Objects.** ``n_objects`` objects ``obj01``, ``obj02``, …; each has a code per discrete
  object feature (uniform) and a *true value* per measured feature, uniform over the middle
  96 % of its declared range.
* **Hidden thresholds.** Per measured feature with K states, K − 1 thresholds of the truth,
  uniform in the middle 70 % of the range and at least 10 % of it apart; they are *not* the
  schema's cut points (the schema's ``cuts``, if any, code the CSV; a build that learns cut
  points must find the truth's). The truth's level of an object is its true value binned by
  them (:func:`graspaff.runtime.table.bins.bin_value`).
* **Outcome.** The goal's distribution is a softmax over its states of a sum of effects:
  per measured level and goal state, per discrete feature code and goal state, per action
  and goal state, and per (measured level, first action variable) pair — the interaction
  that makes a grasp suit a size. Effects are normal, scale 1.25: strong enough that the levels matter,
  weak enough that no outcome is certain (a gripper fails now and then at any size).
* **Trials.** Each trial takes the next object of a shuffled round and an action uniformly
  at random; the robot *measures* each measured feature as the true value plus normal noise
  of ``noise`` (default 1 %) of the range, clipped into the range, and the outcome is drawn
  from the truth at the object's true levels (the world acts on what is, not on what was
  measured).

Standard library only, like the grasp simulator: the same seed gives the same file.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from graspaff.errors import GraspaffError
from graspaff.runtime.table.bins import bin_value
from graspaff.schema import Schema
from graspaff.simulate import draw_state
from graspaff.trials import Trial

__all__ = ["MeasuredTruth", "fresh_objects", "measured_truth", "simulate_measured"]

DEFAULT_OBJECTS = 30
DEFAULT_NOISE = 0.01
_EFFECT = 1.25


@dataclass(frozen=True)
class MeasuredTruth:
    """The generating world of a measured schema (see the module docstring).

    ``thresholds``: per measured variable index, the truth's own cut points; ``objects``:
    (name, discrete codes per object variable (None where measured), true values per object
    variable (None where discrete)); ``effects``: name → list of per-goal-state effects."""

    schema: Schema
    thresholds: dict[int, tuple[float, ...]]
    objects: tuple[tuple[str, tuple, tuple], ...]
    effects: dict[tuple, tuple[float, ...]]
    noise: float

    def level(self, var: int, value: float) -> int:
        m = self.schema.variables[var].measure
        return bin_value(min(max(value, m.lo), m.hi), self.thresholds[var], m.lo, m.hi)

    def distribution(self, levels: dict[int, int], codes: dict[int, int],
                     action: tuple[int, ...]) -> tuple[float, ...]:
        """P(goal | the object's true levels and discrete codes, the action)."""
        s = self.schema
        r = s.variables[s.goal_index].card
        logit = [0.0] * r
        first = action[0] if action else 0
        for key in ([("m", i, c) for i, c in levels.items()]
                    + [("d", i, c) for i, c in codes.items()]
                    + [("a", k, c) for k, c in enumerate(action)]
                    + [("x", i, c, first) for i, c in levels.items()]):
            for g, e in enumerate(self.effects[key]):
                logit[g] += e
        top = max(logit)
        w = [math.exp(x - top) for x in logit]
        z = sum(w)
        return tuple(x / z for x in w)

    def describe(self) -> str:
        s = self.schema
        lines = [f"measured truth for schema {s.name!r} (noise {self.noise:.1%} of each range)"]
        for i, th in self.thresholds.items():
            v = s.variables[i]
            lines.append(f"  {v.name}: hidden thresholds {', '.join(f'{t:.3f}' for t in th)} "
                         f"{v.measure.unit} (range {v.measure.lo:g}..{v.measure.hi:g})")
        lines.append(f"  {len(self.objects)} objects; outcome {s.goal}: softmax of effects "
                     f"(scale {_EFFECT:g}) per level, code, action and level x first action")
        return "\n".join(lines)


def measured_truth(schema: Schema, *, seed: int, n_objects: int = DEFAULT_OBJECTS,
                   noise: float = DEFAULT_NOISE) -> MeasuredTruth:
    """Draw the truth (thresholds, objects, effects) for ``schema`` from ``seed``."""
    if not schema.measured_vars:
        raise GraspaffError(f"schema {schema.name!r} has no measured feature")
    if n_objects < 1:
        raise GraspaffError("the measured simulator needs at least 1 object")
    rng = random.Random(seed)
    thresholds = {}
    for i in schema.measured_vars:
        v = schema.variables[i]
        lo, hi = v.measure.lo, v.measure.hi
        w = hi - lo
        for _ in range(10_000):
            th = sorted(rng.uniform(lo + 0.15 * w, hi - 0.15 * w) for _ in range(v.card - 1))
            gaps = [b - a for a, b in zip([lo + 0.05 * w] + th, th + [hi - 0.05 * w])]
            if min(gaps, default=w) >= 0.1 * w:
                break
        thresholds[i] = tuple(th)
    objects = _draw_objects(schema, rng, n_objects)
    r = schema.variables[schema.goal_index].card
    effects: dict[tuple, tuple[float, ...]] = {}

    def draw(key):
        effects[key] = tuple(rng.gauss(0.0, _EFFECT) for _ in range(r))

    first = schema.variables[schema.action_vars[0]].card
    for i in schema.object_vars:
        v = schema.variables[i]
        for c in range(v.card):
            draw(("m" if v.measure is not None else "d", i, c))
            if v.measure is not None:
                for a in range(first):
                    draw(("x", i, c, a))
    for k, i in enumerate(schema.action_vars):
        for c in range(schema.variables[i].card):
            draw(("a", k, c))
    return MeasuredTruth(schema, thresholds, tuple(objects), effects, float(noise))


def _draw_objects(schema: Schema, rng: random.Random, n_objects: int, first: int = 1) -> tuple:
    objects = []
    for k in range(n_objects):
        codes, values = [], []
        for i in schema.object_vars:
            v = schema.variables[i]
            if v.measure is not None:
                w = v.measure.hi - v.measure.lo
                values.append(rng.uniform(v.measure.lo + 0.02 * w, v.measure.hi - 0.02 * w))
                codes.append(None)
            else:
                values.append(None)
                codes.append(rng.randrange(v.card))
        objects.append((f"obj{k + first:02d}", tuple(codes), tuple(values)))
    return tuple(objects)


def fresh_objects(truth: MeasuredTruth, *, seed: int, n_objects: int) -> MeasuredTruth:
    """The same world (thresholds, effects, noise) with ``n_objects`` new objects drawn the
    same way: held-out trials of objects nobody tried (what measured features are for)."""
    from dataclasses import replace
    rng = random.Random(seed * 104729 + 3)
    return replace(truth, objects=_draw_objects(truth.schema, rng, n_objects,
                                                first=len(truth.objects) + 1))


def _actions(schema: Schema) -> list[tuple[int, ...]]:
    out: list[tuple[int, ...]] = [()]
    for i in schema.action_vars:
        out = [a + (c,) for a in out for c in range(schema.variables[i].card)]
    return out


def simulate_measured(truth: MeasuredTruth, *, seed: int, n_trials: int) -> list[Trial]:
    """``n_trials`` trials of ``truth``'s objects (see the module docstring); codes of the
    measured features are the schema's binning of the measured (noisy) values."""
    s = truth.schema
    rng = random.Random(seed * 7919 + 17)
    actions = _actions(s)
    order: list[int] = []
    trials = []
    goal = s.goal_index
    for t in range(n_trials):
        if not order:
            order = list(range(len(truth.objects)))
            rng.shuffle(order)
        name, dcodes, tvalues = truth.objects[order.pop()]
        action = actions[rng.randrange(len(actions))]
        codes = [0] * s.n
        values: list[float | None] = [None] * s.n
        levels, discrete = {}, {}
        for k, i in enumerate(s.object_vars):
            v = s.variables[i]
            if v.measure is not None:
                w = v.measure.hi - v.measure.lo
                x = tvalues[k] + rng.gauss(0.0, truth.noise * w)
                x = min(max(x, v.measure.lo), v.measure.hi)
                x = round(x, 3)                    # what a sensor driver reports
                values[i] = x
                codes[i] = v.bin(x)
                levels[i] = truth.level(i, tvalues[k])
            else:
                codes[i] = dcodes[k]
                discrete[i] = dcodes[k]
        for i, c in zip(s.action_vars, action):
            codes[i] = c
        codes[goal] = draw_state(rng, truth.distribution(levels, discrete, action))
        trials.append(Trial(codes=tuple(codes), object=name, trial_id=t + 1,
                            values=tuple(values)))
    return trials
