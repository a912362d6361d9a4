"""The stored choice's values for a table: :mod:`trial_value`'s ``V`` at every extended
(object point, action), as the ``gain`` :func:`~graspaff.compiler.infer.next_trial.next_compact`
quantises and chooses from.

* Candidates: every known object point × every known action (dense over the object and
  action axes). An *unknown* object feature gets the average of its states' values,
  weighted by that feature's frequency in the trials (uniform without trials): the robot
  that cannot tell the feature gets the expected value of the trial.
* Queries (what the robot will be asked): the catalog's objects × every action, or, with
  no catalog, the object points seen in the trials × every action (the whole grid while
  there are none).
* Structures: a single network's families are averaged over the parent sets' posterior
  (:func:`~graspaff.compiler.infer.trial_value.choice_families`, under the schema's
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
from graspaff.compiler.infer.trial_value import (ChoiceSettings, choice_candidates,
                                                 choice_families, configurations,
                                                 evidence_values, fluid_values, goal_marginal,
                                                 plugin_labels, relevant_effects, trial_values)

__all__ = ["MAX_POINTS", "grid_size", "value_compact"]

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


def _network_values(net, values: np.ndarray, settings: ChoiceSettings) -> np.ndarray:
    schema = net.schema
    cards, g = schema.cards, schema.goal_index
    objs = _grid([cards[v] for v in schema.object_vars])
    acts = _grid([cards[v] for v in schema.action_vars])
    cand = _points(schema, objs, acts)
    query = _points(schema, _queries(schema, values, objs), acts)
    order = relevant_effects(schema.effect_vars, g, net.parents)
    mids = [e for e in order if e != g]
    cpt = lambda e: net.cpts[e]   # noqa: E731
    c_codes, c_prob = configurations(cards, mids, net.parents, cpt, cand)
    q_codes, q_prob = configurations(cards, mids, net.parents, cpt, query)
    allowed = np.asarray(schema.allowed_edges(True), dtype=bool)
    roles = dict(goal=g, object_vars=schema.object_vars, action_vars=schema.action_vars,
                 effect_vars=schema.effect_vars, parents=net.parents, allowed=allowed)
    ess = float(net.settings.get("ess", 0.1 * max(len(values), 1)))
    fams = choice_families(values, cards, settings=settings, **roles)
    v = settings.variance * trial_values(values, cards, fams, ess, c_codes, c_prob, q_codes, q_prob)
    if settings.plugin > 0 and len(cand) <= MAX_PLUGIN_POINTS:
        counts = {e: (np.asarray(net.posteriors[e], float) - net.prior_alphas[e]).reshape(-1, cards[e])
                  for e in order}
        roots = tuple(schema.object_vars) + tuple(schema.action_vars)
        est = dict(parents=net.parents, order=order, cards=cards, ess=settings.plugin_ess,
                   roots=roots, m=settings.plugin_m if settings.plugin_points else None)
        lc, lp = plugin_labels(values, counts, points=cand, **est)
        qc, qp = plugin_labels(values, counts, points=query, **est)
        v = v + settings.plugin * fluid_values(counts, net.parents, order, cards, ess, g, lc, lp,
                                               query, goal_marginal(qc, qp, g, cards[g]))
    if settings.evidence > 0:
        cands = choice_candidates(cards, **roles)
        v = v + settings.evidence * len(query) * evidence_values(
            values, cards, {e: net.parents[e] for e in order}, cands, ess, c_codes, c_prob,
            settings.max_parents)
    # the bias term can be negative (a label that moves the answers away from the estimate)
    return np.maximum(v, 0.0).reshape(tuple(cards[x] for x in query_axes(schema)))


def value_compact(model, values: np.ndarray, settings: ChoiceSettings = ChoiceSettings()) -> Compact:
    """``V`` (bits, summed over the query points) at every extended (object, action) point
    over all query axes; row shape ``(1,)``. ``values``: the trials' codes ``(N, n)``."""
    schema = model.schema
    values = np.asarray(values, dtype=np.int64).reshape(-1, schema.n)
    members = model.members if hasattr(model, "members") else ((1.0, model),)
    v = sum(w * _network_values(m, values, settings) for w, m in members)
    n_obj = len(schema.object_vars)
    for k, var in enumerate(schema.object_vars):       # the unknown slot of each feature
        freq = np.bincount(values[:, var], minlength=schema.cards[var]).astype(float)
        freq = freq / freq.sum() if freq.sum() else np.full(schema.cards[var], 1 / schema.cards[var])
        unknown = np.tensordot(v, freq, axes=([k], [0]))
        v = np.concatenate([v, np.expand_dims(unknown, k)], axis=k)
    for k in range(n_obj, v.ndim):                      # actions: known ones only are read
        pad = list(v.shape)
        pad[k] = 1
        v = np.concatenate([v, np.zeros(pad)], axis=k)
    return Compact(tuple(range(v.ndim)), np.ascontiguousarray(v)[..., None], len(query_axes(schema)))
