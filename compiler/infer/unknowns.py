"""What an *unknown* object feature means, and PEA's action prior: the build's two choices.

A query may leave object features unknown. Two meanings are built (``graspaff build
--unknown``); the table records which one it holds:

* ``independent`` — the feature is summed out under the network's own distribution given
  the known values (:mod:`graspaff.compiler.infer.inference`). With layering every object feature
  is an independent root whose CPT counts how often each value was chosen, so the known
  features say nothing about the unknown ones: ``query 2,?,1,1,3`` averages over heights as
  the trials weigh heights, whatever the other four features say.
* ``catalog`` — the object is one of the trials' objects that share the known features:

      P(goal | a, o_K) = Σ_{c : c_K = o_K} w_c · P(goal | a, c),   w_c ∝ n_c,

  over the distinct object feature vectors ``c`` of the training trials, each weighted by its
  number of trials ``n_c`` (the same weighting as the network's design CPTs, so the two
  meanings agree wherever the catalog is a product of its feature marginals; weighting by
  objects instead would let a rarely tried object count as much as a well-tried one).
  Where no training object has the known features, the answer falls back to
  ``independent``. The known features then matter even where the network ignores them (they
  select the objects), so the answer is stored over every object axis plus the goal's
  action axes; it is built over exactly those axes (never the whole space), and where that
  is over the compiler's limit (:data:`~graspaff.compiler.infer.inference.MAX_FACTOR_CELLS`, or
  the table format's block limits) the network falls back to ``independent`` and the table
  records why (:func:`answers`' ``record``).

PDA and PEA follow the same meaning: PDA and uniform-prior PEA are computed from the
catalog ``P(goal | a, o_K)``; design-prior PEA from ``Σ_c w_c P(a, goal state | c)``.

PEA's action prior (``graspaff build --pea-prior``, or the schema's ``[goal] pea_prior``):
``design`` — ``P(a | o, goal state) ∝ P(goal state | a, o) · P(a | o)`` with the network's
P(a | o), i.e. the experimental design's action frequencies; ``uniform`` — every action
equally likely, so PEA ranks the actions by ``P(goal state | a, o)`` alone, a statement about
the object rather than about which actions the experimenter happened to try most.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.elimination import marginal_joint, plan_elimination
from graspaff.compiler.infer.inference import (MAX_FACTOR_CELLS, Compact, ModelTooLargeError,
                                         pda_compact, pea_compact, query_axes,
                                         stability_compact)
from graspaff.compiler.learn.params import Ensemble, Network
from graspaff.compiler.infer.relevance import pea_object_vars
from graspaff.runtime.table.format import DEFAULT_LIMITS
from graspaff.schema import PEA_PRIORS

__all__ = ["Answers", "DEFAULT_PEA_PRIOR", "DEFAULT_UNKNOWN", "PEA_PRIORS", "TrialCatalog",
           "UNKNOWN_MEANINGS", "answers", "catalog_budget", "catalog_pea",
           "catalog_point", "catalog_stability", "resolve_pea_prior"]

UNKNOWN_MEANINGS = ("independent", "catalog")
# Measured (tests/bench/learn/bench_unknowns.py, compiler/evaluate/unknown_eval.py): leave one object out on
# the bundled 758 trials, each object feature masked in turn (3 790 trial × feature pairs,
# 34.8 % with a training object sharing the known features), mean log loss of the held-out
# outcome in nats, structures learned once, parameters re-fit per fold:
#   network   known  independent  catalog        (structures re-learned per fold:)
#   dp        0.7665   0.8307     0.8965         0.9424 / 0.9970
#   dpmcmc    0.7665   0.8307     0.8965         0.9424 / 0.9970
#   k2        0.7980   0.8550     0.8905         0.9286 / 0.9559
#   en        0.9188   0.9564     1.1087         0.9564 / 1.1087
#   bma       0.7665   0.8307     0.8965         0.9425 / 0.9970
# independent is better for every network in both readings: with ~20 objects the catalog
# matches one or two objects, and their outcomes are a confident guess about a new object
# (masking texture: 1.22 against 0.93 for dp), while the independent marginal hedges. The
# catalog meaning also stores every object axis: dp 4.3 KB → 61 KB, the file 46 → 197 KB.
DEFAULT_UNKNOWN = "independent"
# PEA as a statement about the object (docs/method.md, "PEA"): the design's action
# frequencies are a property of the experiment, not of the object.
DEFAULT_PEA_PRIOR = "uniform"

Model = Network | Ensemble


@dataclass(frozen=True, eq=False)
class TrialCatalog:
    """The distinct object feature vectors of a set of trials and how many trials each has.

    Attributes:
        features: ``(k, n_object_vars)`` int64, 0-based codes in schema order, rows sorted
            (lexicographically, so everything built from it is deterministic).
        counts: ``(k,)`` int64, trials per row of ``features`` (all positive).
    """

    features: np.ndarray
    counts: np.ndarray

    @classmethod
    def from_data(cls, data: Dataset) -> "TrialCatalog":
        """The objects of ``data``'s trials (their object feature columns)."""
        cols = data.values[:, list(data.schema.object_vars)]
        if cols.shape[0] == 0:
            return cls(np.zeros((0, cols.shape[1]), dtype=np.int64), np.zeros(0, dtype=np.int64))
        feats, counts = np.unique(cols, axis=0, return_counts=True)
        return cls(feats.astype(np.int64), counts.astype(np.int64))

    def __len__(self) -> int:
        return int(self.counts.shape[0])

    def matching(self, point: Sequence[int], cards: Sequence[int]) -> np.ndarray:
        """Boolean mask of the objects that agree with an extended object ``point`` on its
        known features (code ``cards[k]`` = unknown)."""
        keep = np.ones(len(self), dtype=bool)
        for k, (code, card) in enumerate(zip(point, cards)):
            if int(code) < int(card):
                keep &= self.features[:, k] == int(code)
        return keep


def resolve_pea_prior(schema, requested: str | None = None) -> str:
    """The PEA prior a build uses: ``requested`` (``--pea-prior``), else the schema's
    ``[goal] pea_prior``, else :data:`DEFAULT_PEA_PRIOR`."""
    prior = requested or getattr(schema, "pea_prior", None) or DEFAULT_PEA_PRIOR
    if prior not in PEA_PRIORS:
        raise ValueError(f"PEA prior must be one of {', '.join(PEA_PRIORS)}, got {prior!r}")
    return prior


def _extend(arr: np.ndarray, n: int) -> np.ndarray:
    """Append the "unknown" slice (the sum over the known values) along the first ``n`` axes:
    summing counts over a feature's values is what "any value of that feature" matches."""
    for k in range(n):
        arr = np.concatenate([arr, arr.sum(axis=k, keepdims=True)], axis=k)
    return arr


def catalog_budget(schema, action_axes: Sequence[int], row: int) -> str | None:
    """Why a catalog answer over every object axis plus ``action_axes`` (positions in
    :func:`~graspaff.compiler.infer.inference.query_axes`) with rows of ``row`` values cannot be
    built or stored, or ``None`` if it can."""
    q = query_axes(schema)
    points = 1
    for v in schema.object_vars:
        points *= schema.cards[v] + 1
    for a in action_axes:
        points *= schema.cards[q[a]] + 1
    cells = points * row
    lim = DEFAULT_LIMITS
    if cells > MAX_FACTOR_CELLS:
        return (f"{cells:,} cells over every object axis (the limit is {MAX_FACTOR_CELLS:,})")
    if points > lim.max_block_rows:
        return f"{points:,} rows in one block (the table format allows {lim.max_block_rows:,})"
    if cells * 2 > lim.max_bin_len:
        return (f"{cells * 2:,} bytes in one block (the table format allows "
                f"{lim.max_bin_len:,})")
    return None


def _mix(schema, catalog: TrialCatalog, per_object: np.ndarray, fallback: np.ndarray):
    """``Σ_{c matching} n_c · per_object[c] / Σ n_c`` at every extended object point, and
    ``fallback`` where nothing matches. ``per_object``: ``(k, *rest)``; ``fallback``
    broadcastable to ``(*ext object cards, *rest)``."""
    cards = [schema.cards[v] for v in schema.object_vars]
    m = len(cards)
    rest = per_object.shape[1:]
    total = np.zeros(tuple(cards) + rest)
    n = np.zeros(tuple(cards))
    idx = tuple(catalog.features[:, k] for k in range(m))
    # sorted, distinct rows: one add per cell, in a fixed order
    np.add.at(total, idx, catalog.counts.reshape((-1,) + (1,) * len(rest)) * per_object)
    np.add.at(n, idx, catalog.counts.astype(np.float64))
    total, n = _extend(total, m), _extend(n, m)
    n = n.reshape(n.shape + (1,) * len(rest))
    with np.errstate(invalid="ignore", divide="ignore"):
        mixed = total / np.where(n > 0, n, 1.0)
    shape = tuple(c + 1 for c in cards) + rest
    return np.where(n > 0, mixed, np.broadcast_to(fallback, shape))


def catalog_stability(model: Model, catalog: TrialCatalog,
                      indep: Compact | None = None) -> Compact:
    """``P(goal | a, o_K)`` under the ``catalog`` meaning (module docstring), over every
    object axis and the action axes of the independent answer ``indep``.

    Raises :class:`~graspaff.compiler.infer.inference.ModelTooLargeError` (before allocating) when
    :func:`catalog_budget` refuses.
    """
    schema = model.schema
    indep = indep or stability_compact(model)
    m = len(schema.object_vars)
    act = tuple(a for a in indep.axes if a >= m)
    r = schema.cards[schema.goal_index]
    for what, why in (("answer", catalog_budget(schema, act, r)),
                      ("PDA and PEA", catalog_budget(schema, (), schema.n_actions()))):
        if why:  # PDA and PEA come from this answer, so they must fit too
            raise ModelTooLargeError(f"network {model.name!r}: the catalog {what} needs {why}")
    if not len(catalog):
        raise ValueError("the catalog meaning needs trials (no object to marginalise over)")
    axes = tuple(range(m)) + act
    obj_k = [k for k, a in enumerate(indep.axes) if a < m]
    # P(goal | a, c) for every catalog object c: the independent answer at c (all known)
    per_object = indep.values[tuple(catalog.features[:, indep.axes[k]] for k in obj_k)] \
        if obj_k else np.broadcast_to(indep.values, (len(catalog),) + indep.values.shape)
    values = _mix(schema, catalog, np.asarray(per_object, dtype=np.float64),
                  indep.on_axes(axes))
    return Compact(axes, np.ascontiguousarray(values), len(query_axes(schema)))


def _pea_joint(net: Network) -> tuple[tuple[int, ...], np.ndarray]:
    """``(vars, F)``: the object variables PEA depends on and ``P(a, goal state | vars)``
    of shape ``(*cards of vars, n_actions)``."""
    schema = net.schema
    vars_ = pea_object_vars(schema, net.parents)
    keep = (*vars_, *schema.action_vars, schema.goal_index)
    plan = plan_elimination(net.parents, schema.cards, keep)
    if plan.max_cells > MAX_FACTOR_CELLS:
        raise ModelTooLargeError(f"network {net.name!r}: P(goal, action, object) needs "
                                 f"{plan.max_cells:,} cells (the limit is {MAX_FACTOR_CELLS:,})")
    j = marginal_joint(net.parents, net.cpts, schema.cards, keep, plan)
    p_o = j.reshape(j.shape[:len(vars_)] + (-1,)).sum(axis=-1)
    f = j[..., schema.goal_state].reshape(j.shape[:len(vars_)] + (-1,))
    return vars_, f / p_o.reshape(p_o.shape + (1,))


def catalog_pea(model: Model, catalog: TrialCatalog, prior: str,
                stab: Compact | None = None) -> Compact:
    """PEA under the ``catalog`` meaning, over every object axis: ``uniform`` normalises the
    catalog ``P(goal state | a, o_K)`` (``stab``, from :func:`catalog_stability`);
    ``design`` is ``P(a | o_K, goal state) ∝ Σ_c w_c P(a, goal state | c)`` (an ensemble
    averages its members' answers, as :func:`~graspaff.compiler.infer.inference.pea_compact`)."""
    schema = model.schema
    m = len(schema.object_vars)
    if prior == "uniform":
        stab = stab or catalog_stability(model, catalog)
        return pea_compact(model, "uniform", stab=stab)
    if prior != "design":
        raise ValueError(f"PEA prior must be one of {', '.join(PEA_PRIORS)}, got {prior!r}")
    why = catalog_budget(schema, (), schema.n_actions())
    if why:
        raise ModelTooLargeError(f"network {model.name!r}: the catalog PEA needs {why}")
    axes = tuple(range(m))
    if isinstance(model, Ensemble):
        total = sum(w * catalog_pea(mem, catalog, prior).values for w, mem in model.members)
        return Compact(axes, np.ascontiguousarray(total), m)
    vars_, f = _pea_joint(model)
    per_object = f[tuple(catalog.features[:, schema.object_vars.index(v)] for v in vars_)] \
        if vars_ else np.broadcast_to(f, (len(catalog),) + f.shape)
    # Σ_c n_c P(a, goal state | c), normalised over a: P(a | o_K, goal state); rows that fall
    # back are normalised already.
    mixed = _mix(schema, catalog, per_object, pea_compact(model, "design").on_axes(axes))
    values = mixed / mixed.sum(axis=-1, keepdims=True)
    return Compact(axes, np.ascontiguousarray(values), m)


def catalog_point(indep: Compact, catalog: TrialCatalog, schema, point: Sequence[int]) -> np.ndarray:
    """The catalog answer at one extended point (object codes, then action codes) from the
    independent stability ``indep`` — the definition, one point at a time (evaluation)."""
    m = len(schema.object_vars)
    cards = [schema.cards[v] for v in schema.object_vars]
    point = [int(x) for x in point]
    hit = catalog.matching(point[:m], cards)
    if not hit.any():
        return indep.at(point)
    rows = np.array([indep.at(list(c) + point[m:]) for c in catalog.features[hit]])
    w = catalog.counts[hit].astype(np.float64)
    return (w[:, None] * rows).sum(axis=0) / w.sum()


@dataclass(frozen=True, eq=False)
class Answers:
    """One network's stability, PDA and PEA compacts under a meaning of unknown and a PEA
    prior, and ``record``: plain data saying what was built (and why, on a fallback)."""

    stability: Compact
    pda: Compact
    pea: Compact
    record: dict


def answers(model: Model, data: Dataset, *, unknown: str = DEFAULT_UNKNOWN,
            pea_prior: str = DEFAULT_PEA_PRIOR, weights: Sequence[float] | None = None) -> Answers:
    """Stability, PDA and PEA of ``model`` with ``unknown`` meaning ``independent`` or
    ``catalog`` (over ``data``'s objects) and PEA's action prior ``pea_prior``.

    A catalog answer too large to build or store falls back to ``independent`` for this
    network; ``record["unknown"]`` is then ``"independent"`` and ``record["fallback"]``
    says why (``graspaff build`` prints it and the table keeps it).
    """
    if unknown not in UNKNOWN_MEANINGS:
        raise ValueError(f"unknown must be one of {', '.join(UNKNOWN_MEANINGS)}, got {unknown!r}")
    if pea_prior not in PEA_PRIORS:
        raise ValueError(f"PEA prior must be one of {', '.join(PEA_PRIORS)}, got {pea_prior!r}")
    indep = stability_compact(model)
    record: dict = {"unknown": "independent", "pea_prior": pea_prior}
    if unknown == "catalog":
        catalog = TrialCatalog.from_data(data)
        try:
            stab = catalog_stability(model, catalog, indep)
            pea = catalog_pea(model, catalog, pea_prior, stab)
        except ModelTooLargeError as exc:
            record.update(requested="catalog", fallback=str(exc))
        else:
            record.update(unknown="catalog", catalog_objects=len(catalog),
                          catalog_trials=int(catalog.counts.sum()))
            return Answers(stab, pda_compact(model, weights, stab=stab), pea, record)
    return Answers(indep, pda_compact(model, weights, stab=indep),
                   pea_compact(model, pea_prior, stab=indep), record)
