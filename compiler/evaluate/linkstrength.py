"""Link strengths (Ebert-Uphoff 2007) and how much a network reduces the goal's uncertainty.

Thesis 4.4 annotates each edge X → Y with the *true average link strength*: with Z the
other parents of Y,

    T(X → Y) = Σ_z P(z) [ H(Y | z) − Σ_x P(x | z) H(Y | x, z) ] = I(X; Y | Z),

"true" because P(x, z) is the network's own distribution (the "blind" variant would use a
uniform one), and its percentage of H(Y | Z): how much of Y's remaining uncertainty,
given the other parents, knowing X removes. Entropies are in bits.

The per-network figure of 4.4 ("the DP network can reduce the uncertainty of the stability
node by about 61.20 %") is ``1 − H(Y | all other variables) / H(Y)`` for the goal.
All quantities come from the exact joint (:func:`~graspaff.compiler.infer.inference.joint`)
where it is small (:data:`JOINT_CELLS`: one array serves every edge); above that, from
the exact marginal of the few variables each quantity reads — the child's family for a link,
the goal's Markov blanket for the reduction — by variable elimination (the same numbers up to
floating-point association), so the report's section works wherever ``graspaff build`` does.
A marginal above the factor limit raises
:class:`~graspaff.compiler.infer.inference.ModelTooLargeError` (the report then leaves the
section out, with a line that says so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspaff.compiler.infer.inference import MAX_FACTOR_CELLS, ModelTooLargeError, joint
from graspaff.compiler.learn.params import Network
from graspaff.compiler.infer.elimination import marginal_joint, plan_elimination

__all__ = ["JOINT_CELLS", "LinkStrength", "conditional_entropy", "conditional_mutual_information",
           "link_strengths", "markov_blanket", "uncertainty_reduction"]


@dataclass(frozen=True)
class LinkStrength:
    """One edge's true average link strength: ``bits`` = I(X;Y|Z), ``percent`` of H(Y|Z)."""

    parent: int
    child: int
    bits: float
    percent: float
    h_child_given_others: float


def _marginal(p: np.ndarray, keep: list[int]) -> np.ndarray:
    """Marginal over ``keep`` (axes in the order given)."""
    drop = tuple(a for a in range(p.ndim) if a not in keep)
    m = p.sum(axis=drop) if drop else p
    remaining = sorted(keep)
    return np.transpose(m, [remaining.index(a) for a in keep])


def _h(p: np.ndarray) -> float:
    """Entropy in bits of a (flattened) distribution, 0 log 0 = 0."""
    q = p[p > 0]
    return float(-(q * np.log2(q)).sum())


def conditional_entropy(p: np.ndarray, y: int, given: list[int]) -> float:
    """H(Y | given) in bits under the joint array ``p`` (axes = variables)."""
    return _h(_marginal(p, [*given, y])) - (_h(_marginal(p, given)) if given else 0.0)


def conditional_mutual_information(p: np.ndarray, x: int, y: int, given: list[int]) -> float:
    """I(X; Y | given) in bits: H(Y|Z) − H(Y|X,Z)."""
    return conditional_entropy(p, y, given) - conditional_entropy(p, y, [x, *given])


# The joint is built only this small (the bundled schema's has 5,184 cells); above it, each
# quantity reads the exact marginal of the few variables it needs. A joint of 20 M cells (the
# old bound) cost a 10-feature report ~220 MiB of its 400 MiB peak.
JOINT_CELLS = 1 << 20


def _joint_fits(net: Network) -> bool:
    return int(np.prod(net.schema.cards, dtype=np.float64)) <= JOINT_CELLS


def _local(net: Network, keep) -> tuple[np.ndarray, dict[int, int]]:
    """``P(keep)`` by variable elimination and each variable's axis in it."""
    keep = tuple(sorted(set(keep)))
    plan = plan_elimination(net.parents, net.schema.cards, keep)
    if plan.max_cells > MAX_FACTOR_CELLS:
        names = ", ".join(net.schema.names[v] for v in keep)
        raise ModelTooLargeError(f"network {net.name!r}: the marginal of {names} needs "
                                 f"{plan.max_cells:,} cells (limit {MAX_FACTOR_CELLS:,})")
    return (marginal_joint(net.parents, net.cpts, net.schema.cards, keep, plan),
            {v: k for k, v in enumerate(keep)})


def link_strengths(net: Network) -> list[LinkStrength]:
    """True average link strength of every edge, in the network's edge order."""
    p = joint(net) if _joint_fits(net) else None
    out = []
    for parent, child in net.edges:
        z = [q for q in net.parents[child] if q != parent]
        if p is not None:
            q, ax = p, {v: v for v in range(net.schema.n)}
        else:
            q, ax = _local(net, [parent, child, *z])
        zz = [ax[v] for v in z]
        h = conditional_entropy(q, ax[child], zz)
        bits = max(0.0, conditional_mutual_information(q, ax[parent], ax[child], zz))
        out.append(LinkStrength(parent, child, bits, 100.0 * bits / h if h > 0 else 0.0, h))
    return out


def markov_blanket(net: Network, y: int) -> list[int]:
    """Parents, children and the children's other parents of ``y``."""
    kids = [c for c, pa in enumerate(net.parents) if y in pa]
    mb = set(net.parents[y]) | set(kids)
    for c in kids:
        mb |= set(net.parents[c])
    mb.discard(y)
    return sorted(mb)


def uncertainty_reduction(net: Network, node: int | None = None) -> float:
    """Percent of H(node) removed by knowing every other variable (default: the goal);
    above the joint's limit, H(node | rest) = H(node | its Markov blanket)."""
    y = net.schema.goal_index if node is None else node
    if _joint_fits(net):
        p = joint(net)
        h = conditional_entropy(p, y, [])
        rest = [v for v in range(net.schema.n) if v != y]
        return 100.0 * (1.0 - conditional_entropy(p, y, rest) / h) if h > 0 else 0.0
    mb = markov_blanket(net, y)
    p, ax = _local(net, [y, *mb])
    h = conditional_entropy(p, ax[y], [])
    return 100.0 * (1.0 - conditional_entropy(p, ax[y], [ax[v] for v in mb]) / h) if h > 0 else 0.0
