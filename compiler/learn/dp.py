"""Exact structure DP: posterior edge marginals (Koivisto 2006) and the MAP DAG (Silander &
Myllymäki 2006).

Model. Order-modular prior (Koivisto & Sood 2004): a node order ≺ is uniform, and given ≺
each node i picks a parent set G_i among its predecessors U_i with weight
ρ_i(G_i) = 1 / C(n−1, |G_i|) if the family is allowed and |G_i| ≤ max fan-in, else 0 — not
renormalised (docs/method.md). With β_i(G) = ρ_i(G) · p(D_i | G) (the BDeu local likelihood):

    α_i(U)   = Σ_{G ⊆ U, |G| ≤ k} β_i(G)                          (truncated zeta transform)
    L(S)     = Σ_{i ∈ S} L(S \\ i) · α_i(S \\ i),   L(∅) = 1         (orders of S placed first)
    R(T)     = Σ_{i ∈ T} α_i(V \\ T) · R(T \\ i),   R(∅) = 1         (orders of T placed last)
    γ_v(U)   = L(U) · R(V \\ U \\ v)                                  (v's predecessors are U)
    K_v(G)   = Σ_{U ⊇ G, v ∉ U} γ_v(U),  needed only for |G| ≤ k   (truncated upward transform)
    p(D)     = L(V) = R(V),    P(u → v | D) = Σ_{G ∋ u} β_v(G) · K_v(G) / p(D).

(The names follow BDAGL's ``computeAllEdgeProb``.) Every quantity is a log in float64; sums
are log-sum-exps and only the final ratios β·K / p(D) ≤ 1 are exponentiated.

Cost, with m = n − 1 and k the largest parent set of a node. Both transforms run bit by bit
over the view ``a.reshape(-1, 2, 2^b)`` but touch only the rows that can matter (the fast
truncated transforms of Koivisto & Sood 2004 and Koivisto 2006): going down (bits ascending),
an entry is still −∞ while more than k of its not-yet-processed bits are set; going up (bits
descending), an entry with more than k processed bits set never reaches a set of size ≤ k.
Either way bit b updates 2^b · Σ_{j ≤ k} C(m−1−b, j) entries, in all at most (k+1)·2^m =
O(k·2ⁿ) per node instead of the plain m·2^(m−1) (n = 20, k = 4: 0.53 of the plain work).
The Silander–Myllymäki best-parent table is the same transform with max. L, R and the
best-sink recursion are O(n·2ⁿ), vectorised over each layer of equal-size sets. In all
O(k·n·2ⁿ) after scoring — the O(n·2ⁿ) of Koivisto (2006) for a bounded fan-in. Measured
(2 shared cores, n = 20, k = 4): 2.0 s for DP + MAP, against 4.4 s for plain transforms with
``np.logaddexp``; the log-add-exp itself is spelled in SIMD ufuncs (:func:`_lae`).

Memory: α holds n·2^(n−1) floats (80 MB at n = 20, 370 MB at n = 22) and is freed before the
best-parent table (the same size, values only) is built; dense β is never kept for all nodes
at once. The order recursions work in chunks of ``_PAIR_CHUNK`` (set, element) pairs.

The MAP DAG maximises the decomposable score Σ_i [ln p(D_i | G_i) + ln ρ_i(G_i)] — the
DP's own modular factors — by Silander & Myllymäki's best-parents / best-sinks recursions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from graspaff.compiler.learn.bdeu import FamilyTable, compress, expand, popcount

__all__ = ["DPResult", "exact_dp", "log_beta", "log_prior_size", "map_dag"]

# A transform stage whose needed rows are at least this fraction of all rows updates the whole
# view: gathering nearly every row costs more than the few rows it would skip.
_ROWS_FULL = 0.75
# The order recursions handle at most this many (set, element) pairs at a time (bounds memory).
_PAIR_CHUNK = 1 << 18
# Below this many elements np.logaddexp's one call beats the seven of _lae (per-call overhead).
_LAE_SMALL = 512


@dataclass(frozen=True, eq=False)
class DPResult:
    """Output of :func:`exact_dp`.

    Attributes:
        edges: ``(n, n)``, ``edges[u, v] = P(u → v | D)`` under the order-modular prior.
        log_evidence: ln Σ_≺ Π_i α_i(U_i) (the prior's normaliser is not included).
        map_parents: parent indices of the MAP DAG, per node, sorted.
        map_score: its score Σ_i [ln p(D_i | G_i) + ln ρ_i(G_i)].
    """

    edges: np.ndarray
    log_evidence: float
    map_parents: tuple[tuple[int, ...], ...]
    map_score: float


def log_prior_size(n: int, size: np.ndarray) -> np.ndarray:
    """ln ρ for parent sets of the given sizes: −ln C(n−1, |G|)."""
    lc = [-math.log(math.comb(n - 1, k)) for k in range(n)]
    return np.asarray(lc)[np.asarray(size)]


def _family_log_beta(table: FamilyTable, i: int) -> np.ndarray:
    """ln β_i on node i's families, aligned with ``table.masks[i]``."""
    return table.loglik[i] + log_prior_size(table.n, table.sizes(i))


def log_beta(table: FamilyTable) -> list[np.ndarray]:
    """Per node, ln β_i(G) = ln p(D_i | G) + ln ρ_i(G) on all compressed subsets (−inf where
    the family is excluded)."""
    return [table.dense(i, _family_log_beta(table, i)) for i in range(table.n)]


def _max_size(table: FamilyTable, i: int) -> int:
    return int(table.sizes(i).max()) if table.masks[i].size else 0


@lru_cache(maxsize=16)
def _popcounts8(m: int) -> np.ndarray:
    """Bits set in 0 .. 2^m − 1, as int8."""
    pc = np.zeros(1 << m, dtype=np.int8)
    for b in range(m):
        pc[1 << b: 2 << b] = pc[: 1 << b] + 1
    return pc


@lru_cache(maxsize=16)
def _stage_rows(m: int, k: int) -> tuple[np.ndarray | None, ...]:
    """For bit b of an m-bit index, the rows of ``a.reshape(-1, 2, 2^b)`` (numbered by bits
    b+1 .. m−1) with at most k bits set; None where that is (nearly) every row."""
    pc = _popcounts8(max(m - 1, 0))
    out = []
    for b in range(m):
        nrows = 1 << (m - 1 - b)
        sel = np.flatnonzero(pc[:nrows] <= k)
        out.append(None if sel.size >= _ROWS_FULL * nrows else sel)
    return tuple(out)


def _lae(x: np.ndarray, y: np.ndarray, tmp: np.ndarray) -> None:
    """In place x ← ln(eˣ + eʸ), with tmp a scratch array of x's shape.

    The same formula as ``np.logaddexp`` (max + log1p(exp(min − max))) spelled as whole-array
    ufuncs, which numpy vectorises (SIMD exp/log1p, AVX-512 on the development machine);
    ``np.logaddexp`` runs an element at a time and was ~4× slower on long arrays. Where both
    are −∞, min − max is nan: clamping it to 0 gives −∞ + ln 2 = −∞.
    """
    if x.size <= _LAE_SMALL:
        np.logaddexp(x, y, out=x)
        return
    np.minimum(x, y, out=tmp)
    np.maximum(x, y, out=x)
    with np.errstate(invalid="ignore"):
        np.subtract(tmp, x, out=tmp)                # −|x − y|, exactly
    np.fmin(tmp, 0.0, out=tmp)
    np.exp(tmp, out=tmp)
    np.log1p(tmp, out=tmp)
    np.add(x, tmp, out=x)


def _zeta_down(a: np.ndarray, k: int | None = None, tmp: np.ndarray | None = None) -> None:
    """In place: a(S) ← logsumexp_{G ⊆ S} a(G), where a is −∞ on every set larger than k
    (default: no bound)."""
    m = a.size.bit_length() - 1
    rows = _stage_rows(m, m if k is None else k)
    tmp = np.empty(a.size // 2) if tmp is None else tmp
    for b in range(m):
        v = a.reshape(-1, 2, 1 << b)
        r = rows[b]
        if r is None:
            _lae(v[:, 1, :], v[:, 0, :], tmp[: a.size // 2].reshape(-1, 1 << b))
        else:                      # other rows: every subset agreeing on bits > b is too big
            x = v[r, 1, :]
            _lae(x, v[r, 0, :], tmp[: x.size].reshape(x.shape))
            v[r, 1, :] = x


def _zeta_up(a: np.ndarray, k: int | None = None, tmp: np.ndarray | None = None) -> None:
    """In place: a(S) ← logsumexp_{U ⊇ S} a(U) — exact on the sets of size ≤ k (default: all
    sets); larger sets are left holding partial sums."""
    m = a.size.bit_length() - 1
    rows = _stage_rows(m, m if k is None else k)
    tmp = np.empty(a.size // 2) if tmp is None else tmp
    for b in range(m - 1, -1, -1):
        v = a.reshape(-1, 2, 1 << b)
        r = rows[b]
        if r is None:
            _lae(v[:, 0, :], v[:, 1, :], tmp[: a.size // 2].reshape(-1, 1 << b))
        else:                      # other rows already hold > k elements: never needed
            x = v[r, 0, :]
            _lae(x, v[r, 1, :], tmp[: x.size].reshape(x.shape))
            v[r, 0, :] = x


def _max_down(best: np.ndarray, k: int) -> None:
    """In place: best(S) ← max_{G ⊆ S} best(G), where best is −∞ on the sets larger than k.

    Only the values: which G attains the maximum is looked up afterwards for the n families
    of the MAP DAG (:func:`_best_subset`), so no table of arguments is kept."""
    m = best.size.bit_length() - 1
    rows = _stage_rows(m, k)
    for b in range(m):
        v = best.reshape(-1, 2, 1 << b)
        r = rows[b]
        if r is None:
            np.maximum(v[:, 1, :], v[:, 0, :], out=v[:, 1, :])
        else:
            x = v[r, 1, :]
            np.maximum(x, v[r, 0, :], out=x)
            v[r, 1, :] = x


def _best_subset(idx: np.ndarray, vals: np.ndarray, within: int) -> int:
    """Among candidate sets ``idx`` (with values ``vals``) inside ``within``, one of highest
    value — the one with fewest elements, then the smallest, so that no parent is spurious
    (under ρ = 1/C(n−1, |G|) an intervened node scores the same with no parents and with
    all of them)."""
    inside = (idx & ~within) == 0
    i, v = idx[inside], vals[inside]
    top = i[v == v.max()]
    return int(top[np.lexsort((top, popcount(top)))[0]])


def _layers(n: int) -> list[np.ndarray]:
    """All subsets of n bits grouped by size, each group ascending."""
    pc = _popcounts8(n)
    order = np.argsort(pc, kind="stable").astype(np.int64, copy=False)
    bounds = np.searchsorted(pc[order], np.arange(n + 2))
    return [order[bounds[k]:bounds[k + 1]] for k in range(n + 1)]


def _layer_pairs(layer: np.ndarray, n: int, members: bool):
    """Chunks (S, B) of a layer of sets: ``B[j, t] = 2^i`` for the j-th smallest element i of
    S[t] (members=True) or of its complement — column-major, so that every later step and
    the reductions over j run on contiguous rows."""
    size = bin(int(layer[0])).count("1") if layer.size else 0
    c = size if members else n - size
    step = max(1, _PAIR_CHUNK // max(c, 1))
    for a in range(0, layer.size, step):
        S = layer[a:a + step]
        x = S.copy() if members else S ^ ((1 << n) - 1)
        low = np.empty((c, S.size), dtype=np.int64)
        for j in range(c):                          # peel off the lowest set bit
            np.bitwise_and(x, -x, out=low[j])
            x ^= low[j]
        yield S, low


def _bit_index(low: np.ndarray) -> np.ndarray:
    """i for each power of two 2^i: the exponent field of its (exact) float64 value."""
    return (low.astype(np.float64).view(np.int64) >> 52) - 1023


def _flat_index(W: np.ndarray, low: np.ndarray, n: int) -> np.ndarray:
    """Index into a flattened ``(n, 2^(n−1))`` table of the entry (node i, set W ∌ i) with
    low = 2^i: row i, and W's compressed index — the bits above i moved down by one, i.e.
    W − (W ∩ {i+1, …}) / 2."""
    idx = W & -low
    idx >>= 1
    np.subtract(W, idx, out=idx)
    idx += _bit_index(low) << (n - 1)
    return idx


def _logsumexp_cols(x: np.ndarray) -> np.ndarray:
    """ln Σ_j exp(x[j, t]) per column (x is overwritten); −∞ for a column of −∞."""
    mx = x.max(axis=0)
    mx[~np.isfinite(mx)] = 0.0
    np.subtract(x, mx, out=x)
    np.exp(x, out=x)
    with np.errstate(divide="ignore"):
        return np.log(x.sum(axis=0)) + mx


def _order_sums(alpha: np.ndarray, layers: list[np.ndarray], n: int):
    """ln L(S) and ln R(V \\ W) (as Rc[W]) over all subsets, layer by layer."""
    L = np.full(1 << n, -np.inf)
    L[0] = 0.0
    flat = alpha.reshape(-1)
    for k in range(1, n + 1):                       # L(S) from the sets one smaller
        for S, low in _layer_pairs(layers[k], n, members=True):
            prev = S ^ low
            x = L[prev]
            x += flat[_flat_index(prev, low, n)]
            L[S] = _logsumexp_cols(x)
    full = (1 << n) - 1
    Rc = np.full(1 << n, -np.inf)
    Rc[full] = 0.0
    for k in range(n - 1, -1, -1):                  # Rc(W) from the sets one larger
        for W, low in _layer_pairs(layers[k], n, members=False):
            x = Rc[W | low]
            x += flat[_flat_index(W, low, n)]
            Rc[W] = _logsumexp_cols(x)
    return L, Rc


def exact_dp(table: FamilyTable, *, with_map: bool = True, progress=None) -> DPResult:
    """Exact posterior edge marginals and (optionally) the MAP DAG of a family table."""
    from graspaff.compiler.learn.structure import DP_MAX_VARS  # the one limit; lazy (cycle): structure imports dp
    n = table.n
    if n > DP_MAX_VARS:
        raise ValueError(f"exact DP holds at most {DP_MAX_VARS} variables (2^n subsets), got {n}")
    step, total = 0, 2 * n + 3                       # n α, L, R, n K, MAP

    def tick():
        nonlocal step
        step += 1
        if progress is not None:
            progress("dp", step, total)

    m = 1 << (n - 1)
    tmp = np.empty(max(m // 2, 1))
    kmax = [_max_size(table, i) for i in range(n)]
    alpha = np.empty((n, m))
    for i in range(n):
        alpha[i] = table.dense(i, _family_log_beta(table, i))
        _zeta_down(alpha[i], kmax[i], tmp)
        tick()
    layers = _layers(n)
    L, Rc = _order_sums(alpha, layers, n)
    del alpha
    tick()
    tick()
    full = (1 << n) - 1
    logz = float(L[full])
    if not np.isfinite(logz):
        raise ValueError("no DAG has positive prior weight under the edge mask and fan-in")

    edges = np.zeros((n, n))
    K = np.empty(m)
    for v in range(n):
        # the sets without v, in compressed order, are the [:, 0, :] half of this view
        np.add(L.reshape(-1, 2, 1 << v)[:, 0, :], Rc.reshape(-1, 2, 1 << v)[:, 1, :],
               out=K.reshape(-1, 1 << v))                # γ_v, then K_v in place
        _zeta_up(K, kmax[v], tmp)
        fam = table.masks[v]
        w = np.exp(_family_log_beta(table, v) + K[compress(fam, v)] - logz)
        bits = ((fam[:, None] >> np.arange(n)) & 1).astype(np.float64)
        edges[:, v] = bits.T @ w
        tick()
    del K, tmp, L, Rc
    np.clip(edges, 0.0, 1.0, out=edges)
    if with_map:
        parents, score = map_dag(table, layers=layers)
    else:
        parents, score = tuple(() for _ in range(n)), float("nan")
    tick()
    return DPResult(edges=edges, log_evidence=logz, map_parents=parents, map_score=score)


def map_dag(table: FamilyTable, *, beta: list[np.ndarray] | None = None,
            layers: list[np.ndarray] | None = None,
            prior: bool = True) -> tuple[tuple[tuple[int, ...], ...], float]:
    """Silander & Myllymäki: the DAG maximising Σ_i ln β_i(G_i), and that maximum.

    With ``prior=False`` the structure prior is left out: the DAG of highest BDeu score
    (what score-based searches such as pgmpy's maximise). ``beta`` (dense, as from
    :func:`log_beta`) overrides both.

    Ties break deterministically: the smallest node index as the sink, and between equally
    good parent sets the one with fewest parents, then the smallest bitmask (so no spurious
    parents).
    """
    n = table.n
    layers = _layers(n) if layers is None else layers
    m = 1 << (n - 1)
    best = np.empty((n, m))
    cands: list[tuple[np.ndarray, np.ndarray]] = []   # per node: compressed sets, their values
    for i in range(n):
        if beta is not None:
            idx = np.flatnonzero(np.isfinite(beta[i]))
            cands.append((idx, np.asarray(beta[i])[idx]))
            best[i] = beta[i]
            k = int(_popcounts8(n - 1)[idx].max()) if idx.size else 0
        else:
            vals = _family_log_beta(table, i) if prior else table.loglik[i]
            cands.append((compress(table.masks[i], i), vals))
            best[i] = table.dense(i, vals)
            k = _max_size(table, i)
        _max_down(best[i], k)
    score = np.full(1 << n, -np.inf)
    score[0] = 0.0
    sink = np.full(1 << n, -1, dtype=np.int8)
    flat = best.reshape(-1)
    for k in range(1, n + 1):
        for S, low in _layer_pairs(layers[k], n, members=True):
            prev = S ^ low
            cand = score[prev]
            cand += flat[_flat_index(prev, low, n)]
            # argmax takes the first maximum: the smallest node index as the sink
            j = np.argmax(cand, axis=0)
            t = np.arange(S.size)
            score[S] = cand[j, t]
            sink[S] = _bit_index(low[j, t])
    del best, flat
    full = (1 << n) - 1
    if not np.isfinite(score[full]):
        raise ValueError("no DAG has positive prior weight under the edge mask and fan-in")
    parents: list[tuple[int, ...]] = [()] * n
    W = full
    while W:
        s = int(sink[W])
        W ^= 1 << s
        pmask = int(expand(_best_subset(*cands[s], int(compress(W, s))), s))
        parents[s] = tuple(j for j in range(n) if pmask >> j & 1)
    return tuple(parents), float(score[full])
