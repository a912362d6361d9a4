"""How far a learned structure's answer carries beyond the cells it was fitted on.

A learned DAG answers an object the robot never tried by pooling the trials of the objects
that share its goal parents' values. Its parameter posterior says how well those pooled rows
are known, not whether pooling is right: where the DAG dropped a parent (the data hid it),
the pooled answer is confident and wrong on every combination that parent splits, tried or
not. The credible intervals therefore draw each cell's probability from a *hierarchical*
model (:func:`~graspaff.compiler.infer.uncertainty.interval_compact` ``hierarchy``):

    θ_cell ~ Dir(m · p_DAG(cell) + N_cell)

over the cells of the *saturated* goal family (the goal given every object and action
variable, or the schema's engineered parents): each cell's own trials ``N_cell`` added to a
prior centred at the DAG's answer ``p_DAG`` (itself drawn from the DAG's posterior) with
strength ``m`` pseudo-trials. A cell with many trials of its own follows them; a cell with
none — a novel object — gets the DAG's answer widened by how far such answers have been off.

``m`` is not guessed: it is fitted on the trials by leave-one-object-out — every tried
object in turn is removed, the DAG's parameters are fitted on the other objects, and the
removed object's own counts ``k`` of ``n`` per action are scored under the beta-binomial
that the model predicts for an object it has not seen (mean ``p_{-o}``, strength ``m``, the
fitted row's own posterior variance added). The posterior over a log-spaced grid of ``m``
(uniform in log m) is kept; the intervals use its mode (type-II maximum likelihood,
:meth:`Hierarchy.strength`). Where the DAG is right the held-out
objects agree with it, ``m`` is large and the intervals are the DAG's own (no wider than
calibration needs); where it is wrong ``m`` is small and every cell leans on its own trials,
the novel ones on a wide prior. This is empirical Bayes with the structure's own answer as
the prior mean (docs/method.md, "How sure: credible intervals").

Every drawn structure (bootstrap DAG, BMA member) gets its own ``m``
(:func:`fit_hierarchies`): a resample that kept the parent the network dropped extrapolates
well and keeps its answer. The cells whose structure row has no trials — where the
structure's answer is the population prior of such rows — get a second ``m`` of their own,
fitted on the held-out cells whose row only their object tried. And the structures are
drawn in proportion to their weight times their held-out evidence (:func:`evidence_weights`).

Cost: one parameter fit and one answer of the DAG per tried object and distinct structure
(not a structure search), capped at :data:`MAX_HELD_OUT` objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.inference import Compact, query_axes, stability_compact, support_compact
from graspaff.compiler.learn.params import Network, fit_network
from graspaff.compiler.infer.misfit import own_cells
from graspaff.compiler.infer.posterior_draws import _interval_posterior, _population_prior
from graspaff.compiler.infer.uncertainty import _exact_axes

__all__ = ["Hierarchy", "MAX_HELD_OUT", "STRENGTH_GRID", "evidence_weights", "fit_hierarchies",
           "fit_hierarchy", "hierarchy_settings"]

# The strengths m (pseudo-trials) the posterior is over: log-spaced from "the DAG says
# little" to "the DAG is the answer" (beyond ~10^4 the intervals no longer change).
STRENGTH_GRID = np.geomspace(0.25, 16384.0, 33)
# At most this many tried objects are held out (evenly spread over them, deterministic).
MAX_HELD_OUT = 64


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """The saturated goal family with a learned structure's answer as its prior.

    Attributes:
        saturated: the network with the goal given the saturated parents, fitted on all
            trials (its goal counts are the cells' own trials).
        strengths: the grid of ``m``; ``weights``: its posterior (sums to 1).
        held_out: objects held out; ``cells``: their (object, action) cells scored.
        untried_weights: the posterior of ``m`` at the cells whose structure row has no
            trials (the structure's answer there is the population prior of such rows),
            fitted on the held-out cells whose row had no other object's trials; ``untried``:
            which saturated cells those are for this structure (saturated goal parents' axes,
            :meth:`prior_axes` order). ``None``: every cell uses ``weights``.
        evidence: the log marginal likelihood of every held-out cell scored (both kinds,
            ``m`` integrated over its prior), ``scored`` of them: how well the structure
            predicts objects it was not fitted on (:func:`evidence_weights`).
    """

    saturated: Network
    strengths: np.ndarray
    weights: np.ndarray
    held_out: int
    cells: int
    untried_weights: np.ndarray | None = None
    untried: np.ndarray | None = None
    evidence: float = 0.0
    scored: int = 0

    def settings(self) -> dict:
        return hierarchy_settings([(1.0, self)])

    def strength(self) -> float:
        """The ``m`` of the cells whose structure row has trials: its posterior mode (type-II
        maximum likelihood, as the population prior's concentration). Where the structure
        is right the held-out likelihood is flat from some ``m`` on and the posterior's
        upper part is only the grid's end, so a drawn ``m`` widened every interval by an
        amount the grid chose (grasp seeds 4000–4011: catalog 96.8–97.3 % drawn, 95.3–96.5 %
        at the mode); where it is wrong the posterior is narrow and the mode is its
        centre. The untried rows' ``m`` stays drawn (:meth:`draw`)."""
        return float(self.strengths[int(np.argmax(self.weights))])

    def goal_counts(self) -> np.ndarray:
        """The saturated goal CPT's own counts (BDeu's α taken out), CPT axes."""
        g = self.saturated.schema.goal_index
        post = np.asarray(self.saturated.posteriors[g], dtype=np.float64)
        return np.maximum(post - self.saturated.prior_alphas[g], 0.0)

    def prior_axes(self) -> tuple[int, ...]:
        """Query axes of the saturated goal parents, in the CPT's (parents') order."""
        return _prior_axes(self.saturated)

    def draw(self, structure_answer: Compact, rng: np.random.Generator, counts: np.ndarray,
             nodes, prior_count: float, draw_network) -> Network:
        """One draw of the saturated network: the goal's cells from ``Dir(m · answer +
        counts)`` (``structure_answer``: the drawn structure's :func:`stability_compact`),
        ``m`` at :meth:`strength` where the structure's row has trials and drawn from the
        untried rows' posterior where it has none (whether the population of tried rows
        extends to a row no object tried is checked only on the few rows one object tried,
        a selected set: with that ``m`` at its mode too, k2's novel entries covered 86.5 %),
        the other ancestral ``nodes`` from their posteriors."""
        sat = self.saturated
        g = sat.schema.goal_index
        m = self.strength()
        p = _on_parents(structure_answer, self.prior_axes(), sat)
        if self.untried is not None and self.untried.any():
            m_u = float(self.strengths[rng.choice(self.strengths.size, p=self.untried_weights)])
            m = np.where(self.untried, m_u, m)[..., None]
        alpha = np.maximum(m * p + counts, 1e-12)
        gam = rng.standard_gamma(alpha)
        tot = gam.sum(axis=-1, keepdims=True)
        mean = alpha / alpha.sum(axis=-1, keepdims=True)
        theta = np.where(tot > 0, gam / np.where(tot > 0, tot, 1.0), mean)
        net = draw_network(sat, rng, [i for i in nodes if i != g], prior_count)
        cpts = list(net.cpts)
        cpts[g] = theta
        return Network(name=sat.name, method=sat.method, schema=sat.schema, parents=sat.parents,
                       cpts=tuple(cpts), settings=sat.settings)


def hierarchy_settings(members: list[tuple[float, Hierarchy]]) -> dict:
    """What the table records of the strengths: ``strength``, the ``m`` the heaviest drawn
    structure uses (:meth:`Hierarchy.strength`); the posteriors of the (weight, hierarchy) of
    each drawn structure mixed by weight (median and 90 % range of ``m``); the objects held
    out and cells scored for the network's own structure (the first); and how many distinct
    structures had ``m`` fitted."""
    first = members[0][1]
    mix = sum(w * h.weights for w, h in members)
    lo, mid, hi = np.interp([0.05, 0.5, 0.95], np.cumsum(mix / mix.sum()),
                            np.log(first.strengths))
    top = max(members, key=lambda wh: wh[0])[1]
    out = {"rule": "each cell Dir(m * structure's answer + own trials), m per structure by "
                   "leave-one-object-out", "held_out": first.held_out, "cells": first.cells,
           "strength": round(top.strength(), 3),
           "strength_median": round(float(np.exp(mid)), 3),
           "strength_90": [round(float(np.exp(lo)), 3), round(float(np.exp(hi)), 3)]}
    distinct = len({id(h) for _, h in members})
    if distinct > 1:
        out["structures"] = distinct
    return out


def evidence_weights(members, hierarchies: list[Hierarchy]) -> list[float]:
    """The drawn structures' weights (``members``: (weight, network)) times each one's
    held-out evidence (:attr:`Hierarchy.evidence`), normalised: a pseudo-Bayes factor of
    how well each predicts the objects it was not fitted on, so a bootstrap DAG that keeps
    the parent the network's own structure dropped is drawn in proportion to how much
    better it predicts, not to how often the resamples found it. The weights unchanged
    where the structures did not score the same cells."""
    w = np.array([float(x) for x, _ in members])
    if len({h.scored for h in hierarchies}) != 1 or hierarchies[0].scored == 0:
        return (w / w.sum()).tolist()
    e = np.array([h.evidence for h in hierarchies])
    w = w * np.exp(e - e.max())
    return (w / w.sum()).tolist()


def _prior_axes(sat: Network) -> tuple[int, ...]:
    """Query axes of ``sat``'s goal parents, in the CPT's (parents') order."""
    q = query_axes(sat.schema)
    return tuple(q.index(p) for p in sat.parents[sat.schema.goal_index])


def _on_parents(comp: Compact, axes: tuple[int, ...], sat: Network) -> np.ndarray:
    """``comp``'s goal rows at the known codes of ``axes`` (in that order), goal states last."""
    schema = sat.schema
    q = query_axes(schema)
    order = sorted(axes)
    known = [schema.cards[q[a]] for a in order]
    # an axis the structure's answer uses beyond the saturated parents (engineered parents
    # that leave a variable out): its unknown code, i.e. that variable marginalised
    extra = [a for a in comp.axes if a not in order]
    values = comp.values[tuple(comp.values.shape[comp.axes.index(a)] - 1 if a in extra
                               else slice(None) for a in comp.axes)]
    comp = Compact(tuple(a for a in comp.axes if a not in extra), values, comp.n_axes)
    full = np.broadcast_to(comp.on_axes(order), tuple(n + 1 for n in known) + comp.row_shape)
    full = full[tuple(slice(0, n) for n in known)]
    perm = [order.index(a) for a in axes]
    return np.transpose(full, perm + [len(axes)])


def _held_out_objects(data: Dataset) -> tuple[np.ndarray, np.ndarray]:
    objs = data.values[:, list(data.schema.object_vars)]
    uniq, group = np.unique(objs, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    pick = np.arange(len(uniq))
    if len(pick) > MAX_HELD_OUT:
        pick = np.unique(np.linspace(0, len(uniq) - 1, MAX_HELD_OUT).round().astype(int))
    return pick, group


def _loo_cells(data: Dataset, base: Network, prior_count: float):
    """``(n, k, p, v, untried)`` per held-out (object, action) cell: its own trials, the
    DAG's answer fitted without the object and that answer's variance. With support left
    (``untried`` 0): the fitted goal row's mean and posterior variance (0 where the answer
    is not one row). Without (``untried`` 1, only where the answer is one row): what the
    draws give such a row, the population prior of the rows without trials (its mean and
    variance, :func:`~graspaff.compiler.infer.posterior_draws._population_prior`)."""
    schema = data.schema
    g, s = schema.goal_index, schema.goal_state
    q = query_axes(schema)
    n_obj = len(schema.object_vars)
    pts, n, k = own_cells(data)
    pick, group = _held_out_objects(data)
    out = []
    for o in pick:
        keep = np.flatnonzero(group != o)
        if keep.size == 0:
            continue
        rest = data.subset(keep)
        net = fit_network(rest, base.parents, name=base.name, method=base.method,
                          ess=base.settings.get("ess"), counts=base.settings.get("counts", "design"))
        stab, sup = stability_compact(net), support_compact(net, rest)
        obj = data.values[np.flatnonzero(group == o)[0], list(schema.object_vars)]
        mine = np.flatnonzero((pts[:, :n_obj] == obj).all(axis=1))
        pa_axes = _exact_axes(net)
        post = _interval_posterior(net, g, prior_count) if pa_axes is not None else None
        pop = _population_prior(net, prior_count).get(g) if post is not None else None
        for c in mine:
            pt = pts[c]
            if sup.at(pt) <= 0:
                if pop is not None:
                    mu, tot = pop[s] / pop.sum(), pop.sum()
                    out.append((n[c], k[c], mu, mu * (1 - mu) / (tot + 1.0), 1.0))
                continue
            p = float(stab.at(pt)[s])
            v = 0.0
            if post is not None:
                row = post[tuple(int(pt[q.index(pa)]) for pa in net.parents[g])]
                a, tot = row[s], row.sum()
                v = a * (tot - a) / (tot * tot * (tot + 1.0))
            out.append((n[c], k[c], p, v, 0.0))
    return np.array(out, dtype=np.float64).reshape(-1, 5)


def fit_hierarchy(data: Dataset, base: Network, saturated: Network | None, *,
                  prior_count: float = 0.5) -> Hierarchy | None:
    """The hierarchy of ``base`` over ``saturated`` (``None`` when there is none: no
    saturated family, or one whose goal parents are not all object/action variables — an
    engineered topology with an effect between). Without a held-out cell with support left
    to fit ``m`` on, every strength on the grid is equally likely. The cells whose row of
    ``base`` has no trials get their own ``m`` (``untried_weights``), fitted on the held-out
    cells whose row no other object tried: whether such a row is like the tried rows'
    population is a claim of its own, checked on the trials like the structure's."""
    if saturated is None or base.posteriors is None or saturated.prior_alphas is None:
        return None
    q = query_axes(data.schema)
    if any(p not in q for p in saturated.parents[data.schema.goal_index]):
        return None       # engineered goal parents beyond the object/action variables
    every = _loo_cells(data, base, prior_count)
    cells, untried = every[every[:, 4] == 0], every[every[:, 4] == 1]
    w, ev = _strength_posterior(cells)
    w_u, ev_u = _strength_posterior(untried)
    mask = _untried_cells(data, base, saturated)
    return Hierarchy(saturated, STRENGTH_GRID, w, int(len(_held_out_objects(data)[0])),
                     int(len(cells)), untried_weights=w_u, untried=mask if mask.any() else None,
                     evidence=ev + ev_u, scored=int(len(every)))


def _untried_cells(data: Dataset, base: Network, saturated: Network) -> np.ndarray:
    """The saturated cells whose ``base`` goal row has no trials (its support is 0)."""
    sup = support_compact(base, data)
    comp = Compact(sup.axes, sup.values[..., None], sup.n_axes)
    return _on_parents(comp, _prior_axes(saturated), saturated)[..., 0] <= 0


def _strength_posterior(cells: np.ndarray) -> tuple[np.ndarray, float]:
    """The posterior of ``m`` on :data:`STRENGTH_GRID` (uniform in log m) from held-out
    cells ``(n, k, p, v, ...)`` (uniform without cells), and the cells' log marginal
    likelihood under that prior."""
    from scipy.special import betaln, gammaln
    grid = STRENGTH_GRID
    logw = np.zeros(grid.size)
    if len(cells):
        n, k, p, v = (cells[:, j][:, None] for j in range(4))
        mu = np.clip(p, 1e-4, 1 - 1e-4)
        var = mu * (1 - mu) / (grid[None, :] + 1.0) + v
        # the strength whose beta has the held-out cell's whole variance (its own m plus the
        # fitted row's uncertainty), at least a tenth of a pseudo-trial
        eff = np.maximum(mu * (1 - mu) / var - 1.0, 0.1)
        a, b = mu * eff, (1 - mu) * eff
        # beta-binomial log pmf of k of n
        ll = (gammaln(n + 1) - gammaln(k + 1) - gammaln(n - k + 1)
              + betaln(k + a, n - k + b) - betaln(a, b))
        logw = ll.sum(axis=0)
    w = np.exp(logw - logw.max())
    return w / w.sum(), float(logw.max() + np.log(w.mean()))


def fit_hierarchies(data: Dataset, members, saturated: Network | None, *,
                    prior_count: float = 0.5, cache: dict | None = None) -> list[Hierarchy] | None:
    """One :func:`fit_hierarchy` per drawn structure (``members``: (weight, network) pairs,
    the structures the intervals average over), aligned with ``members``; ``None`` where
    there is no hierarchy. Each structure gets its *own* ``m``: a bootstrap DAG that has the
    parent the network dropped extrapolates well and keeps its answer (large ``m``), while
    the network's own structure leans on the cells' trials (small ``m``) — one ``m`` fitted
    on the network's structure alone would widen every draw as if all were wrong. ``cache``
    (goal family's parents, ESS, counts → hierarchy) shares fits between the networks of a
    build, whose bootstrap DAGs coincide; only ``m``'s posterior is shared, each network
    keeps its own saturated family)."""
    if saturated is None:           # no hierarchy for this network (nor a cached fit for it)
        return None
    cache = {} if cache is None else cache
    out, mine = [], {}
    for _, net in members:
        key = (tuple(tuple(sorted(pa)) for pa in net.parents), net.settings.get("ess"),
               net.settings.get("counts", "design"), prior_count)
        if key not in mine:
            if key not in cache:
                cache[key] = fit_hierarchy(data, net, saturated, prior_count=prior_count)
            h = cache[key]
            mine[key] = None if h is None else (h if h.saturated is saturated else Hierarchy(
                saturated, h.strengths, h.weights, h.held_out, h.cells, h.untried_weights,
                h.untried, h.evidence, h.scored))
        out.append(mine[key])
    return None if any(h is None for h in out) else out
