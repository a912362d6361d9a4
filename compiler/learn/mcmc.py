"""DP+MCMC (Eaton & Murphy 2007): Metropolis–Hastings over DAGs, seeded by the exact DP.

Target: π(G) ∝ p(D | G) · p(G) with a *uniform* graph prior over the DAGs the DP ranges
over (edges allowed by the mask, at most ``max_parents`` parents per node). Sampling under a
uniform prior removes the order-modular prior's bias (a DAG with many linear extensions
gets more weight under the DP).

Each step is, with probability ``global_fraction``, a global move and otherwise a local one;
both are Metropolis–Hastings kernels that leave π invariant, so their mixture does too.

* Local: pick uniformly one legal add / delete / reverse of the current DAG G (legal = the
  result is acyclic, allowed and within the fan-in) and accept with
  min(1, π(G')/π(G) · |nbd(G)| / |nbd(G')|) — the neighbourhood-size correction.
* Global (independence proposal): draw every allowed edge independently with probability
  p̃_e, the DP edge marginal clipped to [ε, 1 − ε] so that every DAG can be proposed and
  q(G) = Π_e p̃_e^{x_e} (1 − p̃_e)^{1 − x_e} is evaluable. A draw that is cyclic or
  exceeds the fan-in has π = 0 and is rejected; otherwise accept with
  min(1, π(G') q(G) / (π(G) q(G'))).

Graphs are parent bitmasks per node; reachability is the transitive closure of the
adjacency matrix (n ≤ ~20, so O(n³) numpy per step is cheap next to Python overhead).

Several chains and their convergence rule: :mod:`graspaff.compiler.learn.chains`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MCMCResult", "dag_log_score", "legal_moves", "run_mcmc"]


@dataclass(frozen=True, eq=False)
class MCMCResult:
    """Output of :func:`run_mcmc`.

    Attributes:
        edges: ``(n, n)`` frequency of j → i among the kept samples.
        samples: distinct kept DAGs (parent index tuples) with their counts, count descending.
        best_parents: the highest-scoring DAG visited (burn-in included).
        best_score: its ln p(D | G).
        stats: proposal / acceptance counts per move type.
    """

    edges: np.ndarray
    samples: list[tuple[tuple[tuple[int, ...], ...], int]]
    best_parents: tuple[tuple[int, ...], ...]
    best_score: float
    stats: dict = field(default_factory=dict)


def _closure(A: np.ndarray) -> np.ndarray:
    """R[a, b]: a directed path a ⇝ b of length ≥ 1 exists (Warshall)."""
    R = A.copy()
    for k in range(A.shape[0]):
        R |= R[:, k:k + 1] & R[k:k + 1, :]
    return R


def legal_moves(A: np.ndarray, allowed: np.ndarray, max_parents: int, R: np.ndarray | None = None):
    """The legal local moves of DAG ``A`` (``A[j, i]``: j → i) as three (j, i) index arrays:
    additions, deletions, reversals (reversal of j → i makes i → j)."""
    R = _closure(A) if R is None else R
    indeg = A.sum(axis=0)
    room = indeg < max_parents
    add = allowed & ~A & ~R.T & room[None, :]
    # Reversing j → i closes a cycle iff j reaches i other than by the edge itself,
    # i.e. through another child c of j: (A · R)[j, i] > 0.
    other = (A.astype(np.int64) @ R.astype(np.int64)) > 0
    rev = A & allowed.T & room[:, None] & ~other
    return np.argwhere(add), np.argwhere(A), np.argwhere(rev)


def dag_log_score(parents_masks, lookup) -> float:
    """ln p(D | G) = Σ_i local score; −inf if a family was not scored (not allowed)."""
    total = 0.0
    for i, m in enumerate(parents_masks):
        s = lookup[i].get(m)
        if s is None:
            return float("-inf")
        total += s
    return total


def _to_masks(A: np.ndarray) -> tuple[int, ...]:
    n = A.shape[0]
    w = 1 << np.arange(n, dtype=np.int64)
    return tuple(int(x) for x in (A * w[:, None]).sum(axis=0))


def _to_parents(masks, n) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(j for j in range(n) if m >> j & 1) for m in masks)


class _Chain:
    """One Metropolis–Hastings chain that can be extended (see the module docstring)."""

    def __init__(self, lookup, allowed, max_parents, edge_probs, *, burn_in, thin,
                 global_fraction, eps, rng, init):
        allowed = np.asarray(allowed, dtype=bool).copy()
        self.n = n = allowed.shape[0]
        np.fill_diagonal(allowed, False)
        self.lookup, self.allowed, self.max_parents = lookup, allowed, max_parents
        self.burn_in, self.thin, self.global_fraction, self.rng = burn_in, thin, global_fraction, rng
        self.p = np.where(allowed, np.clip(edge_probs, eps, 1.0 - eps), 0.0)
        self.log_p = np.log(np.where(allowed, self.p, 1.0))
        self.log_1p = np.log(np.where(allowed, 1.0 - self.p, 1.0))
        A = np.zeros((n, n), dtype=bool)
        if init is not None:
            for i, pa in enumerate(init):
                A[list(pa), i] = True
        self.masks = list(_to_masks(A))
        self.local = [lookup[i].get(self.masks[i]) for i in range(n)]
        self.R = _closure(A)
        if any(s is None for s in self.local) or self.R.diagonal().any():
            raise ValueError("the initial DAG is cyclic or has a family that is not allowed")
        self.A = A
        self.moves = legal_moves(A, allowed, max_parents, self.R)
        self.score = float(sum(self.local))
        self.best_score, self.best_masks = self.score, tuple(self.masks)
        self.stats: Counter = Counter()
        self.kept: Counter = Counter()
        self.freq = np.zeros((n, n))
        self.n_kept = 0
        self.step_no = 0

    def _log_q(self, A) -> float:
        return float(np.where(A, self.log_p, self.log_1p)[self.allowed].sum())

    def _global(self) -> None:
        st, rng, lookup = self.stats, self.rng, self.lookup
        st["global_proposed"] += 1
        B = (rng.random((self.n, self.n)) < self.p) & self.allowed
        new_masks = _to_masks(B)
        RB = _closure(B)
        if RB.diagonal().any():
            st["global_cyclic"] += 1
            return
        new_local = [lookup[i].get(new_masks[i]) for i in range(self.n)]
        if any(s is None for s in new_local):
            st["global_fanin"] += 1
            return
        new_score = float(sum(new_local))
        log_ratio = new_score - self.score + self._log_q(self.A) - self._log_q(B)
        if np.log(rng.random()) < log_ratio:
            st["global_accepted"] += 1
            self.A, self.R, self.masks, self.local, self.score = B, RB, list(new_masks), new_local, new_score
            self.moves = legal_moves(B, self.allowed, self.max_parents, RB)

    def _local(self) -> None:
        st, rng, moves = self.stats, self.rng, self.moves
        st["local_proposed"] += 1
        sizes = [len(m) for m in moves]
        nbd = sum(sizes)
        if not nbd:
            return
        k = int(rng.integers(nbd))
        kind = 0 if k < sizes[0] else (1 if k < sizes[0] + sizes[1] else 2)
        j, i = moves[kind][k - sum(sizes[:kind])]
        B = self.A.copy()
        if kind == 0:
            B[j, i] = True
        elif kind == 1:
            B[j, i] = False
        else:
            B[j, i] = False
            B[i, j] = True
        new_masks = list(self.masks)
        new_local = list(self.local)
        for node in ((i,) if kind < 2 else (i, j)):
            new_masks[node] = self.masks[node] ^ (1 << int(j if node == i else i))
            new_local[node] = self.lookup[node][new_masks[node]]
        new_score = float(sum(new_local))
        RB = _closure(B)
        new_moves = legal_moves(B, self.allowed, self.max_parents, RB)
        new_nbd = sum(len(m) for m in new_moves)
        log_ratio = new_score - self.score + np.log(nbd) - np.log(new_nbd)
        if np.log(rng.random()) < log_ratio:
            st["local_accepted"] += 1
            self.A, self.R, self.masks, self.local, self.score, self.moves = \
                B, RB, new_masks, new_local, new_score, new_moves

    def run(self, steps: int, tick=None) -> None:
        """Advance ``steps`` steps; ``tick()`` is called after each one."""
        for _ in range(steps):
            self.step_no += 1
            if self.rng.random() < self.global_fraction:
                self._global()
            else:
                self._local()
            if self.score > self.best_score:
                self.best_score, self.best_masks = self.score, tuple(self.masks)
            t = self.step_no - self.burn_in
            if t > 0 and t % self.thin == 0:
                self.kept[tuple(self.masks)] += 1
                self.freq += self.A
                self.n_kept += 1
            if tick is not None:
                tick()

    def steps_for(self, kept: int) -> int:
        """Steps still needed until ``kept`` samples are kept."""
        return self.burn_in + kept * self.thin - self.step_no

    def edges(self) -> np.ndarray:
        return self.freq / max(self.n_kept, 1)


def _check(samples, burn_in, thin, global_fraction):
    if samples < 1 or burn_in < 0 or thin < 1:
        raise ValueError("need samples ≥ 1, burn_in ≥ 0, thin ≥ 1")
    if not 0.0 <= global_fraction <= 1.0:
        raise ValueError("global_fraction must lie in [0, 1]")


def _ordered(kept: Counter, n: int):
    return [(_to_parents(m, n), c) for m, c in sorted(kept.items(), key=lambda kv: (-kv[1], kv[0]))]


def run_mcmc(lookup: list[dict[int, float]], allowed: np.ndarray, max_parents: int,
             edge_probs: np.ndarray, *, samples: int = 5000, burn_in: int = 500, thin: int = 1,
             global_fraction: float = 0.1, eps: float = 1e-3, seed: int = 0,
             init: tuple[tuple[int, ...], ...] | None = None, progress=None) -> MCMCResult:
    """Sample DAGs from p(G | D) under a uniform graph prior (one chain).

    Args:
        lookup: per node, parent bitmask → ln p(D_i | Pa) for every allowed family.
        allowed: ``(n, n)`` bool edge mask.
        max_parents: fan-in bound (families beyond it have π = 0).
        edge_probs: ``(n, n)`` proposal edge probabilities (the DP edge marginals).
        samples, burn_in, thin: kept samples, discarded initial steps, steps per kept sample.
        global_fraction: probability that a step is a global (independence) proposal.
        eps: clipping of the proposal probabilities into [eps, 1 − eps].
        seed: seed of ``numpy.random.default_rng``.
        init: starting DAG (default: the empty graph).
        progress: optional ``callable("mcmc", step, total)``.
    """
    _check(samples, burn_in, thin, global_fraction)
    ch = _Chain(lookup, allowed, max_parents, edge_probs, burn_in=burn_in, thin=thin,
                global_fraction=global_fraction, eps=eps, rng=np.random.default_rng(seed),
                init=init)
    total = burn_in + samples * thin
    ch.run(total, _ticker(progress, total, 0))
    return MCMCResult(edges=ch.freq / samples, samples=_ordered(ch.kept, ch.n),
                      best_parents=_to_parents(ch.best_masks, ch.n), best_score=ch.best_score,
                      stats=dict(sorted(ch.stats.items())))


def _ticker(progress, total: int, done0: int):
    if progress is None:
        return None
    tick_every = max(1, total // 100)
    state = {"done": done0}

    def tick():
        state["done"] += 1
        d = state["done"]
        if d % tick_every == 0 or d == total:
            progress("mcmc", d, total)
    return tick
