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
features that keep cells populated, :func:`.resolve.placement`) and the number of bins with
the whole family; docs/method.md says why. The features the placement leaves out enter it,
with enough trials, as a fixed factor — their likelihood ratio P(goal | them, parents) /
P(goal | parents), fitted without the held-out fold (:func:`segment_losses_weighted`):
without it, with 30 objects, one feature's cuts chase the effect of another through the
training objects' chance association. Candidates: midpoints between
adjacent objects' median measurements (:func:`.cuts.object_candidates`), else between
values (:func:`.cuts.candidates`). The number of bins is the k of least loss (ties, to
rounding, go to fewer bins). Deterministic: no random split, no seed, ties to the lower
boundary.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.measure.cuts import candidates, object_candidates
from graspaff.compiler.measure.select import PARAM_ESS_SHARE, folds_of_rows

__all__ = ["OFFSET_ROWS_PER_CELL", "best_partitions", "held_out_cuts", "other_ratios",
           "segment_losses", "segment_losses_weighted"]

# relative slack under which two losses are equal (ties go to fewer bins / lower cuts)
_TIE = 1e-9
#: rows per cell of the other features' factor (other configurations × placement's × goal
#: states) from which the placement weighs them in (:func:`held_out_cuts`)
OFFSET_ROWS_PER_CELL = 10.0


def segment_losses(fold: np.ndarray, zf: np.ndarray, y: np.ndarray, bounds: np.ndarray,
                   alpha: np.ndarray, r: int) -> np.ndarray:
    """``L[a, b]``: the held-out log loss (nats) of the rows between boundary ``a`` and ``b``
    (rows sorted by value; ``a < b``) when they form one bin; ``+inf`` where ``a >= b``.
    ``fold``, ``zf``, ``y``: per sorted row its fold, other-parent configuration and goal
    code; ``alpha[f]``: the prior count per cell when fold ``f`` is held out.

    A held-out row of fold f in cell (c, goal state t) has probability
    ``(N[c,t] - n_f[c,t] + alpha_f) / (N[c] - n_f[c] + r alpha_f)`` with ``N`` the bin's
    counts and ``n_f`` the fold's own; rows of one (fold, c, t) "atom" share it, so the
    segment's loss is a sum over atoms and every count is a difference of cumulated counts
    at the two boundaries: memory O(G · atoms), atoms ≤ rows."""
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
        per = np.bincount(seg * width + idx, minlength=(g - 1) * width).reshape(g - 1, width)
        return np.concatenate([np.zeros((1, width)), np.cumsum(per, axis=0, dtype=np.float64)])

    c_atom = cum(atom, len(uatom))
    c_cy = cum(cy, n_c * r)
    c_c = cum(zf, n_c)
    c_fc = cum(fc, int(fc.max()) + 1 if n else 1)
    al = alpha[a_fold]
    out = np.full((g, g), np.inf)
    for a in range(g - 1):
        k = c_atom[a + 1:] - c_atom[a]                              # (g-a-1, atoms)
        num = (c_cy[a + 1:] - c_cy[a])[:, a_cy] - k + al
        den = (c_c[a + 1:] - c_c[a])[:, a_c] - (c_fc[a + 1:] - c_fc[a])[:, a_fc] + r * al
        out[a, a + 1:] = -(k * (np.log(num) - np.log(den))).sum(axis=1)
    return out


def segment_losses_weighted(fold: np.ndarray, zc: np.ndarray, zb: np.ndarray, y: np.ndarray,
                            bounds: np.ndarray, alpha: np.ndarray, r: int,
                            w: np.ndarray) -> np.ndarray:
    """:func:`segment_losses` with the other object features as a fixed factor: a held-out
    row of fold f in bin cell c (``zc``: the placement's parents) whose other features take
    configuration b (``zb``) has probability
    ``(N[c,t] - n_f[c,t] + alpha_f) w[f,b,t] / sum_u (N[c,u] - n_f[c,u] + alpha_f) w[f,b,u]``
    — the bin's estimate times the others' likelihood ratio ``w[f, b, t] = P_f(t | b) /
    P_f(t)`` (fitted without fold f), normalised. The bin's denominator cancels, so a
    segment's loss is again a sum over (fold, c, b, t) atoms of differences of cumulated
    counts: the DP stays exact."""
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
        per = np.bincount(seg * width + idx, minlength=(g - 1) * width).reshape(g - 1, width)
        return np.concatenate([np.zeros((1, width)), np.cumsum(per, axis=0, dtype=np.float64)])

    c_atom = cum(atom, len(uatom))
    c_cy = cum(zc * r + y, n_c * r)
    c_fcy = cum((fold * n_c + zc) * r + y, n_f * n_c * r)
    ys = np.arange(r)
    col_cy = a_c[:, None] * r + ys                        # (atoms, r)
    col_fcy = (a_f * n_c + a_c)[:, None] * r + ys
    W = w[a_f, a_b]                                       # (atoms, r)
    al = alpha[a_f][:, None]
    out = np.full((g, g), np.inf)
    for a in range(g - 1):
        live = np.flatnonzero(a_last >= a)
        k = c_atom[a + 1:, live] - c_atom[a, live]
        m = ((c_cy[a + 1:] - c_cy[a])[:, col_cy[live]]
             - (c_fcy[a + 1:] - c_fcy[a])[:, col_fcy[live]] + al[live])   # (g-a-1, live, r)
        mw = m * W[live]
        num = mw[:, np.arange(len(live)), a_y[live]]
        out[a, a + 1:] = (k * (np.log(mw.sum(axis=2)) - np.log(num))).sum(axis=1)
    return out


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
    parts, losses = [], []
    for kk in range(1, kmax + 1):
        cut, b, k = [], g - 1, kk
        while k > 1:
            b = int(back[k, b])
            cut.append(b)
            k -= 1
        parts.append(sorted(cut))
        losses.append(float(best[kk, g - 1]))
    return parts, losses


def held_out_cuts(x, y, zf, *, r: int, n_states: int, q_other: float, max_states: int,
                  groups=None, place: tuple[np.ndarray, float] | None = None,
                  offset: tuple[np.ndarray, float] | None = None
                  ) -> tuple[tuple[float, ...], dict]:
    """The cut points chosen by held-out loss (module docstring) and what was found:
    ``{"bins": k, "folds": n, "candidates": G, "loss": [per k, nats]}``. ``zf``: the rows'
    configuration of the goal's other parents (compact codes), ``q_other`` their number of
    configurations (the prior's cell count), ``groups``: the rows' objects.

    ``place``: (configuration, number of configurations) of the parents the *placement*
    is scored with, when not the whole family (the build passes the actions: see the
    module docstring); the number of bins is then chosen by the whole family's held-out
    loss of each k's placement. ``None``: the partition of least whole-family loss.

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

    def losses_with(z: np.ndarray, q: float) -> np.ndarray:
        alpha = PARAM_ESS_SHARE * train_rows / (n_states * q * r)
        return segment_losses(fold[order], np.asarray(z, dtype=np.int64)[order], y[order],
                              bounds, alpha, r)

    L = losses_with(zf, q_other)
    if place is None:
        parts, losses = best_partitions(L, max_states)
    else:
        weighed = (offset is not None and offset[1] > 1
                   and len(x) >= OFFSET_ROWS_PER_CELL * offset[1] * place[1] * r)
        if not weighed:
            Lp = losses_with(*place)
        else:
            zp = np.asarray(place[0], dtype=np.int64)
            zb = np.asarray(offset[0], dtype=np.int64) * (int(zp.max()) + 1) + zp
            w = other_ratios(fold, zb, y, r, n_folds, zp)
            alpha = PARAM_ESS_SHARE * train_rows / (n_states * place[1] * r)
            Lp = segment_losses_weighted(fold[order], np.asarray(place[0], dtype=np.int64)[order],
                                         zb[order], y[order], bounds, alpha, r, w)
        parts, _ = best_partitions(Lp, max_states)
        losses = [float(sum(L[a, b] for a, b in zip([0, *p], [*p, len(bounds) - 1])))
                  for p in parts]
    lo = min(losses)
    k = next(i for i, v in enumerate(losses) if v <= lo + _TIE * max(1.0, abs(lo)))
    cuts = tuple(float(mids[j - 1]) for j in parts[k])
    return cuts, {"bins": k + 1, "folds": n_folds, "candidates": int(len(mids)),
                  "loss": [round(v, 6) for v in losses], "weighed": bool(weighed)}
