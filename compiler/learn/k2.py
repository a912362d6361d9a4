"""K2 (Cooper & Herskovits 1992): greedy parent search along a fixed node order.

For each node in the order, start with no parents and repeatedly add the single predecessor
(allowed by the edge mask) that raises the node's local score the most; stop when no
addition raises it *strictly* or the node has ``max_parents`` parents. Ties go to the
candidate earliest in the order, so the result is deterministic.

The local score is the same BDeu family score (with perfect interventions) as the DP's,
computed on demand: K2 touches only O(n · max_parents · n) families, so it needs no family
table and scales to any number of variables.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.learn.bdeu import score_families

__all__ = ["k2_search"]


def k2_search(values: np.ndarray, intervened: np.ndarray, cards, order, *, ess: float,
              max_parents: int, allowed: np.ndarray) -> tuple[tuple[tuple[int, ...], ...], float]:
    """The K2 DAG and its total BDeu score.

    Args:
        values: ``(N, n)`` 0-based codes; intervened: ``(N, n)`` bool.
        cards: cardinalities; order: node indices, parents come from earlier nodes only.
        ess: BDeu equivalent sample size; max_parents: fan-in bound.
        allowed: ``(n, n)`` bool edge mask (``allowed[j, i]``: j → i may exist).

    Returns: (parents per node as sorted index tuples, Σ local scores).
    """
    values = np.asarray(values, dtype=np.int64)
    n = values.shape[1]
    cards = tuple(int(c) for c in cards)
    order = [int(v) for v in order]
    if sorted(order) != list(range(n)):
        raise ValueError("the K2 order must list every variable exactly once")
    parents: list[tuple[int, ...]] = [()] * n
    total = 0.0
    for pos, i in enumerate(order):
        rows = values[~np.asarray(intervened)[:, i]]
        pa: list[int] = []
        current = float(score_families(rows, cards, i, np.zeros((1, 0), np.int64), ess)[0])
        cand = [j for j in order[:pos] if allowed[j][i]]
        while len(pa) < max_parents:
            options = [j for j in cand if j not in pa]
            if not options:
                break
            fams = np.array([sorted(pa + [j]) for j in options], dtype=np.int64)
            scores = score_families(rows, cards, i, fams, ess)
            k = int(np.argmax(scores))                       # first maximum = earliest in order
            if not scores[k] > current:
                break
            pa.append(options[k])
            current = float(scores[k])
        parents[i] = tuple(sorted(pa))
        total += current
    return tuple(parents), total
