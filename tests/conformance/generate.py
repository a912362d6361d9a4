"""Seeded random schemas, ground truths and trial sets for the conformance suite.

Everything here is standard library only (``random.Random``) and deterministic: the same
seed and limits give the same TOML text, the same truth and the same trials on every
platform and Python version, so a failing seed can be quoted and replayed.

The public functions:

* :func:`random_schema_toml` / :func:`random_schema` — a schema of ``seed``: 1–4 object
  features, 1–3 action variables, 1–3 effects, 2–6 states each, the variables in a shuffled
  order (actions before, between and after objects; effects anywhere), the goal one of the
  effects (a random goal state, PDA weights sometimes), the goal's parents in the truth an
  effect sometimes (that effect then sits in a lower layer), an engineered topology sometimes
  (``[structure.engineered]``), a K2 order sometimes, a catalog of named objects sometimes
  (written as code lists, state-name lists or feature tables), state labels sometimes.
* :func:`random_truth` — the ground-truth network of a schema and seed: parents per effect
  (objects, actions, and for the goal possibly an effect) and a CPT per effect.
* :func:`random_trials` — ``n`` trials drawn from that truth: objects from the catalog (named)
  and off the catalog (unnamed), actions at random, effects sampled in topological order.
* :func:`random_queries` — object points with unknowns (``None``) and actions, for answers.
* :func:`true_goal_probability` — the truth's P(goal state | action, object) at a full point.
* :func:`write_case` — schema TOML and trial CSV written into a folder (for the CLI).

``limits`` (keyword arguments of :func:`random_schema_toml`, all optional) bound the space:
see :data:`DEFAULT_LIMITS`. ``order`` forces a class of variable order: ``"shuffle"``
(default), ``"action_first"`` (an action variable declared before every object) or
``"object_first"`` (objects, actions, effects, the grasp schema's order).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from graspaff.schema import Schema, parse_schema
from graspaff.trials import Trial, write_trials_csv

__all__ = ["DEFAULT_LIMITS", "Truth", "random_queries", "random_schema", "random_schema_toml",
           "random_trials", "random_truth", "true_goal_probability", "write_case"]

DEFAULT_LIMITS = {
    "objects": (1, 4),        # object features
    "actions": (1, 3),        # action variables
    "effects": (1, 3),        # effect variables
    "states": (2, 6),         # states per variable
    "max_object_points": 360, # product of the object features' states
    "max_actions": 36,        # product of the action variables' states
    "max_truth_parents": 3,   # object/action parents of one effect in the truth
    "order": "shuffle",       # shuffle | action_first | object_first
}

# Syllables for names that never collide with the CSV's bookkeeping columns.
_SYL = ("ka", "lo", "mi", "ne", "ru", "sa", "ti", "vo", "ze", "pa", "qu", "bi", "do", "fe", "gu")


def _rng(*parts) -> random.Random:
    """A generator seeded by a string of the parts (stable: no ``hash()`` randomisation)."""
    return random.Random("/".join(str(p) for p in parts))


def _name(rng: random.Random, taken: set[str], prefix: str) -> str:
    while True:
        name = prefix + "".join(rng.choice(_SYL) for _ in range(2))
        if name not in taken:
            taken.add(name)
            return name


def _limits(overrides: dict) -> dict:
    unknown = set(overrides) - set(DEFAULT_LIMITS)
    if unknown:
        raise TypeError(f"unknown limit {sorted(unknown)[0]!r}; known: {', '.join(DEFAULT_LIMITS)}")
    return DEFAULT_LIMITS | overrides


def _cards(rng: random.Random, count: int, lo: int, hi: int, cap: int) -> list[int]:
    """``count`` state counts in lo..hi whose product is at most ``cap`` (shrunk if needed)."""
    cards = [rng.randint(lo, hi) for _ in range(count)]
    while math.prod(cards) > cap:
        k = max(range(count), key=lambda i: cards[i])
        if cards[k] <= 2:
            break
        cards[k] -= 1
    return cards


def _order(rng: random.Random, roles: list[str], how: str) -> list[int]:
    """A declaration order of the variables (indices into ``roles``)."""
    idx = list(range(len(roles)))
    if how == "object_first":
        rank = {"object": 0, "action": 1, "effect": 2}
        return sorted(idx, key=lambda i: (rank[roles[i]], i))
    rng.shuffle(idx)
    if how == "action_first":
        first = next(i for i in idx if roles[i] == "action")
        idx.remove(first)
        idx.insert(0, first)
    elif how != "shuffle":
        raise ValueError(f"order must be shuffle, action_first or object_first, not {how!r}")
    return idx


def _toml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_list(items: Sequence) -> str:
    return "[" + ", ".join(_toml_str(x) if isinstance(x, str) else str(x) for x in items) + "]"


def random_schema_toml(seed: int, **limits) -> str:
    """The TOML text of the random schema of ``seed`` (see the module docstring)."""
    lim = _limits(limits)
    rng = _rng("schema", seed, sorted(lim.items()))
    n_obj = rng.randint(*lim["objects"])
    n_act = rng.randint(*lim["actions"])
    n_eff = rng.randint(*lim["effects"])
    lo, hi = lim["states"]
    obj_cards = _cards(rng, n_obj, lo, hi, lim["max_object_points"])
    act_cards = _cards(rng, n_act, lo, hi, lim["max_actions"])
    eff_cards = [rng.randint(lo, hi) for _ in range(n_eff)]
    taken: set[str] = set()
    roles = ["object"] * n_obj + ["action"] * n_act + ["effect"] * n_eff
    cards = obj_cards + act_cards + eff_cards
    names = [_name(rng, taken, {"object": "o", "action": "a", "effect": "e"}[r]) for r in roles]
    states = [[f"{names[i]}{chr(ord('A') + k)}" if rng.random() < 0.5 else f"s{k + 1}x"
               for k in range(c)] for i, c in enumerate(cards)]
    effects = [i for i, r in enumerate(roles) if r == "effect"]
    goal = rng.choice(effects)
    # The goal depends on another effect in the truth sometimes: that effect is layer 2, the
    # goal layer 3, so a layered learner may draw the edge.
    mediator = None
    if len(effects) > 1 and rng.random() < 0.5:
        mediator = rng.choice([e for e in effects if e != goal])
    layers = {i: 1 for i in range(len(roles))}
    for e in effects:
        layers[e] = 2
    if mediator is not None:
        layers[goal] = 3
    order = _order(rng, roles, lim["order"])

    lines = ["# generated by tests/conformance/generate.py", "[schema]",
             f"name = {_toml_str(f'gen{seed}')}",
             f"description = {_toml_str(f'random schema of seed {seed}')}", "", "[goal]",
             f"variable = {_toml_str(names[goal])}"]
    gstate = rng.randrange(cards[goal])
    lines.append(f"state = {_toml_str(states[goal][gstate])}" if rng.random() < 0.7
                 else f"state = {gstate + 1}")
    if rng.random() < 0.5:
        weights = [rng.choice((-4, -2, -1, 0, 1, 2)) for _ in range(cards[goal])]
        weights[gstate] = 3
        lines.append("weights = { " + ", ".join(f"{_toml_str(s)} = {w}" for s, w in
                                               zip(states[goal], weights)) + " }")
    if rng.random() < 0.3:
        lines.append(f"pea_prior = {_toml_str(rng.choice(('design', 'uniform')))}")
    lines += ["", "[structure]"]
    if rng.random() < 0.3:
        k2 = [names[i] for i in order]
        rng.shuffle(k2)
        lines.append(f"k2_order = {_toml_list(k2)}")
    if rng.random() < 0.4:
        inputs = [i for i, r in enumerate(roles) if r != "effect"]
        lines.append("[structure.engineered]")
        for e in effects:
            pa = rng.sample(inputs, rng.randint(1, len(inputs)))
            if e == goal and mediator is not None and rng.random() < 0.5:
                pa.append(mediator)
            lines.append(f"{names[e]} = {_toml_list([names[i] for i in sorted(pa)])}")
    for i in order:
        lines += ["", "[[variable]]", f"name = {_toml_str(names[i])}", f"role = {_toml_str(roles[i])}"]
        if roles[i] == "effect" or rng.random() < 0.3:
            lines.append(f"layer = {layers[i]}")
        lines.append(f"states = {_toml_list(states[i])}")
        if rng.random() < 0.25:
            lines.append(f"labels = {_toml_list([s.upper() + ' label' for s in states[i]])}")
    obj_pos = [i for i in order if roles[i] == "object"]  # the schema's object order
    if rng.random() < 0.6:
        space = math.prod(obj_cards)
        count = rng.randint(1, min(8, space))
        points: set[tuple[int, ...]] = set()
        while len(points) < count:
            points.add(tuple(rng.randrange(cards[i]) for i in obj_pos))
        style = rng.choice(("codes", "names", "table"))
        lines += ["", "[objects]"]
        for pt in sorted(points):
            oname = _name(rng, taken, "obj")
            if style == "codes":
                value = _toml_list([c + 1 for c in pt])
            elif style == "names":
                value = _toml_list([states[i][c] for i, c in zip(obj_pos, pt)])
            else:
                value = "{ " + ", ".join(f"{names[i]} = {_toml_str(states[i][c])}"
                                         for i, c in zip(obj_pos, pt)) + " }"
            lines.append(f"{oname} = {value}")
    return "\n".join(lines) + "\n"


def random_schema(seed: int, **limits) -> Schema:
    """The random schema of ``seed``, parsed (see :func:`random_schema_toml`)."""
    return parse_schema(random_schema_toml(seed, **limits), source=f"gen{seed}.toml")


@dataclass(frozen=True)
class Truth:
    """A ground-truth network over a schema's variables (indices in schema order).

    ``parents[e]`` lists the parents of effect ``e``; ``cpt[e]`` maps a tuple of parent codes
    (in ``parents[e]`` order) to the distribution over ``e``'s states. Object and action
    variables have no parents (they are intervened). ``order`` is a topological order of the
    effects."""

    parents: dict[int, tuple[int, ...]]
    cpt: dict[int, dict[tuple[int, ...], tuple[float, ...]]]
    order: tuple[int, ...]

    def names(self, schema: Schema) -> dict[str, tuple[str, ...]]:
        """Parents by variable name."""
        return {schema.names[e]: tuple(schema.names[p] for p in pa) for e, pa in self.parents.items()}


def _points(cards: Sequence[int]):
    out: list[tuple[int, ...]] = [()]
    for c in cards:
        out = [p + (k,) for p in out for k in range(c)]
    return out


def _dirichlet(rng: random.Random, k: int, conc: float) -> tuple[float, ...]:
    draws = [max(rng.gammavariate(conc, 1.0), 1e-12) for _ in range(k)]
    total = sum(draws)
    return tuple(d / total for d in draws)


def random_truth(schema: Schema, seed: int, *, max_parents: int | None = None) -> Truth:
    """The ground truth of ``schema`` for data seed ``seed``: each effect gets 1..3 object or
    action parents; an effect in a higher layer than another effect may have it as a parent
    too (the generator puts the goal's mediator one layer below the goal). CPT rows are
    Dirichlet draws of concentration 0.6–2, so rows differ (dependence is real) and some
    outcomes are rare."""
    mp = max_parents or DEFAULT_LIMITS["max_truth_parents"]
    rng = _rng("truth", schema.sha256(), seed)
    inputs = list(schema.object_vars + schema.action_vars)
    effects = sorted(schema.effect_vars, key=lambda e: (schema.variables[e].layer, e))
    parents: dict[int, tuple[int, ...]] = {}
    cpt: dict[int, dict[tuple[int, ...], tuple[float, ...]]] = {}
    for e in effects:
        pa = rng.sample(inputs, rng.randint(1, min(mp, len(inputs))))
        lower = [f for f in effects if schema.variables[f].layer < schema.variables[e].layer]
        if lower and rng.random() < 0.8:
            pa.append(rng.choice(lower))
        pa = tuple(sorted(pa))
        conc = rng.uniform(0.6, 2.0)
        card = schema.variables[e].card
        parents[e] = pa
        cpt[e] = {key: _dirichlet(rng, card, conc)
                  for key in _points([schema.variables[p].card for p in pa])}
    return Truth(parents, cpt, tuple(effects))


def _draw(rng: random.Random, dist: Sequence[float]) -> int:
    u, acc = rng.random(), 0.0
    for k, p in enumerate(dist):
        acc += p
        if u < acc:
            return k
    return len(dist) - 1


def random_trials(schema: Schema, seed: int, n: int, *, truth: Truth | None = None,
                  off_catalog: float = 0.3, n_objects: int | None = None) -> list[Trial]:
    """``n`` trials of ``schema`` drawn from ``truth`` (default: :func:`random_truth` of the
    same seed). With a catalog, a trial is on a catalog object (named) with probability
    ``1 - off_catalog``, else on one of a few off-catalog feature points (unnamed); without
    one, on one of ``n_objects`` (default 3–10) random feature points. Actions are uniform."""
    truth = truth or random_truth(schema, seed)
    rng = _rng("trials", schema.sha256(), seed, n)
    ov, av = schema.object_vars, schema.action_vars
    ocards = [schema.variables[i].card for i in ov]
    k = n_objects or rng.randint(3, 10)
    pool = {tuple(rng.randrange(c) for c in ocards) for _ in range(k)}
    if schema.catalog:  # off-catalog points are other than every catalog object's
        pool -= {o.features for o in schema.catalog}
    pool_list = sorted(pool)
    trials: list[Trial] = []
    for t in range(n):
        if schema.catalog and (not pool_list or rng.random() >= off_catalog):
            obj = rng.choice(schema.catalog)
            name, feats = obj.name, obj.features
        else:
            name, feats = "", rng.choice(pool_list)
        codes = [0] * schema.n
        for i, c in zip(ov, feats):
            codes[i] = c
        for i in av:
            codes[i] = rng.randrange(schema.variables[i].card)
        for e in truth.order:
            codes[e] = _draw(rng, truth.cpt[e][tuple(codes[p] for p in truth.parents[e])])
        trials.append(Trial(codes=tuple(codes), object=name, trial_id=t + 1))
    return trials


def true_goal_probability(schema: Schema, truth: Truth, obj: Sequence[int],
                          action: Sequence[int]) -> float:
    """P(goal = goal state | action, object) under ``truth`` at a full object point (codes in
    the schema's object order) — exact, by enumerating the effects."""
    codes: dict[int, int] = dict(zip(schema.object_vars, obj)) | dict(zip(schema.action_vars, action))
    dist: dict[tuple, float] = {(): 1.0}
    order = truth.order
    for pos, e in enumerate(order):  # joint over the effects so far, as tuples in `order`
        nxt: dict[tuple, float] = {}
        for key, p in dist.items():
            ctx = codes | dict(zip(order[:pos], key))
            row = truth.cpt[e][tuple(ctx[q] for q in truth.parents[e])]
            for s, q in enumerate(row):
                nxt[key + (s,)] = nxt.get(key + (s,), 0.0) + p * q
        dist = nxt
    g = order.index(schema.goal_index)
    return sum(p for key, p in dist.items() if key[g] == schema.goal_state)


def random_queries(schema: Schema, seed: int, n: int, *, unknown: float = 0.3):
    """``n`` (object, action) queries: object codes in schema object order with ``None`` for
    unknown (each feature with probability ``unknown``), action codes in action order."""
    rng = _rng("queries", schema.sha256(), seed, n)
    out = []
    for _ in range(n):
        obj = tuple(None if rng.random() < unknown else rng.randrange(schema.variables[i].card)
                    for i in schema.object_vars)
        act = tuple(rng.randrange(schema.variables[i].card) for i in schema.action_vars)
        out.append((obj, act))
    return out


def write_case(folder: str | Path, seed: int, n_trials: int = 300, *, data_seed: int | None = None,
               names: bool | None = None, **limits) -> tuple[Path, Path]:
    """Write ``schema.toml`` and ``trials.csv`` of ``seed`` into ``folder``; returns both
    paths. The trials use data seed ``data_seed`` (default ``seed``) and are written with
    codes or state names (``names``; default: chosen by the seed)."""
    folder = Path(folder)
    text = random_schema_toml(seed, **limits)
    schema = parse_schema(text, source=f"gen{seed}.toml")
    ds = seed if data_seed is None else data_seed
    trials = random_trials(schema, ds, n_trials)
    if names is None:
        names = _rng("names", seed).random() < 0.5
    sp, tp = folder / "schema.toml", folder / "trials.csv"
    sp.write_text(text)
    write_trials_csv(tp, trials, schema, names=names)
    return sp, tp
