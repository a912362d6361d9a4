"""DP+MCMC's convergence rule: several chains of :mod:`graspaff.compiler.learn.mcmc`.

:func:`run_chains`: several chains with independent seeds from *dispersed*
starts — the first at the DP's MAP DAG, the second at the empty graph, the others at random
DAGs (every allowed edge with probability ½ along a random order, within the fan-in) — are
extended in doubling rounds until the *between-chain spread* of every allowed edge
frequency (largest minus smallest chain estimate) is below ``tol`` and, where the exact
answer exists, the pooled frequencies are within ``tol`` of it; or until the per-chain
bound ``max_samples`` or the wall-clock ``budget`` stops sampling (the result says which).
Chains that all started at one DAG would show spread 0 even when stuck; chains that start
apart cannot agree unless they mixed, so the check can fail.

The exact answer (:func:`exact_edge_marginals`): when the allowed edges cannot close a cycle
(the mask is itself a DAG, as with layering and no within-layer edges), every combination
of allowed families is a DAG, the uniform-prior posterior factorises over nodes and each
edge marginal is a ratio of sums over one node's scored families. Otherwise the DP's
marginals (order-modular prior) are the only exact numbers, and they differ from the
sampler's target by the prior: they are recorded beside the result, not used as a verdict.
The pooled estimate averages the chains (equal sample counts).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from graspaff.compiler.learn.mcmc import (MCMCResult, _Chain, _check, _closure, _ordered,
                                          _ticker, _to_masks, _to_parents)

__all__ = ["ChainsResult", "chain_spread", "exact_edge_marginals", "run_chains", "worst_edge"]


def chain_spread(per_chain: np.ndarray) -> np.ndarray:
    """Between-chain spread of each edge frequency: largest minus smallest chain estimate."""
    per_chain = np.asarray(per_chain)
    return per_chain.max(axis=0) - per_chain.min(axis=0)


def worst_edge(values: np.ndarray, allowed: np.ndarray) -> tuple[int, int] | None:
    """``(j, i)`` of the largest entry of ``values`` among the allowed edges j → i (never a
    self-loop or a forbidden edge); ``None`` when no edge is allowed."""
    mask = np.asarray(allowed, dtype=bool).copy()
    np.fill_diagonal(mask, False)
    if not mask.any():
        return None
    v = np.where(mask, np.asarray(values, dtype=float), -np.inf)
    j, i = np.unravel_index(int(np.argmax(v)), v.shape)
    return int(j), int(i)


def _mask_is_acyclic(allowed: np.ndarray) -> bool:
    A = np.asarray(allowed, dtype=bool).copy()
    np.fill_diagonal(A, False)
    return not _closure(A).diagonal().any()


def exact_edge_marginals(lookup: list[dict[int, float]], allowed: np.ndarray) -> np.ndarray | None:
    """The sampler's own target, exactly, where it factorises: P(j → i | D) under the uniform
    graph prior over the scored families, or ``None`` when the allowed edges can close a cycle
    (then not every combination of families is a DAG). Cost: one pass over the scored
    families (at most the family budget of :mod:`graspaff.compiler.learn.structure`)."""
    if not _mask_is_acyclic(allowed):
        return None
    n = len(lookup)
    out = np.zeros((n, n))
    for i, fams in enumerate(lookup):
        if not fams:
            continue
        masks = np.fromiter(fams.keys(), dtype=np.int64, count=len(fams))
        w = np.fromiter(fams.values(), dtype=np.float64, count=len(fams))
        w = np.exp(w - w.max())
        w /= w.sum()
        for j in range(n):
            out[j, i] = float(w[(masks >> j) & 1 == 1].sum())
    return out


def _random_start(lookup, allowed, max_parents, rng, fallback):
    """A DAG far from the DP's answer: a random order, every allowed edge along it with
    probability ½, each node keeping at most ``max_parents`` of its drawn parents (random
    ones). Acyclic by construction; falls back to ``fallback`` if a family is not scored."""
    allowed = np.asarray(allowed, dtype=bool).copy()
    np.fill_diagonal(allowed, False)
    n = allowed.shape[0]
    rank = np.empty(n, dtype=np.int64)
    rank[rng.permutation(n)] = np.arange(n)
    B = allowed & (rng.random((n, n)) < 0.5) & (rank[:, None] < rank[None, :])
    for i in range(n):
        pa = np.flatnonzero(B[:, i])
        if len(pa) > max_parents:
            B[:, i] = False
            B[rng.choice(pa, size=max_parents, replace=False), i] = True
    masks = _to_masks(B)
    if all(lookup[i].get(masks[i]) is not None for i in range(n)):
        return _to_parents(masks, n)
    return fallback


def _empty_start(lookup, n, fallback):
    if all(lookup[i].get(0) is not None for i in range(n)):
        return tuple(() for _ in range(n))
    return fallback


@dataclass(frozen=True, eq=False)
class ChainsResult(MCMCResult):
    """:class:`MCMCResult` pooled over chains, with the convergence diagnostics.

    Attributes (besides those of :class:`MCMCResult`, pooled):
        chain_edges: ``(chains, n, n)`` edge frequency of each chain.
        spread: ``(n, n)`` between-chain spread (:func:`chain_spread`).
        samples_per_chain: kept samples of each chain.
        converged: every spread is below ``tol``; False when the bound stopped sampling.
        rounds: (samples per chain, largest spread, largest distance from the exact
            marginals or None) after each round.
        exact: ``(n, n)`` exact edge marginals of the sampler's target where they exist
            (:func:`exact_edge_marginals`), else ``None``.
        stopped_by: ``"converged"``, ``"max_samples"``, ``"budget"`` or ``"tol=0"``.
        starts: how each chain started (``"dp-map"``, ``"empty"``, ``"random"``).
    """

    chain_edges: np.ndarray = None
    spread: np.ndarray = None
    samples_per_chain: int = 0
    converged: bool = False
    rounds: tuple = ()
    exact: np.ndarray | None = None
    stopped_by: str = ""
    starts: tuple = ()


def _chain_rng(seed: int, c: int) -> np.random.Generator:
    # chain 0 reproduces run_mcmc(seed=seed); the others get independent streams
    if c == 0:
        return np.random.default_rng(seed)
    return np.random.default_rng(np.random.SeedSequence([abs(int(seed)), int(seed < 0), c]))


def run_chains(lookup: list[dict[int, float]], allowed: np.ndarray, max_parents: int,
               edge_probs: np.ndarray, *, chains: int = 4, samples: int = 5000,
               max_samples: int = 160_000, tol: float = 0.01, burn_in: int = 500,
               thin: int = 1, global_fraction: float = 0.1, eps: float = 1e-3, seed: int = 0,
               init: tuple[tuple[int, ...], ...] | None = None, progress=None,
               budget: float | None = None, on_round=None, clock=None) -> ChainsResult:
    """Several seeded chains from dispersed starts, sampled until they agree (see the module
    docstring).

    ``samples`` kept samples per chain first; while the largest spread (or the distance from
    the exact marginals, where they exist) is ≥ ``tol`` every chain is extended to twice as
    many, up to ``max_samples`` per chain. ``tol=0`` samples exactly ``samples`` per chain.
    ``budget`` (seconds): no round is started that would, at the step rate measured so far,
    end past the budget — the sample count then depends on the machine's speed, so results
    are reproducible only without it. ``on_round(round, samples_per_chain, spread, exact_err)``
    is called after each round. Same arguments and seed (and no budget) give the same result.
    """
    import time
    clock = clock or time.monotonic
    _check(samples, burn_in, thin, global_fraction)
    if chains < 1:
        raise ValueError("need chains ≥ 1")
    if max_samples < samples:
        raise ValueError("need max_samples ≥ samples")
    if not tol >= 0:
        raise ValueError("tol must be ≥ 0")
    if budget is not None and not budget > 0:
        raise ValueError("the budget must be a positive number of seconds")
    n = np.asarray(allowed).shape[0]
    runs, starts = [], []
    for c in range(chains):
        rng = _chain_rng(seed, c)
        if c == 0:
            start, how = init, "dp-map" if init is not None else "empty"
        elif c == 1:
            start, how = _empty_start(lookup, n, init), "empty"
        else:
            start, how = _random_start(lookup, allowed, max_parents, rng, init), "random"
        starts.append(how)
        runs.append(_Chain(lookup, allowed, max_parents, edge_probs, burn_in=burn_in, thin=thin,
                           global_fraction=global_fraction, eps=eps, rng=rng, init=start))
    exact = exact_edge_marginals(lookup, allowed) if tol > 0 else None
    mask = np.asarray(allowed, dtype=bool).copy()
    np.fill_diagonal(mask, False)
    target, rounds, t0, steps_done = samples, [], clock(), 0
    while True:
        total = sum(ch.steps_for(target) for ch in runs)
        tick = _ticker(progress, total, 0)
        for ch in runs:
            ch.run(ch.steps_for(target), tick)
        steps_done += total
        per = np.array([ch.edges() for ch in runs])
        spread = np.where(mask, chain_spread(per), 0.0)
        worst = float(spread.max()) if spread.size else 0.0
        err = None if exact is None else float(np.abs(np.where(mask, per.mean(axis=0) - exact, 0.0)).max(initial=0.0))
        rounds.append((target, worst, err))
        if on_round is not None:
            on_round(len(rounds), target, worst, err)
        converged = chains > 1 and worst < tol and (err is None or err < tol)
        if converged:
            stopped = "converged"
            break
        if tol == 0:
            stopped = "tol=0"
            break
        if target >= max_samples:
            stopped = "max_samples"
            break
        nxt = min(2 * target, max_samples)
        if budget is not None:
            elapsed = clock() - t0
            need = sum(ch.steps_for(nxt) for ch in runs) * elapsed / max(steps_done, 1)
            if elapsed + need > budget:
                stopped = "budget"
                break
        target = nxt
    kept: Counter = Counter()
    stats: Counter = Counter()
    for ch in runs:
        kept.update(ch.kept)
        stats.update(ch.stats)
    best = max(runs, key=lambda ch: ch.best_score)  # first chain wins ties
    return ChainsResult(edges=per.mean(axis=0), samples=_ordered(kept, n),
                        best_parents=_to_parents(best.best_masks, n), best_score=best.best_score,
                        stats=dict(sorted(stats.items())), chain_edges=per, spread=spread,
                        samples_per_chain=target, converged=bool(converged),
                        rounds=tuple(rounds), exact=exact, stopped_by=stopped,
                        starts=tuple(starts))
