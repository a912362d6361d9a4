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
the whole family; docs/method.md says why. Candidates: midpoints between
adjacent objects' median measurements (:func:`.cuts.object_candidates`), else between
values (:func:`.cuts.candidates`). The number of bins is the k of least loss (ties, to
rounding, go to fewer bins). Deterministic: no random split, no seed, ties to the lower
boundary.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.measure.cuts import candidates, object_candidates
from graspaff.compiler.measure.select import PARAM_ESS_SHARE, folds_of_rows

__all__ = ["best_partitions", "held_out_cuts", "segment_losses"]

# relative slack under which two losses are equal (ties go to fewer bins / lower cuts)
_TIE = 1e-9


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
                  groups=None, place: tuple[np.ndarray, float] | None = None
                  ) -> tuple[tuple[float, ...], dict]:
    """The cut points chosen by held-out loss (module docstring) and what was found:
    ``{"bins": k, "folds": n, "candidates": G, "loss": [per k, nats]}``. ``zf``: the rows'
    configuration of the goal's other parents (compact codes), ``q_other`` their number of
    configurations (the prior's cell count), ``groups``: the rows' objects.

    ``place``: (configuration, number of configurations) of the parents the *placement*
    is scored with, when not the whole family (the build passes the actions: see the
    module docstring); the number of bins is then chosen by the whole family's held-out
    loss of each k's placement. ``None``: the partition of least whole-family loss."""
    x = np.asarray(x, dtype=np.float64)
    y, zf = np.asarray(y, dtype=np.int64), np.asarray(zf, dtype=np.int64)
    found = object_candidates(x, groups) if groups is not None else None
    mids, pos = found if found is not None else candidates(x)
    fold, n_folds = folds_of_rows(x, groups)
    if len(mids) == 0:
        return (), {"bins": 1, "folds": n_folds, "candidates": 0, "loss": []}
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
        parts, _ = best_partitions(losses_with(*place), max_states)
        losses = [float(sum(L[a, b] for a, b in zip([0, *p], [*p, len(bounds) - 1])))
                  for p in parts]
    lo = min(losses)
    k = next(i for i, v in enumerate(losses) if v <= lo + _TIE * max(1.0, abs(lo)))
    cuts = tuple(float(mids[j - 1]) for j in parts[k])
    return cuts, {"bins": k + 1, "folds": n_folds, "candidates": int(len(mids)),
                  "loss": [round(v, 6) for v in losses]}
