"""Variable elimination over a network's CPTs: the joint of a few variables, never of all.

Why: a table stores, per network, answers over the few object/action axes the goal can
depend on (:mod:`graspaff.compiler.infer.relevance`). Computing them from a dense joint over the
whole schema costs ``Π cards`` cells — 5 184 for the grasp schema, 10⁹ at 16 three-state
features — although each answer touches a handful of variables. Here the joint of a *keep*
set is built by factor products and sums over the ancestral closure of that set only
(barren variables are dropped first: they sum to one), in a greedy min-size elimination
order, so the cost is that of the largest intermediate factor.

:func:`plan_elimination` runs the same greedy order on variable sets alone and returns the
cost (largest factor, total cells touched) *before* any array is allocated; the compiler
refuses a build whose plan is over its budget with a message that names the cause, instead
of dying of a MemoryError half way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["EliminationPlan", "ancestral_closure", "marginal_joint", "plan_elimination"]


def ancestral_closure(parents: Sequence[Sequence[int]], nodes) -> frozenset[int]:
    """``nodes`` and all their ancestors."""
    seen: set[int] = set()
    stack = list(nodes)
    while stack:
        v = stack.pop()
        if v not in seen:
            seen.add(v)
            stack.extend(parents[v])
    return frozenset(seen)


@dataclass(frozen=True)
class EliminationPlan:
    """The greedy elimination of everything in ``closure`` but ``keep``.

    Attributes:
        keep: the variables of the result, in the caller's order.
        order: variables summed out, in order.
        max_cells: cells of the largest factor ever built (the result included).
        total_cells: cells of all factors built (a proxy for time).
    """

    keep: tuple[int, ...]
    order: tuple[int, ...]
    max_cells: int
    total_cells: int


def _cells(vars_, cards) -> int:
    n = 1
    for v in vars_:
        n *= int(cards[v])
    return n


def plan_elimination(parents: Sequence[Sequence[int]], cards: Sequence[int],
                     keep: Sequence[int]) -> EliminationPlan:
    """The elimination order and its cost for the joint of ``keep`` (no arrays built).

    Greedy: at each step sum out the variable whose combined factor is smallest (lowest
    index on ties, so the order — and the floating-point result — is deterministic).
    """
    keep = tuple(keep)
    closure = ancestral_closure(parents, keep)
    scopes = [frozenset((*parents[v], v)) for v in sorted(closure)]
    todo = sorted(closure - set(keep))
    order, max_cells, total = [], 0, 0
    while todo:
        best, best_cells = None, None
        for v in todo:
            scope = frozenset().union(*(s for s in scopes if v in s))
            c = _cells(scope, cards)
            if best_cells is None or c < best_cells:
                best, best_cells = v, c
        involved = [s for s in scopes if best in s]
        merged = frozenset().union(*involved)
        scopes = [s for s in scopes if best not in s] + [merged - {best}]
        max_cells = max(max_cells, best_cells)
        total += best_cells
        order.append(best)
        todo.remove(best)
    final = _cells(frozenset().union(*scopes) if scopes else frozenset(), cards)
    return EliminationPlan(keep, tuple(order), max(max_cells, final), total + final)


def _product_sum(factors, out_vars, cards):
    """``Σ_{vars not in out_vars} Π factors`` as one einsum over small local subscripts."""
    local: dict[int, int] = {}
    operands = []
    for vars_, arr in factors:
        operands.append(arr)
        operands.append([local.setdefault(v, len(local)) for v in vars_])
    for v in out_vars:
        local.setdefault(v, len(local))
    if not factors:
        return np.ones([cards[v] for v in out_vars])
    return np.einsum(*operands, [local[v] for v in out_vars], optimize=True)


def marginal_joint(parents: Sequence[Sequence[int]], cpts: Sequence[np.ndarray],
                   cards: Sequence[int], keep: Sequence[int],
                   plan: EliminationPlan | None = None) -> np.ndarray:
    """``P(keep)`` as an array with one axis per variable of ``keep`` (in that order).

    ``cpts[i]`` has axes ``(*parents[i], i)``. Exact: the same numbers as summing the dense
    joint, up to floating-point association.
    """
    keep = tuple(keep)
    if len(set(keep)) != len(keep):
        raise ValueError(f"keep lists a variable twice: {keep}")
    plan = plan or plan_elimination(parents, cards, keep)
    closure = ancestral_closure(parents, keep)
    factors = [((*parents[v], v), np.asarray(cpts[v], dtype=np.float64)) for v in sorted(closure)]
    for v in plan.order:
        involved = [f for f in factors if v in f[0]]
        rest = [f for f in factors if v not in f[0]]
        scope = []
        for vars_, _ in involved:
            scope.extend(u for u in vars_ if u != v and u not in scope)
        scope.sort()
        factors = rest + [(tuple(scope), _product_sum(involved, scope, cards))]
    return _product_sum(factors, keep, cards)
