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
drawn in proportion to their weight times the marginal likelihood of their goal family with
each row uniform a priori (:func:`family_evidence`, :func:`evidence_weights`).

A structure's own folds flatter it: it was chosen on every object, the held-out one
included (:mod:`graspaff.compiler.infer.held_out`). *Nested* folds re-choose the goal's
parents without the held-out object; where they keep the structure in fewer than
:data:`NESTED_KEPT` of the folds (its choice hinges on single objects), its cells with no
trials of their own — novel objects, all extrapolation — take the smaller ``m`` of its own
and the nested folds (:meth:`Hierarchy.novel_strength`); cells with trials of their own keep
the structure's ``m`` (their own counts check it). In half the draws those cells share one
quantile (:func:`comonotone_rows`), so an entry that averages them over an unknown feature
keeps their error instead of averaging it away.

Cost: one parameter fit and one answer of the DAG per tried object and distinct structure,
plus one exact search of the goal's family and one fit per tried object for the nested
folds (once per build), capped at :data:`MAX_HELD_OUT` objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.held_out import (MAX_HELD_OUT, NESTED_MAX_PARENTS, STRENGTH_GRID,
                                              held_out_objects, loo_cells, median_index,
                                              nested_cells, strength_posterior)
from graspaff.compiler.infer.inference import Compact, query_axes, support_compact
from graspaff.compiler.infer.posterior_draws import SHARED_SHARE
from graspaff.compiler.learn.params import Network
from graspaff.compiler.settings import DEFAULT_SETTINGS

__all__ = ["Hierarchy", "MAX_HELD_OUT", "NESTED_KEPT", "NESTED_MAX_PARENTS", "STRENGTH_GRID", "comonotone_rows",
           "evidence_weights", "family_evidence", "fit_hierarchies", "fit_hierarchy", "hierarchy_settings"]



# A structure the nested search re-chooses in at least this share of the folds (its choice
# does not hinge on single objects) keeps its own m at its novel cells.
NESTED_KEPT = 0.5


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
            predicts objects it was not fitted on (:func:`evidence_weights` uses it where a
            structure's goal family is not inside the saturated one).
        novel_weights: the posterior of ``m`` at the cells with no trials of their own whose
            structure row has trials (novel objects): ``weights``, or the nested folds' where
            the structure's choice hinges on single objects and those give the smaller ``m``
            (:func:`fit_hierarchy`). ``None`` (no nested folds scored): ``weights``.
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
    novel_weights: np.ndarray | None = None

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

    def novel_strength(self) -> float:
        """The ``m`` of the cells with no trials of their own (whose structure row has
        trials): the mode of :attr:`novel_weights`. Such a cell is all extrapolation, and
        where the structure's choice hinges on single objects its own folds cannot say how
        far it carries: it was chosen on the same objects."""
        w = self.weights if self.novel_weights is None else self.novel_weights
        return float(self.strengths[int(np.argmax(w))])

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
        ``m`` at :meth:`strength` where the structure's row has trials (at
        :meth:`novel_strength` in its cells without trials of their own) and drawn from the
        untried rows' posterior where it has none (whether the population of tried rows
        extends to a row no object tried is checked only on the few rows one object tried,
        a selected set: with that ``m`` at its mode too, k2's novel entries covered 86.5 %),
        the other ancestral ``nodes`` from their posteriors.

        In :data:`~graspaff.compiler.infer.posterior_draws.SHARED_SHARE` of the draws the
        cells without trials of their own that the structure pools into one row share one
        quantile (:func:`comonotone_rows`; one uniform per row): each keeps its own
        marginal, but they err together. An entry with an unknown feature the structure
        does not use averages such cells; their truths differ by what the structure left
        out, often nothing, and independent draws averaged that error away (gen3 seeds
        5000–5011: unknown-feature entries 80–82 % independent, 84–85 % with every such
        cell at one quantile; that also over-covered the grasp schema's, 97.4 %)."""
        sat = self.saturated
        g = sat.schema.goal_index
        m = self.strength()
        p = _on_parents(structure_answer, self.prior_axes(), sat)
        own = counts.sum(axis=-1) > 0
        if self.novel_weights is not None:
            m = np.where(own, m, self.novel_strength())
        if self.untried is not None and self.untried.any():
            m_u = float(self.strengths[rng.choice(self.strengths.size, p=self.untried_weights)])
            m = np.where(self.untried, m_u, m)
        m = np.asarray(m, dtype=np.float64)
        alpha = np.maximum((m[..., None] if m.ndim else m) * p + counts, 1e-12)
        gam = rng.standard_gamma(alpha)
        tot = gam.sum(axis=-1, keepdims=True)
        mean = alpha / alpha.sum(axis=-1, keepdims=True)
        theta = np.where(tot > 0, gam / np.where(tot > 0, tot, 1.0), mean)
        if not own.all() and rng.random() < SHARED_SHARE:
            # one quantile per row of the structure: the cells it pools err together
            _, row = np.unique(p[~own], axis=0, return_inverse=True)
            u = rng.random(int(row.max()) + 1)
            theta[~own] = comonotone_rows(alpha[~own], sat.schema.goal_state,
                                          u[np.asarray(row).ravel()])
        net = draw_network(sat, rng, [i for i in nodes if i != g], prior_count)
        cpts = list(net.cpts)
        cpts[g] = theta
        return Network(name=sat.name, method=sat.method, schema=sat.schema, parents=sat.parents,
                       cpts=tuple(cpts), settings=sat.settings, reach=sat.reach)


def comonotone_rows(alpha: np.ndarray, state: int, u) -> np.ndarray:
    """Rows ``(R, K)`` of probabilities, row ``r`` with ``P(state)`` at the ``u`` (or
    ``u[r]``) quantile of its Dirichlet ``alpha[r]``'s marginal, ``Beta(α_state, Σα −
    α_state)`` (aggregation), the other states sharing the rest in proportion to their α:
    with ``u`` uniform, each row's ``P(state)`` has its own Dirichlet's marginal, and the
    rows given one ``u`` move together."""
    from scipy.special import betaincinv
    a_s = np.maximum(alpha[:, state], 1e-12)
    a_r = np.maximum(alpha.sum(axis=-1) - alpha[:, state], 1e-12)
    th = betaincinv(a_s, a_r, u)
    rest = alpha.sum(axis=-1) - alpha[:, state]
    out = alpha / np.where(rest > 0, rest, 1.0)[:, None] * (1.0 - th)[:, None]
    out[:, state] = th
    return out


def hierarchy_settings(members: list[tuple[float, Hierarchy]]) -> dict:
    """What the table records of the strengths: ``strength``, the ``m`` the heaviest drawn
    structure uses (:meth:`Hierarchy.strength`); the posteriors of the (weight, hierarchy) of
    each drawn structure mixed by weight (median and 90 % range of ``m``); the objects held
    out and cells scored for the network's own structure (the first); how many distinct
    structures had ``m`` fitted; and ``strength_novel``, the heaviest structure's ``m`` at
    the cells without trials of their own (:meth:`Hierarchy.novel_strength`) where the
    nested folds were scored."""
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
    if top.novel_weights is not None:
        out["strength_novel"] = round(top.novel_strength(), 3)
    return out


def family_evidence(h: Hierarchy, net: Network) -> float | None:
    """The log marginal likelihood of ``net``'s goal family on the trials with every row's
    goal distribution uniform a priori (Dirichlet(1, …, 1) per row, Cooper and Herskovits'
    K2 metric), from the counts of ``h``'s saturated family summed over the parents ``net``
    leaves out; ``None`` where ``net``'s goal has a parent outside the saturated family (an
    effect between). The goal's parents here are intervened object and action variables, so
    the score need not be likelihood-equivalent, and with a uniform prior per row a family's
    rows are not made near-deterministic a priori as its rows multiply (BDeu at a fixed ESS
    gives each of ``q`` rows ``ESS / q``)."""
    from scipy.special import gammaln
    g = h.saturated.schema.goal_index
    sat = list(h.saturated.parents[g])
    if any(p not in sat for p in net.parents[g]):
        return None
    counts = h.goal_counts()
    drop = tuple(i for i, p in enumerate(sat) if p not in net.parents[g])
    rows = (counts.sum(axis=drop) if drop else counts).reshape(-1, counts.shape[-1])
    k = rows.shape[1]
    return float((gammaln(k) - gammaln(k + rows.sum(axis=1))
                  + gammaln(1.0 + rows).sum(axis=1)).sum())


def evidence_weights(members, hierarchies: list[Hierarchy]) -> list[float]:
    """The drawn structures' weights (``members``: (weight, network)) times the marginal
    likelihood of each one's goal family (:func:`family_evidence`), normalised: a Bayes
    factor, so a bootstrap DAG that keeps the parent the network's own structure dropped is
    drawn in proportion to how much better it explains the trials, not to how often the
    resamples found it. Where a structure's goal family is not inside the saturated one,
    its held-out evidence (:attr:`Hierarchy.evidence`, a pseudo-Bayes factor of how well it
    predicts objects it was not fitted on) instead; the weights unchanged where the
    structures did not score the same cells either."""
    w = np.array([float(x) for x, _ in members])
    fam = [family_evidence(h, net) for h, (_, net) in zip(hierarchies, members)]
    if all(f is not None for f in fam):
        e = np.array(fam)
    elif len({h.scored for h in hierarchies}) != 1 or hierarchies[0].scored == 0:
        return (w / w.sum()).tolist()
    else:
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


def fit_hierarchy(data: Dataset, base: Network, saturated: Network | None, *,
                  prior_count: float = 0.5, nested=None) -> Hierarchy | None:
    """The hierarchy of ``base`` over ``saturated`` (``None`` when there is none: no
    saturated family, or one whose goal parents are not all object/action variables — an
    engineered topology with an effect between). Without a held-out cell with support left
    to fit ``m`` on, every strength on the grid is equally likely. The cells whose row of
    ``base`` has no trials get their own ``m`` (``untried_weights``), fitted on the held-out
    cells whose row no other object tried: whether such a row is like the tried rows'
    population is a claim of its own, checked on the trials like the structure's.

    ``nested`` (``(cells, chosen)`` of :func:`nested_cells`, the same for every structure of
    a build): held-out cells scored under a goal family re-chosen without the held-out
    object. ``base`` was chosen on every object, the held-out one included, so its own
    folds flatter it (the structure won because the objects agree under it). Where the
    folds re-choose ``base``'s goal parents in fewer than :data:`NESTED_KEPT` of them, the
    novel cells (no trials of their own) take the posterior of ``m`` with the smaller mode
    (``novel_weights``) and the untried rows the one with the smaller median; a structure
    whose choice does not hinge on single objects keeps its own ``m`` everywhere."""
    if saturated is None or base.posteriors is None or saturated.prior_alphas is None:
        return None
    q = query_axes(data.schema)
    if any(p not in q for p in saturated.parents[data.schema.goal_index]):
        return None       # engineered goal parents beyond the object/action variables
    every = loo_cells(data, base, prior_count)
    cells, untried = every[every[:, 4] == 0], every[every[:, 4] == 1]
    w, ev = strength_posterior(cells)
    w_u, ev_u = strength_posterior(untried)
    w_novel = None
    if nested is not None:
        nested, chosen = nested
        mine = tuple(sorted(base.parents[data.schema.goal_index]))
        kept = np.mean([tuple(c) == mine for c in chosen]) if chosen else 0.0
        w_novel = w
        if kept < NESTED_KEPT:
            w_n, _ = strength_posterior(nested[nested[:, 4] == 0])
            w_novel = w_n if np.argmax(w_n) < np.argmax(w) else w
            wu_n, _ = strength_posterior(nested[nested[:, 4] == 1])
            if median_index(wu_n) < median_index(w_u):
                w_u = wu_n
    mask = _untried_cells(data, base, saturated)
    return Hierarchy(saturated, STRENGTH_GRID, w, int(len(held_out_objects(data)[0])),
                     int(len(cells)), untried_weights=w_u, untried=mask if mask.any() else None,
                     evidence=ev + ev_u, scored=int(len(every)), novel_weights=w_novel)


def _untried_cells(data: Dataset, base: Network, saturated: Network) -> np.ndarray:
    """The saturated cells whose ``base`` goal row has no trials (its support is 0)."""
    sup = support_compact(base, data)
    comp = Compact(sup.axes, sup.values[..., None], sup.n_axes)
    return _on_parents(comp, _prior_axes(saturated), saturated)[..., 0] <= 0


def _shared_nested(data, base, saturated, prior_count, structure_ess, cache):
    """:func:`~graspaff.compiler.infer.held_out.nested_cells` once per (saturated goal
    parents, the base's goal parents between, settings) in ``cache``; ``None`` where there
    is no hierarchy."""
    if base.posteriors is None or saturated.prior_alphas is None or any(
            p not in query_axes(data.schema) for p in saturated.parents[data.schema.goal_index]):
        return None
    g = data.schema.goal_index
    q = query_axes(data.schema)
    # the goal's parents beyond the object/action variables (effects between) are candidates
    # too, and their own families (the base's) then move the answer
    between = tuple(p for p in base.parents[g] if p not in q)
    key = ("nested", tuple(saturated.parents[g]), between,
           tuple(base.parents) if between else None, base.settings.get("ess"),
           base.settings.get("counts", "design"), prior_count, structure_ess)
    if key not in cache:
        cache[key] = nested_cells(data, base, saturated, prior_count, structure_ess)
    return cache[key]


def fit_hierarchies(data: Dataset, members, saturated: Network | None, *,
                    prior_count: float = 0.5, cache: dict | None = None,
                    structure_ess: float = DEFAULT_SETTINGS.structure_ess) -> list[Hierarchy] | None:
    """One :func:`fit_hierarchy` per drawn structure (``members``: (weight, network) pairs,
    the structures the intervals average over), aligned with ``members``; ``None`` where
    there is no hierarchy. Each structure gets its *own* ``m``: a bootstrap DAG that has the
    parent the network dropped extrapolates well and keeps its answer (large ``m``), while
    the network's own structure leans on the cells' trials (small ``m``) — one ``m`` fitted
    on the network's structure alone would widen every draw as if all were wrong. ``cache``
    (goal family's parents, ESS, counts → hierarchy) shares fits between the networks of a
    build, whose bootstrap DAGs coincide; only ``m``'s posterior is shared, each network
    keeps its own saturated family). The nested folds
    (:func:`~graspaff.compiler.infer.held_out.nested_cells`, the goal's family re-chosen by
    BDeu at ``structure_ess``) are scored once per build and shared by the structures."""
    if saturated is None:           # no hierarchy for this network (nor a cached fit for it)
        return None
    cache = {} if cache is None else cache
    out, mine = [], {}
    for _, net in members:
        key = (tuple(tuple(sorted(pa)) for pa in net.parents), net.settings.get("ess"),
               net.settings.get("counts", "design"), prior_count, structure_ess)
        if key not in mine:
            if key not in cache:
                cache[key] = fit_hierarchy(data, net, saturated, prior_count=prior_count,
                                           nested=_shared_nested(data, net, saturated, prior_count,
                                                                 structure_ess, cache))
            h = cache[key]
            mine[key] = None if h is None else (h if h.saturated is saturated else Hierarchy(
                saturated, h.strengths, h.weights, h.held_out, h.cells, h.untried_weights,
                h.untried, h.evidence, h.scored, h.novel_weights))
        out.append(mine[key])
    return None if any(h is None for h in out) else out
