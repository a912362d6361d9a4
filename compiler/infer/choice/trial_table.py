"""The stored choice's values for a table: :mod:`trial_value`'s ``V`` at every extended
(object point, action), as the ``gain`` :func:`~graspaff.compiler.infer.choice.next_trial.next_compact`
quantises and chooses from.

* Candidates: every known object point × every known action (dense over the object and
  action axes). An *unknown* object feature gets the average of its states' values,
  weighted by that feature's frequency in the trials (uniform without trials): the robot
  that cannot tell the feature gets the expected value of the trial.
* Queries (what the robot will be asked): the catalog's objects × every action, or, with
  no catalog, the object points seen in the trials × every action (the whole grid while
  there are none).
* Structures: a single network's families are averaged over the parent sets' posterior
  (:func:`~graspaff.compiler.infer.choice.trial_value.choice_families`, under the schema's
  layering); an ensemble (``bma``, ``dpmcmc``: DAGs drawn from the posterior) averages its
  members' values with their weights, each member doing the same.
* Prior: the network's own parameter ESS (``settings["ess"]``); its counts are its
  posteriors less its prior pseudo-counts.
* The bias term (``plugin``) on grids of at most :data:`MAX_PLUGIN_POINTS` points.

When the dense grid is above :data:`MAX_POINTS` the values are not computed and the caller
keeps the information gain (recorded as ``choice: "gain"`` in the table's settings).
"""

from __future__ import annotations

import itertools

import numpy as np

from graspaff.compiler.infer.inference import Compact, query_axes
from graspaff.compiler.infer.choice.trial_value import (ChoiceSettings, choice_candidates,
                                                 choice_families, configurations,
                                                 evidence_values, fluid_values, goal_marginal,
                                                 plugin_labels, relevant_effects, trial_values)

__all__ = ["KEEP_WEIGHT", "MAX_POINTS", "grid_size", "network_values", "stored_values",
           "value_compact"]

MAX_POINTS = 1 << 16        # object points × actions the values are computed at
MAX_PLUGIN_POINTS = 1 << 13  # ... and the bias term (one loss per distinct update) at


def _grid(cards) -> np.ndarray:
    return np.array(list(itertools.product(*[range(c) for c in cards])), dtype=np.int64).reshape(
        -1, len(cards))


def grid_size(schema) -> int:
    return int(np.prod([schema.cards[v] for v in query_axes(schema)], dtype=np.int64))


def _points(schema, objs: np.ndarray, acts: np.ndarray) -> np.ndarray:
    out = np.zeros((len(objs) * len(acts), schema.n), dtype=np.int64)
    out[:, list(schema.object_vars)] = np.repeat(objs, len(acts), axis=0)
    out[:, list(schema.action_vars)] = np.tile(acts, (len(objs), 1))
    return out


def _queries(schema, values: np.ndarray, objs_grid: np.ndarray) -> np.ndarray:
    cat = [tuple(o.features) for o in schema.catalog
           if all(f is not None and f >= 0 for f in o.features)]
    if cat:
        return np.array(cat, dtype=np.int64)          # each object is asked: no dedupe
    if len(values):
        return np.unique(values[:, list(schema.object_vars)], axis=0)
    return objs_grid


KEEP_WEIGHT = 0.01          # a parent set this probable keeps its features' axes
MAX_NEXT_POINTS = 1024      # extended object points the block may span (default budget)


def network_values(schema, values: np.ndarray, parents, cpt_of, ess: float,
                   settings: ChoiceSettings, *, counts: dict | None = None,
                   queries: np.ndarray | None = None) -> tuple[np.ndarray, set]:
    """``V`` over the dense known grid ``(*object cards, *action cards)`` of one network
    (``parents``, ``cpt_of(e)``, parameter ``ess``; ``counts`` its family counts, for the
    bias term) and the object variables it must be stored along: the goal's object
    ancestors and the features of every parent set of weight ≥ :data:`KEEP_WEIGHT`.
    ``queries``: the object points asked (default :func:`_queries`)."""
    cards, g = schema.cards, schema.goal_index
    objs = _grid([cards[v] for v in schema.object_vars])
    acts = _grid([cards[v] for v in schema.action_vars])
    cand = _points(schema, objs, acts)
    asked = _queries(schema, values, objs) if queries is None else np.asarray(queries, np.int64)
    query = _points(schema, asked, acts)
    order = relevant_effects(schema.effect_vars, g, parents)
    mids = [e for e in order if e != g]
    c_codes, c_prob = configurations(cards, mids, parents, cpt_of, cand)
    q_codes, q_prob = configurations(cards, mids, parents, cpt_of, query)
    allowed = np.asarray(schema.allowed_edges(True), dtype=bool)
    roles = dict(goal=g, object_vars=schema.object_vars, action_vars=schema.action_vars,
                 effect_vars=schema.effect_vars, parents=parents, allowed=allowed)
    fams = choice_families(values, cards, settings=settings, **roles)
    v = settings.variance * trial_values(values, cards, fams, ess, c_codes, c_prob, q_codes, q_prob)
    if settings.plugin > 0 and counts is not None and len(cand) <= MAX_PLUGIN_POINTS:
        roots = tuple(schema.object_vars) + tuple(schema.action_vars)
        est = dict(parents=parents, order=order, cards=cards, ess=settings.plugin_ess,
                   roots=roots, m=settings.plugin_m if settings.plugin_points else None)
        lc, lp = plugin_labels(values, counts, points=cand, **est)
        qc, qp = plugin_labels(values, counts, points=query, **est)
        v = v + settings.plugin * fluid_values(counts, parents, order, cards, ess, g, lc, lp,
                                               query, goal_marginal(qc, qp, g, cards[g]))
    if settings.evidence > 0:
        cands = choice_candidates(cards, **roles)
        v = v + settings.evidence * len(query) * evidence_values(
            values, cards, {e: parents[e] for e in order}, cands, ess, c_codes, c_prob,
            settings.max_parents)
    roots = set(schema.object_vars) | set(schema.action_vars)
    keep = {p for e in order for p in parents[e] if p in schema.object_vars}
    for alts in fams.values():
        for s, w in alts:
            if set(s) != roots and w >= KEEP_WEIGHT * (1.0 - settings.balance):
                keep |= {p for p in s if p in schema.object_vars}
    # the bias term can be negative (a label that moves the answers away from the estimate)
    return np.maximum(v, 0.0).reshape(tuple(cards[x] for x in query_axes(schema))), keep


def _freq(values: np.ndarray, var: int, card: int) -> np.ndarray:
    f = np.bincount(values[:, var], minlength=card).astype(float) if len(values) else np.zeros(card)
    return f / f.sum() if f.sum() else np.full(card, 1.0 / card)


def stored_values(schema, values: np.ndarray, grids: list[tuple[float, np.ndarray, set]],
                  max_points: int = MAX_NEXT_POINTS) -> Compact:
    """The weighted members' grids marginalised onto the union of their kept object axes
    (another feature averaged with its frequency in the trials, as an unknown one), an
    unknown slot appended per kept feature (the same average) and one per action (never
    read): the ``gain`` :func:`next_compact` takes. Row shape ``(1,)``. Features outside
    the kept ones are added, those along which the value varies most first, while the
    extended object points stay within ``max_points`` (the table's size budget)."""
    n_obj = len(schema.object_vars)
    keep = set().union(*(k for _, _, k in grids))
    v = sum(w * grid for w, grid, _ in grids)
    # more features while the block stays small: by how much the value varies along each
    # (the balanced share and the evidence vary along features no parent set has yet)
    spread = {}
    for k, var in enumerate(schema.object_vars):
        if var not in keep:
            spread[var] = float(np.abs(v - v.mean(axis=k, keepdims=True)).mean())
    size = int(np.prod([schema.cards[x] + 1 for x in keep], dtype=np.int64))
    for var in sorted(spread, key=lambda x: (-spread[x], x)):
        if size * (schema.cards[var] + 1) <= max_points and spread[var] > 0:
            keep = keep | {var}
            size *= schema.cards[var] + 1
    axes = [k for k, var in enumerate(schema.object_vars) if var in keep]
    for k in reversed(range(n_obj)):                    # average the dropped features out
        var = schema.object_vars[k]
        if var not in keep:
            v = np.tensordot(v, _freq(values, var, schema.cards[var]), axes=([k], [0]))
    for pos, k in enumerate(axes):                      # the unknown slot of each kept one
        var = schema.object_vars[k]
        unknown = np.tensordot(v, _freq(values, var, schema.cards[var]), axes=([pos], [0]))
        v = np.concatenate([v, np.expand_dims(unknown, pos)], axis=pos)
    for k in range(len(axes), v.ndim):                  # actions: known ones only are read
        pad = list(v.shape)
        pad[k] = 1
        v = np.concatenate([v, np.zeros(pad)], axis=k)
    all_axes = tuple(axes) + tuple(range(n_obj, n_obj + len(schema.action_vars)))
    return Compact(all_axes, np.ascontiguousarray(v)[..., None], len(query_axes(schema)))


def value_compact(model, values: np.ndarray, settings: ChoiceSettings = ChoiceSettings(),
                  max_points: int = MAX_NEXT_POINTS) -> Compact:
    """``V`` (bits, summed over the query points) at every extended (object, action) point,
    over the object axes the members keep and every action axis; row shape ``(1,)``.
    ``values``: the trials' codes ``(N, n)``."""
    schema = model.schema
    values = np.asarray(values, dtype=np.int64).reshape(-1, schema.n)
    members = model.members if hasattr(model, "members") else ((1.0, model),)
    grids = []
    for w, net in members:
        # the family counts feed only the plug-in term (a bench policy, off by default)
        counts = {e: (np.asarray(net.posteriors[e], float) - net.prior_alphas[e]).reshape(
                  -1, schema.cards[e]) for e in schema.effect_vars} if settings.plugin > 0 else None
        ess = float(net.settings.get("ess", 0.1 * max(len(values), 1)))
        grid, keep = network_values(schema, values, net.parents, lambda e, n=net: n.cpts[e], ess,
                                    settings, counts=counts)
        grids.append((w, grid, keep))
    return stored_values(schema, values, grids, max_points)
