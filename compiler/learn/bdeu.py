"""BDeu local scores with perfect interventions, for every family a structure learner needs.

The local score of node i with parent set Pa is the BDeu log marginal likelihood

    sum_j [ lnΓ(α_ij) − lnΓ(α_ij + N_ij) ] + sum_jk [ lnΓ(α_ijk + N_ijk) − lnΓ(α_ijk) ],
    α_ij = ESS / q_i,   α_ijk = ESS / (q_i · r_i),

with q_i the number of parent configurations (all of them, observed or not) and r_i the
number of states of i. Perfect interventions (Cooper & Yoo 1999): the counts of node i use
only rows in which i was *not* intervened, so a node intervened in every row scores 0 with
any parents and its parents are decided by the structure prior alone.

All families allowed by the edge mask with at most ``max_parents`` parents are scored once,
in batches: one batch is a (families × rows) matrix of mixed-radix cell keys, counted with a
single ``np.bincount`` (dense cells) or ``np.unique`` (sparse cells, when parent
configurations vastly outnumber rows) — the arithmetic never loops over rows in Python.

Parent sets are bitmasks over the schema's variables (bit j = variable j). Arrays indexed
by "every subset of the other n−1 variables" use the *compressed* index of
:func:`compress`, which drops bit i.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

__all__ = ["FamilyTable", "bdeu_local", "best_family", "build_family_table", "compress", "expand",
           "family_count", "popcount", "score_families"]

# One counting batch holds at most this many (family, row) key cells; bounds memory.
_BATCH_CELLS = 1 << 22
# Count densely (bincount over every cell) while the cells number at most
# max(_DENSE_FACTOR · keys, _DENSE_MIN); beyond that, sort the keys (np.unique) instead.
_DENSE_FACTOR = 4
_DENSE_MIN = 1 << 16
# A dense batch counts over at most this many cells at once: its bincount, float copy and
# lgamma temporaries are ~4 arrays of that length, so a batch of many-state families is
# split (each half still counted densely, so every family's score is bit-for-bit the same)
# and the scores' peak stays ~150 MiB above the interpreter whatever the data's states.
_DENSE_MAX_CELLS = 1 << 22


def compress(mask: np.ndarray | int, i: int):
    """Index of parent set ``mask`` (bit i clear) among the subsets of V \\ {i}."""
    low = (1 << i) - 1
    return (mask & low) | ((mask >> (i + 1)) << i)


def expand(c: np.ndarray | int, i: int):
    """Inverse of :func:`compress`: the parent bitmask of compressed index ``c``."""
    low = (1 << i) - 1
    return (c & low) | ((c >> i) << (i + 1))


def family_count(n: int, k: int, allowed: np.ndarray | None = None) -> int:
    """Number of families n · Σ_{j ≤ k} C(n−1, j) (or per the allowed-parent counts)."""
    if allowed is None:
        return n * sum(math.comb(n - 1, j) for j in range(k + 1))
    return sum(sum(math.comb(int(m), j) for j in range(min(k, int(m)) + 1))
               for m in np.asarray(allowed).sum(axis=0))


@dataclass(frozen=True, eq=False)
class FamilyTable:
    """Every scored family of a dataset.

    Attributes:
        n: number of variables.
        cards: their cardinalities.
        ess: BDeu equivalent sample size.
        max_parents: largest parent set scored.
        allowed: ``(n, n)`` bool, ``allowed[j, i]``: j → i may exist.
        masks: per node i, int64 array of parent bitmasks (every allowed subset, ≤ max_parents).
        loglik: per node i, float64 array of BDeu log marginal likelihoods, aligned with masks.
        rows_used: per node, how many rows entered its counts (not intervened).
    """

    n: int
    cards: tuple[int, ...]
    ess: float
    max_parents: int
    allowed: np.ndarray
    masks: tuple[np.ndarray, ...]
    loglik: tuple[np.ndarray, ...]
    rows_used: tuple[int, ...]

    @property
    def n_families(self) -> int:
        return int(sum(m.size for m in self.masks))

    def sizes(self, i: int) -> np.ndarray:
        """Number of parents of each family of node i."""
        return popcount(self.masks[i])

    def dense(self, i: int, values: np.ndarray | None = None) -> np.ndarray:
        """``values`` (default: loglik) of node i on all 2^(n−1) compressed subsets; −inf
        where a family is not allowed or too large."""
        out = np.full(1 << (self.n - 1), -np.inf)
        out[compress(self.masks[i], i)] = self.loglik[i] if values is None else values
        return out

    def lookup(self) -> list[dict[int, float]]:
        """Per node, parent bitmask → log marginal likelihood (for samplers and greedy search)."""
        return [dict(zip(m.tolist(), s.tolist())) for m, s in zip(self.masks, self.loglik)]


def popcount(a: np.ndarray) -> np.ndarray:
    """Bits set in each element of an int64 array (n ≤ 62)."""
    a = np.asarray(a, dtype=np.int64)
    out = np.zeros(a.shape, dtype=np.int64)
    x = a.copy()
    while x.any():
        out += x & 1
        x >>= 1
    return out


def bdeu_local(values: np.ndarray, cards, child: int, parents, ess: float,
               use: np.ndarray | None = None) -> float:
    """BDeu score of one family (convenience wrapper over :func:`score_families`)."""
    p = np.asarray([sorted(parents)], dtype=np.int64).reshape(1, len(parents))
    rows = values if use is None else values[np.asarray(use, dtype=bool)]
    return float(score_families(rows, tuple(cards), child, p, ess)[0])


def best_family(values: np.ndarray, cards, child: int, candidates, ess: float,
                max_parents: int) -> tuple[int, ...]:
    """The highest-BDeu parent set of ``child`` among the subsets of ``candidates`` with at
    most ``max_parents`` members (``values``: the rows that count for ``child``): the exact
    search restricted to one family. Ties go to the smaller set, then the first in
    :func:`itertools.combinations` order (deterministic)."""
    cand = sorted(int(c) for c in candidates)
    best, best_score = (), -np.inf
    for size in range(min(max_parents, len(cand)) + 1):
        combos = list(itertools.combinations(cand, size))
        sets = np.array(combos, dtype=np.int64).reshape(len(combos), size)
        scores = score_families(values, tuple(cards), child, sets, ess)
        j = int(np.argmax(scores))
        if scores[j] > best_score + 1e-9:
            best, best_score = tuple(int(v) for v in sets[j]), float(scores[j])
    return best


def score_families(values: np.ndarray, cards: tuple[int, ...], child: int,
                   parents: np.ndarray, ess: float) -> np.ndarray:
    """BDeu scores of ``F`` families of ``child`` that share one parent-set size.

    Args:
        values: ``(N, n)`` int codes, only the rows that count for ``child``.
        cards: cardinality of every variable.
        parents: ``(F, s)`` int parent indices (s may be 0).
        ess: equivalent sample size.

    Returns: ``(F,)`` float64 log marginal likelihoods.
    """
    F, s = parents.shape
    N = values.shape[0]
    if F == 0:
        return np.zeros(0)
    if N == 0:
        return np.zeros(F)  # no counts: the Dirichlet normaliser cancels exactly
    r = cards[child]
    card = np.asarray(cards, dtype=np.int64)
    pc = card[parents]                                      # (F, s)
    # Check the size in floating point first (an int64 product could wrap), then take it exactly.
    if np.any(np.prod(pc, axis=1, dtype=np.float64) * r > 2.0 ** 60):
        raise ValueError("a parent set has too many configurations to index (> 2^60)")
    q = np.prod(pc, axis=1, dtype=np.int64)
    out = np.empty(F)
    per = max(1, _BATCH_CELLS // N)
    for a in range(0, F, per):
        b = min(F, a + per)
        out[a:b] = _score_batch(values, r, child, parents[a:b], pc[a:b], q[a:b], ess)
    return out


def _score_batch(values, r, child, parents, pc, q, ess, dense=None):
    F, s = parents.shape
    qr = q * r
    # in floating point: the cells of many huge families would wrap an int64 sum
    cells = float(qr.sum(dtype=np.float64))
    if dense is None:           # decided once per batch; a split batch keeps the decision
        dense = cells <= max(_DENSE_FACTOR * F * values.shape[0], _DENSE_MIN)
    dense_len = int(qr.sum()) if dense else 0
    M = 0 if dense else int(qr.max())
    # Split before any key is built: a dense batch over too many cells (the halves stay
    # dense), or sparse keys family·M + cell that would overflow int64 (the halves decide).
    if (dense and dense_len > _DENSE_MAX_CELLS and F > 1) or M * F >= 2 ** 62:
        half, keep = F // 2, (True if dense else None)
        return np.concatenate([
            _score_batch(values, r, child, parents[:half], pc[:half], q[:half], ess, keep),
            _score_batch(values, r, child, parents[half:], pc[half:], q[half:], ess, keep)])
    # Mixed-radix key per (family, row): parent configuration, then the child's state.
    key = np.zeros((F, values.shape[0]), dtype=np.int64)
    for t in range(s):
        key *= pc[:, t, None]
        key += values[:, parents[:, t]].T
    key *= r
    key += values[:, child][None, :]
    a_ij = ess / q
    a_ijk = a_ij / r
    if dense:
        offs = np.concatenate(([0], np.cumsum(qr)[:-1]))
        key += offs[:, None]                                   # in place: one key array
        counts = np.bincount(key.ravel(), minlength=dense_len)
        del key
        counts = counts.reshape(-1, r).astype(np.float64)      # rows: (family, config)
        fam = np.repeat(np.arange(F), q)
        nij = counts.sum(axis=1)
        # in place: the same arithmetic as gammaln(counts + a) − gammaln(a), one array long
        counts += a_ijk[fam, None]
        gammaln(counts, out=counts)
        counts -= gammaln(a_ijk)[fam, None]
        term = counts.sum(axis=1) + gammaln(a_ij)[fam] - gammaln(nij + a_ij[fam])
        return np.bincount(fam, weights=term, minlength=F)
    # Sparse: only the observed cells; unobserved ones contribute exactly zero.
    key += (np.arange(F, dtype=np.int64) * M)[:, None]
    uk, cnt = np.unique(key.ravel(), return_counts=True)
    del key
    fam_cell = uk // M
    cnt = cnt.astype(np.float64)
    cell = gammaln(cnt + a_ijk[fam_cell]) - gammaln(a_ijk[fam_cell])
    cfg = uk // r                                              # (family, config), sorted
    starts = np.flatnonzero(np.concatenate(([True], cfg[1:] != cfg[:-1])))
    nij = np.add.reduceat(cnt, starts)
    fam_cfg = fam_cell[starts]
    term = gammaln(a_ij[fam_cfg]) - gammaln(nij + a_ij[fam_cfg])
    return (np.bincount(fam_cell, weights=cell, minlength=F)
            + np.bincount(fam_cfg, weights=term, minlength=F))


def build_family_table(values: np.ndarray, intervened: np.ndarray, cards, *, ess: float,
                       max_parents: int, allowed: np.ndarray, progress=None) -> FamilyTable:
    """Score every family of every node: parent sets ⊆ {j : allowed[j, i]}, size ≤ max_parents.

    Args:
        values: ``(N, n)`` 0-based codes.
        intervened: ``(N, n)`` bool; rows where node i was set are left out of i's counts.
        cards: cardinalities.
        ess: BDeu equivalent sample size (> 0).
        max_parents: largest parent set (≥ 0).
        allowed: ``(n, n)`` bool edge mask, ``allowed[j, i]``: j → i may exist.
        progress: optional ``callable(stage, done, total)``, called once per node.
    """
    values = np.ascontiguousarray(values, dtype=np.int64)
    n = values.shape[1]
    cards = tuple(int(c) for c in cards)
    allowed = np.asarray(allowed, dtype=bool).copy()
    np.fill_diagonal(allowed, False)
    masks, scores, used = [], [], []
    for i in range(n):
        rows = values[~intervened[:, i]]
        used.append(int(rows.shape[0]))
        cand = [j for j in range(n) if allowed[j, i]]
        m_parts, s_parts = [], []
        for size in range(0, min(max_parents, len(cand)) + 1):
            combos = np.array(list(itertools.combinations(cand, size)),
                              dtype=np.int64).reshape(-1, size) if size else np.zeros((1, 0), np.int64)
            s_parts.append(score_families(rows, cards, i, combos, ess))
            m_parts.append(np.bitwise_or.reduce(np.left_shift(1, combos), axis=1)
                           if size else np.zeros(1, dtype=np.int64))
        masks.append(np.concatenate(m_parts).astype(np.int64))
        scores.append(np.concatenate(s_parts))
        if progress is not None:
            progress("scores", i + 1, n)
    return FamilyTable(n=n, cards=cards, ess=float(ess), max_parents=int(max_parents),
                       allowed=allowed, masks=tuple(masks), loglik=tuple(scores),
                       rows_used=tuple(used))
