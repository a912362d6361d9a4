"""Which object and action axes an answer can depend on — decided from the structure alone.

A table answers ``P(goal | e)`` for every evidence ``e`` over the object and action
variables, each of which may also be unknown. The answer for every such ``e`` depends on a
set ``R`` of those variables only, and the compiler computes and stores it over ``R``
(stride 0 along every other axis).

The rule (sound for every evidence pattern, unknowns included): evidence only ever falls on
object/action variables, so ``P(goal | e)`` is determined by the sub-network over
``An({goal} ∪ O ∪ A)`` (every other variable is barren and sums out). In the *moral graph*
of that ancestral set, a variable ``X`` that is not connected to the goal is separated from
it by the empty set, hence independent of it given any evidence at all (Lauritzen's
moralisation criterion); and the answer for evidence ``e`` equals the answer for ``e ∩ R``.
``R`` is therefore the set of object/action variables in the goal's connected component.
It follows paths through effects (goal ← effect ← feature) and through unknown features
(goal ← f1 ← f2 when f1 may be unknown). For a layered network (features and actions are
roots) it is exactly the object/action parents of the goal and of its effect ancestors.

PEA (eq. 5) also needs ``P(a | o)``, so its object axes are those connected to the goal *or
to any action variable*.
"""

from __future__ import annotations

from typing import Sequence

from graspaff.compiler.infer.elimination import ancestral_closure

__all__ = ["connected_query_vars", "pea_object_vars", "stability_vars"]


def connected_query_vars(parents: Sequence[Sequence[int]], query_vars: Sequence[int],
                         sources: Sequence[int]) -> tuple[int, ...]:
    """The variables of ``query_vars`` connected to any of ``sources`` in the moral graph of
    ``An(sources ∪ query_vars)``, in the order of ``query_vars`` (callers pass the query
    order — objects, then actions — so that compact axes ascend even when a schema declares
    an action before an object)."""
    nodes = ancestral_closure(parents, (*sources, *query_vars))
    adj: dict[int, set[int]] = {v: set() for v in nodes}
    for v in nodes:
        pa = list(parents[v])
        for p in pa:
            adj[v].add(p)
            adj[p].add(v)
        for i, p in enumerate(pa):        # marry the parents
            for q in pa[i + 1:]:
                adj[p].add(q)
                adj[q].add(p)
    seen = set(sources)
    stack = list(sources)
    while stack:
        v = stack.pop()
        for u in adj[v]:
            if u not in seen:
                seen.add(u)
                stack.append(u)
    return tuple(v for v in query_vars if v in seen)


def stability_vars(schema, parents: Sequence[Sequence[int]]) -> tuple[int, ...]:
    """Object/action variables ``P(goal | object, action)`` can depend on (query order:
    object variables, then action variables, each in schema order)."""
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    return connected_query_vars(parents, q, (schema.goal_index,))


def pea_object_vars(schema, parents: Sequence[Sequence[int]]) -> tuple[int, ...]:
    """Object variables ``P(a | o, goal = s)`` can depend on (schema order)."""
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    found = connected_query_vars(parents, q, (schema.goal_index, *schema.action_vars))
    return tuple(v for v in found if v in schema.object_vars)
