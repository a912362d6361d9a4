"""Cut points that minimise held-out log loss, found by an exact segment DP (the default
method, ``held-out``; docs/method.md, "Measured features: learned cut points").

The table answers P(goal | object, action) for objects it has not seen, so the cut points
are chosen by the loss of that answer on objects held out: each training object in turn
(leave-one-object-out; an object's trials never straddle a fold), or, without object names,
:data:`.select.ROW_FOLDS` folds of rows dealt by value rank (:func:`.select.folds_of_rows`).
The model scored is the goal's whole family — the feature's bin and every other object
feature and action (``zf``: their configuration, compact codes) — fitted on the other folds
as the build fits it: posterior mean with a BDeu prior of ESS
:data:`.select.PARAM_ESS_SHARE` × the fold's training rows, over
``n_states · q_other · r`` cells (:func:`.select.family_loss`).

Why a DP is exact: the family's cells are (bin, other configuration); a held-out row's
probability depends only on the counts of its own bin's cells, and those are the counts of
the bin's rows minus the held-out fold's own. So the total held-out loss is a sum over the
bins of a term that depends on the bin's rows alone (:func:`segment_losses`), and the
least-loss partition over the candidate boundaries into k bins is a dynamic programme over
segments, for every k at once (:func:`best_partitions`). The build scores the
*placement* with fewer parents than the whole family (``place``: the actions and the object
features that keep cells populated, or the actions alone when the trials can weigh all the
others in, :func:`.resolve.placement`) and the number of bins with
the whole family; docs/method.md says why. The features the placement leaves out enter it,
with enough trials, as a fixed factor — their likelihood ratio P(goal | them, parents) /
P(goal | parents), fitted without the held-out fold (:func:`segment_losses_weighted`):
without it, with 30 objects, one feature's cuts chase the effect of another through the
training objects' chance association. Candidates: midpoints between
adjacent objects' median measurements (:func:`.cuts.object_candidates`), else between
values (:func:`.cuts.candidates`). The number of bins is the k of least *nested* held-out
loss (:func:`nested_losses`: each object scored under the placement chosen without its own
loss; ties, to rounding, go to fewer bins): the plain held-out loss of a placement picked by
that same loss is optimistic, the more so the more cuts. Deterministic: no random split, no
seed, ties to the lower boundary.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.measure.cuts import candidates, object_candidates
from graspaff.compiler.measure.select import PARAM_ESS_SHARE, folds_of_rows

__all__ = ["NESTED_BINS", "OFFSET_ROWS_PER_CELL", "best_partitions", "held_out_cuts",
           "nested_losses", "other_ratios", "segment_losses", "segment_losses_weighted"]

# relative slack under which two losses are equal (ties go to fewer bins / lower cuts)
_TIE = 1e-9
#: the number of bins by the nested held-out loss (:func:`nested_losses`); False: by the
#: plain leave-one-object-out loss of each k's placement (the method before; the tests'
#: and the benchmark's ablation)
NESTED_BINS = True
#: rows per cell of the other features' factor (other configurations × placement's × goal
#: states) from which the placement weighs them in (:func:`held_out_cuts`)
OFFSET_ROWS_PER_CELL = 10.0


def _runs(term: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per run of columns ``lo[f]:hi[f]`` of ``term``: the row sums (``(rows, runs)``)."""
    cs = np.concatenate([np.zeros((term.shape[0], 1)), np.cumsum(term, axis=1)], axis=1)
    return cs[:, hi] - cs[:, lo]


def _cumulated(seg: np.ndarray, idx: np.ndarray, width: int, g: int) -> np.ndarray:
    """``(g, width)``: row ``a`` counts, per column ``idx``, the rows in segments before
    boundary ``a`` (``seg``: each row's segment of the ``g - 1``)."""
    per = np.bincount(seg * width + idx, minlength=(g - 1) * width).reshape(g - 1, width)
    return np.concatenate([np.zeros((1, width)), np.cumsum(per, axis=0, dtype=np.float64)])


def _boundaries(back: np.ndarray, k: int, g: int) -> list[int]:
    """The interior boundaries of the best partition into ``k`` segments, read back from
    the DP's ``back[k, b]`` (the last boundary before ``b``)."""
    cut, b = [], g - 1
    while k > 1:
        b = int(back[k, b])
        cut.append(b)
        k -= 1
    return sorted(cut)


def segment_losses(fold: np.ndarray, zf: np.ndarray, y: np.ndarray, bounds: np.ndarray,
                   alpha: np.ndarray, r: int, by_fold: int = 0):
    """``L[a, b]``: the held-out log loss (nats) of the rows between boundary ``a`` and ``b``
    (rows sorted by value; ``a < b``) when they form one bin; ``+inf`` where ``a >= b``.
    ``fold``, ``zf``, ``y``: per sorted row its fold, other-parent configuration and goal
    code; ``alpha[f]``: the prior count per cell when fold ``f`` is held out.

    A held-out row of fold f in cell (c, goal state t) has probability
    ``(N[c,t] - n_f[c,t] + alpha_f) / (N[c] - n_f[c] + r alpha_f)`` with ``N`` the bin's
    counts and ``n_f`` the fold's own; rows of one (fold, c, t) "atom" share it, so the
    segment's loss is a sum over atoms and every count is a difference of cumulated counts
    at the two boundaries: memory O(G · atoms), atoms ≤ rows. ``by_fold`` (the number of
    folds): ``(L, per)``, ``per`` ``(G, G, folds)`` each fold's own held-out loss (zeros where
    ``a >= b``)."""
    g = len(bounds)
    n = len(y)
    seg = np.searchsorted(bounds[1:], np.arange(n), side="right")   # segment of each row
    n_c = int(zf.max()) + 1 if n else 1
    cy = zf * r + y
    _, fc = np.unique(fold * n_c + zf, return_inverse=True)
    atom_key = fold.astype(np.int64) * (n_c * r) + cy
    uatom, atom = np.unique(atom_key, return_inverse=True)
    fc, atom = fc.reshape(-1), atom.reshape(-1)
    # per atom: its fold, cell and (fold, cell)
    a_fold = uatom // (n_c * r)
    a_cy = uatom % (n_c * r)
    a_c = a_cy // r
    a_fc = np.zeros(len(uatom), dtype=np.int64)
    a_fc[atom] = fc

    def cum(idx: np.ndarray, width: int) -> np.ndarray:
        return _cumulated(seg, idx, width, g)

    c_atom = cum(atom, len(uatom))
    c_cy = cum(cy, n_c * r)
    c_c = cum(zf, n_c)
    c_fc = cum(fc, int(fc.max()) + 1 if n else 1)
    al = alpha[a_fold]
    out = np.full((g, g), np.inf)
    if by_fold:
        per = np.zeros((g, g, by_fold))
        # atoms are sorted fold-major: each fold's atoms are one run of columns
        f_lo = np.searchsorted(a_fold, np.arange(by_fold), side="left")
        f_hi = np.searchsorted(a_fold, np.arange(by_fold), side="right")
    for a in range(g - 1):
        k = c_atom[a + 1:] - c_atom[a]                              # (g-a-1, atoms)
        num = (c_cy[a + 1:] - c_cy[a])[:, a_cy] - k + al
        den = (c_c[a + 1:] - c_c[a])[:, a_c] - (c_fc[a + 1:] - c_fc[a])[:, a_fc] + r * al
        term = -(k * (np.log(num) - np.log(den)))
        out[a, a + 1:] = term.sum(axis=1)
        if by_fold:
            per[a, a + 1:] = _runs(term, f_lo, f_hi)
    return (out, per) if by_fold else out


def segment_losses_weighted(fold: np.ndarray, zc: np.ndarray, zb: np.ndarray, y: np.ndarray,
                            bounds: np.ndarray, alpha: np.ndarray, r: int,
                            w: np.ndarray, by_fold: int = 0):
    """:func:`segment_losses` with the other object features as a fixed factor: a held-out
    row of fold f in bin cell c (``zc``: the placement's parents) whose other features take
    configuration b (``zb``) has probability
    ``(N[c,t] - n_f[c,t] + alpha_f) w[f,b,t] / sum_u (N[c,u] - n_f[c,u] + alpha_f) w[f,b,u]``
    — the bin's estimate times the others' likelihood ratio ``w[f, b, t] = P_f(t | b) /
    P_f(t)`` (fitted without fold f), normalised. The bin's denominator cancels, so a
    segment's loss is again a sum over (fold, c, b, t) atoms of differences of cumulated
    counts: the DP stays exact. ``by_fold``: per fold, as :func:`segment_losses`."""
    g = len(bounds)
    n = len(y)
    seg = np.searchsorted(bounds[1:], np.arange(n), side="right")
    n_c = int(zc.max()) + 1 if n else 1
    n_b = int(zb.max()) + 1 if n else 1
    n_f = int(fold.max()) + 1 if n else 1
    key = ((fold.astype(np.int64) * n_c + zc) * n_b + zb) * r + y
    uatom, atom = np.unique(key, return_inverse=True)
    atom = atom.reshape(-1)
    a_y = uatom % r
    a_b = (uatom // r) % n_b
    a_c = (uatom // (r * n_b)) % n_c
    a_f = uatom // (r * n_b * n_c)
    # last segment holding a row of each atom: an atom (one object's rows) spans few
    # segments, so the rows of segments from a on touch only atoms ending at or after a
    a_last = np.zeros(len(uatom), dtype=np.int64)
    np.maximum.at(a_last, atom, seg)

    def cum(idx: np.ndarray, width: int) -> np.ndarray:
        return _cumulated(seg, idx, width, g)

    c_atom = cum(atom, len(uatom))
    c_cy = cum(zc * r + y, n_c * r)
    c_fcy = cum((fold * n_c + zc) * r + y, n_f * n_c * r)
    ys = np.arange(r)
    col_cy = a_c[:, None] * r + ys                        # (atoms, r)
    col_fcy = (a_f * n_c + a_c)[:, None] * r + ys
    W = w[a_f, a_b]                                       # (atoms, r)
    al = alpha[a_f][:, None]
    out = np.full((g, g), np.inf)
    if by_fold:
        per = np.zeros((g, g, by_fold))
    for a in range(g - 1):
        live = np.flatnonzero(a_last >= a)
        k = c_atom[a + 1:, live] - c_atom[a, live]
        m = ((c_cy[a + 1:] - c_cy[a])[:, col_cy[live]]
             - (c_fcy[a + 1:] - c_fcy[a])[:, col_fcy[live]] + al[live])   # (g-a-1, live, r)
        mw = m * W[live]
        num = mw[:, np.arange(len(live)), a_y[live]]
        term = k * (np.log(mw.sum(axis=2)) - np.log(num))
        out[a, a + 1:] = term.sum(axis=1)
        if by_fold:
            lf = a_f[live]                                 # fold-major, as the atoms
            per[a, a + 1:] = _runs(term, np.searchsorted(lf, np.arange(by_fold), side="left"),
                                   np.searchsorted(lf, np.arange(by_fold), side="right"))
    return (out, per) if by_fold else out


def other_ratios(fold: np.ndarray, zb: np.ndarray, y: np.ndarray, r: int, n_folds: int,
                 zc: np.ndarray | None = None) -> np.ndarray:
    """``w[f, b, t] = P_f(t | b, c) / P_f(t | c)``: the other object features' likelihood
    ratio for each fold, fitted on the other folds (posterior means, prior ESS
    :data:`.select.PARAM_ESS_SHARE` × training rows over the cells). ``zb`` the rows'
    configuration of the other features *and* ``zc`` (``b = other · n_c + c``), ``zc`` the
    placement's parents (``None``: none)."""
    n_b = int(zb.max()) + 1 if len(zb) else 1
    zc = np.zeros(len(zb), dtype=np.int64) if zc is None else zc
    n_c = int(zc.max()) + 1 if len(zc) else 1
    tot_by = np.bincount(zb * r + y, minlength=n_b * r).reshape(n_b, r).astype(np.float64)
    own_by = np.bincount((fold * n_b + zb) * r + y,
                         minlength=n_folds * n_b * r).reshape(n_folds, n_b, r)
    by = tot_by[None] - own_by                            # (F, B, r)
    tot_cy = np.bincount(zc * r + y, minlength=n_c * r).reshape(n_c, r).astype(np.float64)
    own_cy = np.bincount((fold * n_c + zc) * r + y,
                         minlength=n_folds * n_c * r).reshape(n_folds, n_c, r)
    cy = tot_cy[None] - own_cy                            # (F, C, r)
    n_tr = by.sum(axis=(1, 2))[:, None, None]
    a_b = PARAM_ESS_SHARE * n_tr / (n_b * r)
    a_0 = PARAM_ESS_SHARE * n_tr / (n_c * r)
    p_b = (by + a_b) / (by.sum(axis=2, keepdims=True) + r * a_b)
    p_0 = (cy + a_0) / (cy.sum(axis=2, keepdims=True) + r * a_0)
    # the configuration b of the other features carries its c: b % n_c
    return p_b / p_0[:, np.arange(n_b) % n_c]


def best_partitions(L: np.ndarray, kmax: int) -> tuple[list[list[int]], list[float]]:
    """For k = 1..kmax (as far as the boundaries allow): the interior boundary indices of the
    least-loss partition of ``0..G-1`` into k segments under segment losses ``L``, and its
    loss. Ties go to the lower boundary (the first minimum)."""
    g = L.shape[0]
    kmax = min(kmax, g - 1)
    best = np.full((kmax + 1, g), np.inf)
    back = np.zeros((kmax + 1, g), dtype=np.int64)
    best[1, 1:] = L[0, 1:]
    for k in range(2, kmax + 1):
        for b in range(k, g):
            cand = best[k - 1, :b] + L[:b, b]
            j = int(np.argmin(cand))
            best[k, b], back[k, b] = cand[j], j
    parts = [_boundaries(back, kk, g) for kk in range(1, kmax + 1)]
    return parts, [float(best[kk, g - 1]) for kk in range(1, kmax + 1)]


def nested_losses(Lp3: np.ndarray, L3: np.ndarray, n_parts: int) -> np.ndarray:
    """Per number of bins k = 1..``n_parts``: the *nested* held-out loss — for each fold o,
    the placement into k bins chosen by the placement's held-out loss of the other folds
    alone (``Lp3`` summed over folds but o), and fold o's whole-family held-out loss
    (``L3[..., o]``) under that placement; summed over the folds. ``Lp3``, ``L3``:
    per-fold segment losses ``(G, G, folds)`` (:func:`segment_losses` with ``by_fold``).

    The plain leave-one-object-out loss of the chosen placement is optimistic: the
    placement was picked with the held-out object's own loss, and the more cuts, the more
    placements to pick among. Here an object's loss never helped pick the cuts it is scored
    with (the other folds' fits still count its rows, which keeps it one DP per fold), so
    the comparison between numbers of bins no longer favours more bins for the search's
    optimism."""
    g, _, n_f = Lp3.shape
    tot = Lp3.sum(axis=2)
    tot[np.tril_indices(g)] = np.inf
    Lo = tot[None] - np.moveaxis(Lp3, 2, 0)               # (folds, G, G): without fold o
    # best_partitions for every fold at once (same recurrence, same first-minimum ties)
    kmax = min(n_parts, g - 1)
    best = np.full((n_f, kmax + 1, g), np.inf)
    back = np.zeros((n_f, kmax + 1, g), dtype=np.int64)
    best[:, 1, 1:] = Lo[:, 0, 1:]
    for k in range(2, kmax + 1):
        for b in range(k, g):
            cand = best[:, k - 1, :b] + Lo[:, :b, b]
            j = np.argmin(cand, axis=1)
            back[:, k, b] = j
            best[:, k, b] = cand[np.arange(n_f), j]
    out = np.zeros(n_parts)
    for o in range(n_f):
        for kk in range(1, kmax + 1):
            p = _boundaries(back[o], kk, g)
            out[kk - 1] += sum(L3[a, b, o] for a, b in zip([0, *p], [*p, g - 1]))
    return out


def held_out_cuts(x, y, zf, *, r: int, n_states: int, q_other: float, max_states: int,
                  groups=None, place: tuple[np.ndarray, float] | None = None,
                  offset: tuple[np.ndarray, float] | None = None
                  ) -> tuple[tuple[float, ...], dict]:
    """The cut points chosen by held-out loss (module docstring) and what was found:
    ``{"bins": k, "folds": n, "candidates": G, "loss": [per k, nats], "nested_loss": [per
    k, nats: what k is chosen by, :data:`NESTED_BINS`]}``. ``zf``: the rows'
    configuration of the goal's other parents (compact codes), ``q_other`` their number of
    configurations (the prior's cell count), ``groups``: the rows' objects.

    ``place``: (configuration, number of configurations) of the parents the *placement*
    is scored with, when not the whole family (the build passes the actions: see the
    module docstring); the number of bins is then chosen by the whole family's (nested)
    held-out loss of each k's placement. ``None``: the partition of least whole-family loss.

    ``offset``: (configuration, number of configurations) of the object features the
    placement leaves out. When the trials give every cell of their factor (those
    configurations × the placement's × goal states) :data:`OFFSET_ROWS_PER_CELL` rows on
    average, the placement weighs them in as a fixed likelihood ratio
    (:func:`segment_losses_weighted`, ``"weighed": True``): the cut points then stop chasing
    what the left-out features explain among the few training objects."""
    x = np.asarray(x, dtype=np.float64)
    y, zf = np.asarray(y, dtype=np.int64), np.asarray(zf, dtype=np.int64)
    weighed = False
    found = object_candidates(x, groups) if groups is not None else None
    mids, pos = found if found is not None else candidates(x)
    fold, n_folds = folds_of_rows(x, groups)
    if len(mids) == 0:
        return (), {"bins": 1, "folds": n_folds, "candidates": 0, "loss": [], "weighed": False}
    order = np.argsort(x, kind="stable")
    bounds = np.concatenate([[0], pos, [len(x)]]).astype(np.int64)
    train_rows = len(x) - np.bincount(fold, minlength=n_folds)

    def losses_with(z: np.ndarray, q: float, by_fold: int = 0):
        alpha = PARAM_ESS_SHARE * train_rows / (n_states * q * r)
        return segment_losses(fold[order], np.asarray(z, dtype=np.int64)[order], y[order],
                              bounds, alpha, r, by_fold)

    nest = NESTED_BINS and max_states > 1
    L, L3 = losses_with(zf, q_other, n_folds) if nest else (losses_with(zf, q_other), None)
    if place is None:
        parts, losses = best_partitions(L, max_states)
        Lp3 = None
    else:
        weighed = (offset is not None and offset[1] > 1
                   and len(x) >= OFFSET_ROWS_PER_CELL * offset[1] * place[1] * r)
        if not weighed:
            Lp, Lp3 = losses_with(*place, n_folds) if nest else (losses_with(*place), None)
        else:
            zp = np.asarray(place[0], dtype=np.int64)
            zb = np.asarray(offset[0], dtype=np.int64) * (int(zp.max()) + 1) + zp
            w = other_ratios(fold, zb, y, r, n_folds, zp)
            alpha = PARAM_ESS_SHARE * train_rows / (n_states * place[1] * r)
            args = (fold[order], zp[order], zb[order],
                    y[order], bounds, alpha, r, w)
            Lp, Lp3 = (segment_losses_weighted(*args, n_folds) if nest
                       else (segment_losses_weighted(*args), None))
        parts, _ = best_partitions(Lp, max_states)
        losses = [float(sum(L[a, b] for a, b in zip([0, *p], [*p, len(bounds) - 1])))
                  for p in parts]
    # the number of bins: the least nested held-out loss (:func:`nested_losses`; ties, to
    # rounding, go to fewer bins), the placement at that k from every fold
    judged = (nested_losses(L3 if Lp3 is None else Lp3, L3, len(parts)).tolist()
              if nest else losses)
    lo = min(judged)
    k = next(i for i, v in enumerate(judged) if v <= lo + _TIE * max(1.0, abs(lo)))
    cuts = tuple(float(mids[j - 1]) for j in parts[k])
    info = {"bins": k + 1, "folds": n_folds, "candidates": int(len(mids)),
            "loss": [round(v, 6) for v in losses], "weighed": bool(weighed)}
    if nest:
        info["nested_loss"] = [round(v, 6) for v in judged]
    return cuts, info
