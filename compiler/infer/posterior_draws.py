"""Posterior draws of a network's CPTs for the credible intervals
(:mod:`graspaff.compiler.infer.uncertainty`): the interval's own prior (Jeffreys' for the
desired-vs-not proportion), the counts it is added to, the population prior of a goal row
with no trials (empirical Bayes over the tried rows), and one draw of the CPTs of some nodes.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.learn.params import Network

__all__ = ["POPULATION_GRID", "SHARED_SHARE"]

# Concentrations (pseudo-trials) a trial-less goal row's population prior is chosen among.
POPULATION_GRID = np.geomspace(0.5, 512.0, 31)
# The share of the draws in which a node's trial-less rows share one prior draw (the others:
# one draw each), see _draw_network: half and half, as the trials cannot tell.
SHARED_SHARE = 0.5


def _pseudo_counts(net: Network, i: int, prior_count: float) -> np.ndarray | float:
    """The interval prior's pseudo-counts of node ``i``'s cells: ``prior_count`` per cell,
    except the goal, whose rows get ``prior_count`` on the desired state and as much again
    spread evenly over the others — Jeffreys' Beta(½, ½) for the desired-vs-not proportion
    the interval is about, where ½ per cell would make it Beta(½, (r − 1)/2), skewed
    towards 0 (a 3-state goal: Beta(k + ½, n − k + 1))."""
    schema = net.schema
    if i != schema.goal_index or schema.cards[i] < 2:
        return prior_count
    r = schema.cards[i]
    out = np.full(r, prior_count / (r - 1))
    out[schema.goal_state] = prior_count
    return out


def _interval_posterior(net: Network, i: int, prior_count: float) -> np.ndarray:
    """Node ``i``'s interval posterior: the counts plus the interval prior's pseudo-counts
    (:func:`_pseudo_counts`), BDeu's α taken out (a network fitted without a recorded α: its
    posterior, every cell at least those pseudo-counts)."""
    post = np.asarray(net.posteriors[i], dtype=np.float64)
    pseudo = _pseudo_counts(net, i, prior_count)
    if net.prior_alphas is None:
        out = np.maximum(post, pseudo)
    else:
        # the counts may be fractional (design weighting), never negative: clip rounding only
        out = np.maximum(post - net.prior_alphas[i], 0.0) + pseudo
    return _zeroed(net, i, out)


def _zeroed(net: Network, i: int, cells: np.ndarray) -> np.ndarray:
    """``cells`` (node ``i``'s, child last) with the node's structural zeros set to 0: a
    state no row can take (:attr:`Network.reach`) gets no pseudo-count in any draw."""
    k = net.schema.cards[i] if net.reach is None else net.reach[i]
    if k >= net.schema.cards[i]:
        return cells
    out = np.array(cells, dtype=np.float64)     # a copy: callers pass broadcast views
    out[..., k:] = 0.0
    return out


def _population_prior(net: Network, prior_count: float) -> dict[int, np.ndarray]:
    """``{goal: pseudo-counts}`` for the goal's rows with no trials: what the goal's tried
    rows look like — the pooled share ``μ`` of the desired state and a concentration ``c``
    fitted by maximum beta-binomial likelihood over the tried rows' counts (empirical Bayes;
    ``c`` on :data:`POPULATION_GRID`), ``μc`` on the desired state and ``(1 − μ)c`` spread
    over the others as the tried rows spread them. Empty without tried rows. A row with no
    trials is one more row of the same family; Jeffreys' prior (``prior_count``), kept for
    rows with trials, would claim any probability in [0, 1] as likely for it."""
    from scipy.special import betaln
    schema = net.schema
    g, s = schema.goal_index, schema.goal_state
    if net.posteriors is None:
        return {}
    counts = _interval_posterior(net, g, prior_count) - _pseudo_counts(net, g, prior_count)
    counts = counts.reshape(-1, counts.shape[-1])
    n = counts.sum(axis=-1)
    tried = counts[n > 0]
    if len(tried) < 2 or tried[:, s].sum() <= 0 or tried[:, s].sum() >= tried.sum():
        return {}
    nt, k = tried.sum(axis=-1)[:, None], tried[:, s][:, None]
    mu = float(k.sum() / nt.sum())
    c = POPULATION_GRID[None, :]
    ll = (betaln(k + mu * c, nt - k + (1 - mu) * c) - betaln(mu * c, (1 - mu) * c)).sum(axis=0)
    best = float(POPULATION_GRID[int(np.argmax(ll))])
    others = tried.sum(axis=0)
    others[s] = 0.0
    share = others / others.sum() if others.sum() > 0 else np.ones_like(others) / max(len(others) - 1, 1)
    share[s] = 0.0
    out = (1 - mu) * best * share
    out[s] = mu * best
    return {g: np.maximum(out, 1e-3)}


def _draw_network(net: Network, rng: np.random.Generator, nodes, prior_count: float,
                  empty: dict | None = None) -> Network:
    """One posterior draw of the CPTs of ``nodes`` (the others keep their means).

    The rows of a node with no trials at all share one draw of their prior (``empty``: the
    node's prior for such rows, e.g. :func:`_population_prior`; else the interval prior) in
    half of the draws and are drawn independently in the other half: a trial-less row says
    nothing of its own, and whether untried combinations are alike (a smooth truth: shared)
    or not (independent) is not in the trials; independent draws alone average out in any
    answer that sums over several such rows (an unknown feature marginalised over untried
    combinations), a confidence no trial supports."""
    if net.posteriors is None:
        raise ValueError(f"network {net.name!r} has no parameter posterior (hand-made CPTs)")
    cpts = list(net.cpts)
    for i in nodes:
        post = _interval_posterior(net, i, prior_count)
        pseudo = _zeroed(net, i, np.broadcast_to(_pseudo_counts(net, i, prior_count),
                                                 post.shape[-1:]))
        is_empty = np.all(post <= pseudo + 1e-12, axis=-1)
        prior = (empty or {}).get(i)
        if prior is not None and is_empty.any():
            post = post.copy()
            post[is_empty] = prior
            pseudo = prior
        g = rng.standard_gamma(post)
        if is_empty.any() and rng.random() < SHARED_SHARE:
            g[is_empty] = rng.standard_gamma(pseudo)
        tot = g.sum(axis=-1, keepdims=True)
        # Gamma draws of tiny shapes can all underflow to 0 (a prior_count near 0): such a
        # row keeps its posterior mean rather than becoming 0/0.
        ok = tot > 0
        mean = post / post.sum(axis=-1, keepdims=True)
        cpts[i] = np.where(ok, g / np.where(ok, tot, 1.0), mean)
    return Network(name=net.name, method=net.method, schema=net.schema, parents=net.parents,
                   cpts=tuple(cpts), settings=net.settings, reach=net.reach)
