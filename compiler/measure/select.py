"""How many cut points: chosen by held-out log loss of the goal's family, object by object
(docs/method.md, "Measured features: learned cut points").

The BDeu segment DP (:func:`.cuts.bdeu_partitions`) gives, for every number of bins k, the
best partition by the score. How many bins to keep is a question of prediction — the table
answers P(goal | object, action) for objects it has not seen — so it is asked of held-out
data: each training object in turn is held out (leave-one-object-out: the question is about
new objects, and an object's rows never straddle a fold), the DP runs again on the other
objects' trials, and the partition into k bins is scored by the log loss of the goal's whole
family (every object feature and action, with the parameter prior the build fits with:
posterior mean, ESS 10 % of the rows) on the held-out object's trials. The k of least total
loss is kept, and its partition from all the trials is the answer; ties go to fewer bins.
Without object names (or fewer than :data:`MIN_OBJECTS`) the rows are dealt into
:data:`ROW_FOLDS` folds round-robin in order of value.

Deterministic: no random split, no seed.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.measure.cuts import bdeu_partitions, object_medians

__all__ = ["MAX_OBJECT_FOLDS", "MIN_OBJECTS", "PARAM_ESS_SHARE", "ROW_FOLDS", "cv_cuts", "family_loss", "folds_of_rows"]

#: fewer named objects than this: folds of rows instead of one per object
MIN_OBJECTS = 5
#: folds of rows when the trials name too few objects
ROW_FOLDS = 10
#: more named objects than this: they are dealt into this many folds (an object's rows
#: still never straddle a fold). The search's cost grows with folds × cells, and beyond a
#: few dozen folds a held-out estimate gains nothing a robot lab could see
MAX_OBJECT_FOLDS = 48
#: the parameter prior's ESS as a share of the training rows (the build's ``param_ess``)
PARAM_ESS_SHARE = 0.1


def folds_of_rows(x: np.ndarray, groups=None) -> tuple[np.ndarray, int]:
    """(the fold of every row, the number of folds): one fold per named object (more than
    :data:`MAX_OBJECT_FOLDS` objects: that many folds, the objects dealt round-robin in
    order of their median value), else :data:`ROW_FOLDS` folds dealt round-robin over the
    rows in order of value."""
    x = np.asarray(x, dtype=np.float64)
    if groups is not None:
        names, inv = np.unique(np.asarray(groups), return_inverse=True)
        inv = inv.reshape(-1).astype(np.int64)
        if len(names) >= MIN_OBJECTS and not (names == "").any():
            if len(names) <= MAX_OBJECT_FOLDS:
                return inv, len(names)
            # objects dealt round-robin in order of their median value (as the rows are
            # without names): every fold spans the range, and no seed is needed
            med = object_medians(x, inv, len(names))
            rank = np.empty(len(names), dtype=np.int64)
            rank[np.lexsort((np.arange(len(names)), med))] = np.arange(len(names))
            return rank[inv] % MAX_OBJECT_FOLDS, MAX_OBJECT_FOLDS
    rank = np.empty(len(x), dtype=np.int64)
    rank[np.argsort(x, kind="stable")] = np.arange(len(x))
    return rank % ROW_FOLDS, ROW_FOLDS


def family_loss(cuts, x, y, zf, train: np.ndarray, test: np.ndarray, *, r: int,
                n_states: int, q_other: float) -> float:
    """Total log loss (nats) on the ``test`` rows of P(goal | feature's bin, other parents
    ``zf``) fitted on the ``train`` rows: posterior mean with a BDeu prior of ESS
    :data:`PARAM_ESS_SHARE` × training rows spread over ``n_states · q_other · r`` cells."""
    codes = np.searchsorted(np.asarray(cuts, dtype=np.float64), x, side="right")
    key = codes.astype(np.int64) * (int(zf.max()) + 1 if len(zf) else 1) + zf
    uk, kinv = np.unique(key, return_inverse=True)
    kinv = kinv.reshape(-1)
    alpha = PARAM_ESS_SHARE * int(train.sum()) / (n_states * q_other * r)
    counts = np.bincount(kinv[train] * r + y[train], minlength=len(uk) * r).reshape(len(uk), r)
    tot = counts.sum(axis=1)
    p = (counts[kinv[test], y[test]] + alpha) / (tot[kinv[test]] + alpha * r)
    return float(-np.log(p).sum())


def cv_cuts(x, y, z, zf, *, r: int, q0: int, n_states: int, max_states: int, ess: float,
            q_other: float, groups=None) -> tuple[tuple[float, ...], dict]:
    """The BDeu-best partition into the number of bins of least held-out loss (module
    docstring), and what was chosen: ``{"bins": k, "folds": n, "loss": [per k]}``. ``z``
    the cut search's conditioning parents (:func:`.resolve.conditioning`), ``zf`` the goal's
    whole family but the feature (compact codes), ``q_other`` its number of configurations."""
    x = np.asarray(x, dtype=np.float64)
    y, z, zf = (np.asarray(a, dtype=np.int64) for a in (y, z, zf))
    kw = dict(r=r, q0=q0, n_states=n_states, max_states=max_states, ess=ess)
    full, _ = bdeu_partitions(x, y, z, groups=groups, **kw)
    fold, n_folds = folds_of_rows(x, groups)
    grp = None if groups is None else np.asarray(groups)
    loss = np.zeros(len(full))
    for f in range(n_folds):
        test = fold == f
        train = ~test
        if not test.any() or train.sum() < 2:
            continue
        parts, _ = bdeu_partitions(x[train], y[train], z[train],
                                   groups=None if grp is None else grp[train], **kw)
        for k in range(len(full)):
            c = parts[min(k, len(parts) - 1)]
            loss[k] += family_loss(c, x, y, zf, train, test, r=r, n_states=n_states,
                                   q_other=q_other)
    # the first least loss: ties (to rounding) go to fewer bins
    best = int(np.flatnonzero(loss <= loss.min() + 1e-9 * max(1.0, abs(loss.min())))[0])
    return full[best], {"bins": best + 1, "folds": n_folds,
                        "loss": [round(float(v), 6) for v in loss]}
