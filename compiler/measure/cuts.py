"""Cut points for a measured feature, learned from trials (docs/method.md, "Measured
features: learned cut points").

Four methods, one signature ``(x, y, z, ...) -> cuts``: ``x`` the raw values (N,), ``y`` the
goal's codes (N,), ``z`` the code of the goal's other parents per row (N,; actions and the
other object features, one mixed-radix index; see :mod:`.resolve`):

* :func:`bdeu_cuts` — ours, after Friedman & Goldszmidt (1996): the cut points that maximise
  the BDeu score of the goal's family with the measured feature among its parents, with a
  uniform prior over the cut points of each count. The family's score is a sum over the
  parent configurations, so it splits over the feature's bins: the best partition over the
  candidate boundaries is an exact dynamic programme over segments, O(K·G²) segment scores
  with G candidates (at most :data:`MAX_CANDIDATES`) — no local optimum, no seed.
* :func:`equal_width_cuts`, :func:`equal_frequency_cuts` — unsupervised baselines.
* :func:`mdlp_cuts` — Fayyad & Irani (1993): recursive entropy splits of ``x`` against the
  goal, stopped by their MDL criterion (bounded by ``max_states``).

Every method is deterministic: the same values give the same cuts (ties broken by the
lower boundary). Candidates are the midpoints between consecutive distinct values (or, past
:data:`MAX_CANDIDATES`, those at evenly spaced ranks), so a learned cut never coincides with
a training value.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import gammaln

__all__ = ["MAX_CANDIDATES", "bdeu_cuts", "bdeu_partitions", "candidates", "equal_frequency_cuts",
           "equal_width_cuts", "learn_cuts", "mdlp_cuts", "object_candidates", "object_medians",
           "segment_scores"]

#: candidate boundaries per feature: the segment scores cost G² · configs · goal states
MAX_CANDIDATES = 96


def candidates(x: np.ndarray, max_candidates: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(cut values, positions in sorted ``x``): midpoints between consecutive distinct
    values, at most ``max_candidates`` of them at evenly spaced ranks. Position ``p`` means
    the cut falls between sorted rows ``p - 1`` and ``p``."""
    if max_candidates is None:
        max_candidates = MAX_CANDIDATES
    xs = np.sort(np.asarray(x, dtype=np.float64))
    change = np.flatnonzero(xs[1:] > xs[:-1]) + 1          # first row of each new value
    if len(change) > max_candidates:
        # half the largest gaps between consecutive values (where objects' clusters of noisy
        # measurements part: the boundaries that matter), half evenly spaced by rank (the
        # change points nearest to N·j/(M/2+1)); ties of gaps broken by position
        gaps = xs[change] - xs[change - 1]
        half = max_candidates // 2
        by_gap = np.argsort(-gaps, kind="stable")[:half]
        want = np.linspace(0, len(xs), max_candidates - half + 2)[1:-1]
        by_rank = np.clip(np.searchsorted(change, want), 0, len(change) - 1)
        change = change[np.unique(np.concatenate([by_gap, by_rank]))]
    mids = (xs[change - 1] + xs[change]) / 2.0
    # a midpoint of two adjacent doubles may round onto the lower one: keep it above
    mids = np.where(mids > xs[change - 1], mids, xs[change])
    return mids, change


def object_medians(x: np.ndarray, inv: np.ndarray, n_objects: int) -> np.ndarray:
    """Each object's median measurement (``inv``: each row's object index, 0..n−1; every
    object has rows), indexed by object."""
    order = np.lexsort((x, inv))                       # by object, then value: one pass
    starts = np.searchsorted(inv[order], np.arange(n_objects))
    return np.array([np.median(part) for part in np.split(x[order], starts[1:])])


def object_candidates(x, groups, max_candidates: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Candidates between *objects*: the midpoints between the medians of the objects'
    measurements, adjacent in value (an object has one true value; its trials differ by
    noise only, so a cut between two of its own measurements is never the truth's), and
    their positions in sorted ``x``. ``None`` when fewer than 3 objects are named."""
    if max_candidates is None:
        max_candidates = MAX_CANDIDATES
    groups = np.asarray(groups)
    names, inv = np.unique(groups, return_inverse=True)
    if len(names) < 3 or (names == "").any():
        return None
    x = np.asarray(x, dtype=np.float64)
    med = np.unique(object_medians(x, inv.reshape(-1), len(names)))   # sorted, distinct
    mids = (med[1:] + med[:-1]) / 2.0
    xs = np.sort(x)
    pos = np.searchsorted(xs, mids, side="left")        # rows below the cut
    keep = (pos > 0) & (pos < len(xs))
    mids, pos = mids[keep], pos[keep]
    pos, first = np.unique(pos, return_index=True)      # one cut per distinct split of the rows
    mids = mids[first]
    if len(mids) > max_candidates:
        pick = np.unique(np.linspace(0, len(mids) - 1, max_candidates).round().astype(int))
        mids, pos = mids[pick], pos[pick]
    return mids, pos


def segment_scores(y_sorted: np.ndarray, z_sorted: np.ndarray, bounds: np.ndarray, r: int,
                   q0: int, n_states: int, ess: float) -> np.ndarray:
    """``S[a, b]``: the BDeu terms of the rows between boundary ``a`` and ``b`` (a < b) as one
    bin of a feature with ``n_states`` states, in the family of the goal (``r`` states) whose
    other parents take ``q0`` configurations; ``-inf`` where ``a >= b``."""
    q = n_states * q0
    a_j, a_jk = ess / q, ess / (q * r)
    g = len(bounds)
    # counts per segment between consecutive boundaries, then cumulated: G · q0 · r cells,
    # never one per row
    seg = np.searchsorted(bounds[1:], np.arange(len(y_sorted)), side="right")
    per = np.bincount((seg * q0 + z_sorted) * r + y_sorted,
                      minlength=(g - 1) * q0 * r).reshape(g - 1, q0, r).astype(np.float64)
    cum = np.concatenate([np.zeros((1, q0, r)), np.cumsum(per, axis=0)])   # (G, q0, r)
    out = np.full((g, g), -np.inf)
    base_j, base_jk = gammaln(a_j), gammaln(a_jk)
    for a in range(g - 1):
        n = cum[a + 1:] - cum[a]                               # (g-a-1, q0, r)
        n_j = n.sum(axis=2)
        s = (base_j - gammaln(a_j + n_j)).sum(axis=1) + (gammaln(a_jk + n) - base_jk).sum(axis=(1, 2))
        out[a, a + 1:] = s
    return out


def bdeu_partitions(x, y, z, *, r: int, q0: int, n_states: int, max_states: int, ess: float,
                    groups=None) -> tuple[list[tuple[float, ...]], int]:
    """The BDeu-best partition into k bins for every k = 1..max_states (as many as the
    candidates allow: a list of cut tuples, entry k-1 has k-1 cuts), and the index of the
    one the score itself prefers (with the uniform prior over cut sets). See
    :func:`bdeu_cuts`."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    found = object_candidates(x, groups) if groups is not None else None
    mids, pos = found if found is not None else candidates(x)
    if len(mids) == 0:
        return [()], 0
    bounds = np.concatenate([[0], pos, [len(x)]])
    S = segment_scores(np.asarray(y)[order], np.asarray(z)[order], bounds, r, q0, n_states, ess)
    g = len(bounds)
    kmax = min(max_states, g - 1)
    best = np.full((kmax + 1, g), -np.inf)
    back = np.zeros((kmax + 1, g), dtype=np.int64)
    best[1, 1:] = S[0, 1:]
    for k in range(2, kmax + 1):
        for b in range(k, g):
            cand = best[k - 1, :b] + S[:b, b]
            j = int(np.argmax(cand))                          # first maximum: deterministic
            best[k, b], back[k, b] = cand[j], j
    # uniform prior over the subsets of k-1 boundaries the data offer (every change between
    # consecutive distinct values, not only the candidates searched): -log C(B, k-1), the
    # description length of the cut points in Friedman & Goldszmidt's score
    xs = np.sort(x)
    n_cand = max(int(np.count_nonzero(xs[1:] > xs[:-1])), g - 2)
    total = [best[k, g - 1] - (math.lgamma(n_cand + 1) - math.lgamma(k)
                                - math.lgamma(n_cand - k + 2))
             for k in range(1, kmax + 1)]
    out = []
    for k_bins in range(1, kmax + 1):
        cuts, b, k = [], g - 1, k_bins
        while k > 1:
            j = int(back[k, b])
            cuts.append(float(mids[j - 1]))
            b, k = j, k - 1
        out.append(tuple(sorted(cuts)))
    return out, int(np.argmax(total))


def bdeu_cuts(x, y, z, *, r: int, q0: int, n_states: int, max_states: int, ess: float,
              groups=None) -> tuple[float, ...]:
    """The cut points (at most ``max_states - 1``) of the best BDeu partition; see the module
    docstring. ``n_states`` is the variable's number of states (the score's q counts all of
    them, used or not, so partitions with fewer bins compare on the same footing).
    ``groups``: the object of each row; with named objects the candidates lie between
    objects (:func:`object_candidates`). The number of bins by the score alone (the build
    chooses it by held-out loss instead: :mod:`.select`)."""
    parts, chosen = bdeu_partitions(x, y, z, r=r, q0=q0, n_states=n_states,
                                    max_states=max_states, ess=ess, groups=groups)
    return parts[chosen]


def equal_width_cuts(x, y=None, z=None, *, max_states: int, **_) -> tuple[float, ...]:
    """``max_states`` bins of equal width over the observed values' span."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi = float(x.min()), float(x.max())
    if not hi > lo:
        return ()
    return tuple(float(lo + (hi - lo) * k / max_states) for k in range(1, max_states))


def equal_frequency_cuts(x, y=None, z=None, *, max_states: int, **_) -> tuple[float, ...]:
    """Cuts at the ``k / max_states`` quantiles, moved to the candidate midpoints (so no
    training value lies on a cut); duplicates dropped."""
    x = np.asarray(x, dtype=np.float64)
    mids, pos = candidates(x, max_candidates=len(x))
    if len(mids) == 0:
        return ()
    out = []
    for k in range(1, max_states):
        j = int(np.argmin(np.abs(pos - len(x) * k / max_states)))
        out.append(float(mids[j]))
    return tuple(sorted(set(out)))


def _entropy(counts: np.ndarray) -> float:
    n = counts.sum()
    p = counts[counts > 0] / n
    return float(-(p * np.log2(p)).sum())


def mdlp_cuts(x, y, z=None, *, r: int, max_states: int, **_) -> tuple[float, ...]:
    """Fayyad & Irani's MDLP: split where the class (goal) entropy drops most, recursively,
    while the gain passes their MDL test; at most ``max_states - 1`` cuts, the ones of
    largest gain first."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    ys = np.asarray(y)[order]
    mids, pos = candidates(x, max_candidates=len(x))
    onehot = np.zeros((len(ys) + 1, r))
    onehot[np.arange(1, len(ys) + 1), ys] = 1.0
    cum = np.cumsum(onehot, axis=0)

    def best_split(lo: int, hi: int):
        inside = [(j, p) for j, p in enumerate(pos) if lo < p < hi]
        if not inside:
            return None
        whole = cum[hi] - cum[lo]
        n = hi - lo
        ent = _entropy(whole)
        top = None
        for j, p in inside:
            left, right = cum[p] - cum[lo], whole - (cum[p] - cum[lo])
            e = ((p - lo) * _entropy(left) + (hi - p) * _entropy(right)) / n
            if top is None or e < top[0] - 1e-12:
                top = (e, j, p, left, right)
        e, j, p, left, right = top
        gain = ent - e
        k, k1, k2 = (int((c > 0).sum()) for c in (whole, left, right))
        delta = math.log2(3 ** k - 2) - (k * ent - k1 * _entropy(left) - k2 * _entropy(right))
        if gain <= (math.log2(n - 1) + delta) / n:
            return None
        return gain, j, p

    cuts: list[float] = []
    frontier = [(0, len(ys))]
    pending = []
    while frontier or pending:
        for lo, hi in frontier:
            s = best_split(lo, hi)
            if s is not None:
                pending.append((s[0], s[1], s[2], lo, hi))
        frontier = []
        if not pending or len(cuts) >= max_states - 1:
            break
        pending.sort(key=lambda t: (-t[0], t[1]))
        gain, j, p, lo, hi = pending.pop(0)
        cuts.append(float(mids[j]))
        frontier = [(lo, p), (p, hi)]
    return tuple(sorted(cuts))


_METHODS = {"bdeu": bdeu_cuts, "equal-width": equal_width_cuts,
            "equal-frequency": equal_frequency_cuts, "mdlp": mdlp_cuts}


def learn_cuts(method: str, x, y, z, *, r: int, q0: int, n_states: int, max_states: int,
               ess: float, groups=None) -> tuple[float, ...]:
    """The cut points ``method`` learns (one of ``graspaff.schema.LEARN_METHODS``);
    ``groups`` (the rows' objects) steers the BDeu search's candidates."""
    if method == "bdeu":
        return bdeu_cuts(x, y, z, r=r, q0=q0, n_states=n_states, max_states=max_states,
                         ess=ess, groups=groups)
    return _METHODS[method](x, y, z, r=r, q0=q0, n_states=n_states, max_states=max_states, ess=ess)
