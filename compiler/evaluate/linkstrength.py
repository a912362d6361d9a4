"""Link strengths (Ebert-Uphoff 2007) and how much a network reduces the goal's uncertainty.

Thesis 4.4 annotates each edge X → Y with the *true average link strength*: with Z the
other parents of Y,

    T(X → Y) = Σ_z P(z) [ H(Y | z) − Σ_x P(x | z) H(Y | x, z) ] = I(X; Y | Z),

"true" because P(x, z) is the network's own distribution (the "blind" variant would use a
uniform one), and its percentage of H(Y | Z): how much of Y's remaining uncertainty,
given the other parents, knowing X removes. Entropies are in bits.

The per-network figure of 4.4 ("the DP network can reduce the uncertainty of the stability
node by about 61.20 %") is ``1 − H(Y | all other variables) / H(Y)`` for the goal.
All quantities come from the exact joint (:func:`~graspaff.compiler.infer.inference.joint`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspaff.compiler.infer.inference import joint
from graspaff.compiler.learn.params import Network

__all__ = ["LinkStrength", "conditional_entropy", "conditional_mutual_information",
           "link_strengths", "uncertainty_reduction"]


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


def link_strengths(net: Network) -> list[LinkStrength]:
    """True average link strength of every edge, in the network's edge order."""
    p = joint(net)
    out = []
    for parent, child in net.edges:
        z = [q for q in net.parents[child] if q != parent]
        h = conditional_entropy(p, child, z)
        bits = max(0.0, conditional_mutual_information(p, parent, child, z))
        out.append(LinkStrength(parent, child, bits, 100.0 * bits / h if h > 0 else 0.0, h))
    return out


def uncertainty_reduction(net: Network, node: int | None = None) -> float:
    """Percent of H(node) removed by knowing every other variable (default: the goal)."""
    p = joint(net)
    y = net.schema.goal_index if node is None else node
    h = conditional_entropy(p, y, [])
    rest = [v for v in range(net.schema.n) if v != y]
    return 100.0 * (1.0 - conditional_entropy(p, y, rest) / h) if h > 0 else 0.0
