"""Leave-one-object-out scoring of a structure's answers: the held-out cells the strength
``m`` of :mod:`graspaff.compiler.infer.extrapolation` is fitted on.

Every tried object in turn is removed, a network is fitted on the other objects, and the
removed object's own counts ``k`` of ``n`` per action are set beside what that network
answers for it (:func:`loo_cells`); :func:`strength_posterior` scores them under the
beta-binomial of strength ``m``. Two kinds of fold:

* the structure's own (its parents kept): how well *that* DAG predicts objects it was not
  fitted on. But the DAG was chosen on every object, the held-out one included, so with
  few objects it wins precisely because the objects agree under it, and its own folds
  flatter it (gen3 seed 4000: DP's goal given one feature, ``m`` ≈ 30, novel entries
  covered 40 %);
* nested (:func:`nested_cells`): the goal's parents re-chosen in every fold on the fold's
  trials alone, by the exact search restricted to the goal's family
  (:func:`~graspaff.compiler.learn.bdeu.best_family`, BDeu): what a held-out object meets
  from a structure whose choice never saw it.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.elimination import ancestral_closure
from graspaff.compiler.infer.inference import query_axes, stability_compact, support_compact
from graspaff.compiler.infer.misfit import own_cells
from graspaff.compiler.infer.posterior_draws import _draw_network, _interval_posterior, _population_prior
from graspaff.compiler.infer.uncertainty import _exact_axes
from graspaff.compiler.learn.bdeu import best_family
from graspaff.compiler.learn.params import Network, fit_network

__all__ = ["ANSWER_DRAWS", "MAX_HELD_OUT", "NESTED_MAX_PARENTS", "STRENGTH_GRID", "held_out_objects", "loo_cells",
           "median_index", "nested_cells", "strength_posterior"]

# The strengths m (pseudo-trials) the posterior is over: log-spaced from "the DAG says
# little" to "the DAG is the answer" (beyond ~10^4 the intervals no longer change).
STRENGTH_GRID = np.geomspace(0.25, 16384.0, 33)

# At most this many tried objects are held out (evenly spread over them, deterministic).
MAX_HELD_OUT = 64

# The nested folds re-choose the goal's parents among the saturated ones, at most this many
# (the grasp truth has 4; the exact search over them is 99 families on the grasp schema).
NESTED_MAX_PARENTS = 4


def held_out_objects(data: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """``(picked, group)``: the indices of the distinct tried objects held out (all, or
    :data:`MAX_HELD_OUT` evenly spread), and each trial's object index."""
    objs = data.values[:, list(data.schema.object_vars)]
    uniq, group = np.unique(objs, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    pick = np.arange(len(uniq))
    if len(pick) > MAX_HELD_OUT:
        pick = np.unique(np.linspace(0, len(uniq) - 1, MAX_HELD_OUT).round().astype(int))
    return pick, group


def loo_cells(data: Dataset, base: Network, prior_count: float, parents_for=None):
    """``(n, k, p, v, untried, object)`` per held-out (object, action) cell: its own trials,
    the DAG's answer fitted without the object, that answer's variance and which held-out
    object it is. ``parents_for(rest)``: the structure to fit in each fold (default: the
    base's own, chosen on every object — :func:`nested_cells` passes a re-chosen one). With
    support left (``untried`` 0): the fitted goal row's mean and posterior variance (where
    the answer is not one row, the goal given an effect: the answer and the variance of
    :func:`_drawn_answers`). Without (``untried`` 1, only where the answer is one row): what
    the draws give such a row, the population prior of the rows without trials (its mean and
    variance, :func:`~graspaff.compiler.infer.posterior_draws._population_prior`)."""
    schema = data.schema
    g, s = schema.goal_index, schema.goal_state
    q = query_axes(schema)
    n_obj = len(schema.object_vars)
    pts, n, k = own_cells(data)
    pick, group = held_out_objects(data)
    out = []
    for o in pick:
        keep = np.flatnonzero(group != o)
        if keep.size == 0:
            continue
        rest = data.subset(keep)
        parents = base.parents if parents_for is None else parents_for(rest)
        net = fit_network(rest, parents, name=base.name, method=base.method,
                          ess=base.settings.get("ess"), counts=base.settings.get("counts", "design"))
        stab, sup = stability_compact(net), support_compact(net, rest)
        obj = data.values[np.flatnonzero(group == o)[0], list(schema.object_vars)]
        mine = np.flatnonzero((pts[:, :n_obj] == obj).all(axis=1))
        pa_axes = _exact_axes(net)
        post = _interval_posterior(net, g, prior_count) if pa_axes is not None else None
        pop = _population_prior(net, prior_count).get(g) if post is not None else None
        drawn = _drawn_answers(net, prior_count, int(o)) if post is None else None
        for c in mine:
            pt = pts[c]
            if sup.at(pt) <= 0:
                if pop is not None:
                    mu, tot = pop[s] / pop.sum(), pop.sum()
                    out.append((n[c], k[c], mu, mu * (1 - mu) / (tot + 1.0), 1.0, o))
                continue
            p = float(stab.at(pt)[s])
            v = 0.0
            if drawn is not None:
                v = float(np.var([d.at(pt)[s] for d in drawn]))
            elif post is not None:
                row = post[tuple(int(pt[q.index(pa)]) for pa in net.parents[g])]
                a, tot = row[s], row.sum()
                v = a * (tot - a) / (tot * tot * (tot + 1.0))
            out.append((n[c], k[c], p, v, 0.0, o))
    return np.array(out, dtype=np.float64).reshape(-1, 6)


# Posterior draws per fold for the variance of an answer that is not one goal row.
ANSWER_DRAWS = 64


def _drawn_answers(net: Network, prior_count: float, seed: int):
    """:data:`ANSWER_DRAWS` answers (:func:`stability_compact`) of posterior draws of
    ``net``'s goal and its ancestors beyond the object/action variables (effects between),
    each from its interval posterior: where the goal's parents include an effect the answer
    sums over that effect's rows and is not one goal row, and its fitted uncertainty is
    there all the same (gen8 seed 5010: with it left out, the rows' sampling error was read
    as objects disagreeing, m = 32 on the true parents). Deterministic per fold (``seed``)."""
    schema = net.schema
    q = set(query_axes(schema))
    nodes = sorted(i for i in ancestral_closure(net.parents, (schema.goal_index,)) if i not in q)
    rng = np.random.default_rng([33, seed])
    return [stability_compact(_draw_network(net, rng, nodes, prior_count))
            for _ in range(ANSWER_DRAWS)]


def nested_cells(data: Dataset, base: Network, saturated: Network, prior_count: float,
                 structure_ess: float) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """``(cells, chosen)``: :func:`loo_cells` with the goal's parents re-chosen in every
    fold, on the fold's trials alone (:func:`~graspaff.compiler.learn.bdeu.best_family`
    over the saturated goal parents and the base's own, at most
    :data:`NESTED_MAX_PARENTS`, BDeu at ``structure_ess``): what the held-out object meets
    from a structure whose choice never saw it; ``chosen``: the goal parents each fold
    chose. The other nodes keep the base's parents (they do not move the goal's answer
    unless they are its parents between, which the caller's cache key then holds)."""
    schema = data.schema
    g = schema.goal_index
    cands = tuple(sorted(set(saturated.parents[g]) | set(base.parents[g])))
    chosen: list[tuple[int, ...]] = []

    def parents_for(rest: Dataset):
        rows = rest.values[~rest.intervened[:, g]]
        pa = list(base.parents)
        pa[g] = best_family(rows, schema.cards, g, cands, structure_ess, NESTED_MAX_PARENTS)
        chosen.append(pa[g])
        return tuple(pa)
    return loo_cells(data, base, prior_count, parents_for), chosen


def strength_posterior(cells: np.ndarray) -> tuple[np.ndarray, float]:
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


def median_index(w: np.ndarray) -> int:
    """The grid index of the posterior ``w``'s median."""
    return int(np.searchsorted(np.cumsum(w), 0.5))
