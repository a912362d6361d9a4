"""Which meaning of "unknown" predicts better: leave one object out, one feature masked.

Procedure (the thesis's leave-one-object-out, :func:`graspaff.compiler.evaluate.loo.loo`): the
structures are learned once on all trials; in each fold the parameters are re-fit on the
trials of every other object (or, with ``relearn=``, the models are learned afresh from the
fold). Then, for each object feature ``f`` in turn, every held-out trial is predicted from
its action and its object features with ``f`` set to unknown — under each meaning of unknown
(:mod:`graspaff.compiler.infer.unknowns`), the catalog being the *training* trials' objects — and
scored by the log loss of its observed outcome, ``−ln P(outcome | a, o with f unknown)`` in
nats. The held-out object is new to the fold, as an object with a feature nobody measured
would be.

The mean is over every (held-out trial, masked feature) pair, so each object counts with its
number of trials, as the catalog weights do. ``known`` is the same loss with no feature
masked (where the two meanings agree), the floor that masking raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.inference import stability_compact
from graspaff.compiler.learn.params import Ensemble, Network, refit
from graspaff.compiler.infer.unknowns import UNKNOWN_MEANINGS, TrialCatalog, catalog_point

__all__ = ["MaskedLOO", "masked_loo"]

Model = Network | Ensemble
Progress = Callable[[str, int, int], None]


@dataclass
class MaskedLOO:
    """Log losses (nats) per network: ``losses[name][meaning]`` is one value per (held-out
    trial, masked feature), in fold, feature, trial order; ``known[name]`` one per held-out
    trial with nothing masked; ``matched[name]`` per (trial, feature): whether some training
    object shared the known features (elsewhere ``catalog`` falls back to ``independent``)."""

    names: tuple[str, ...]
    losses: dict[str, dict[str, np.ndarray]]
    known: dict[str, np.ndarray]
    matched: np.ndarray
    by_feature: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    def mean(self, name: str, meaning: str) -> float:
        """Mean log loss of one network under one meaning."""
        return float(np.mean(self.losses[name][meaning]))

    def better(self, name: str | None = None) -> str:
        """The meaning with the lower mean log loss (over every network when ``name`` is
        None; ``independent`` on a tie)."""
        names = self.names if name is None else (name,)
        means = {m: float(np.mean([self.mean(n, m) for n in names])) for m in UNKNOWN_MEANINGS}
        return min(UNKNOWN_MEANINGS, key=lambda m: (means[m], UNKNOWN_MEANINGS.index(m)))

    def rows(self) -> list[list]:
        """One row per network: name, known, each meaning's mean, catalog − independent."""
        out = []
        for n in self.names:
            means = [self.mean(n, m) for m in UNKNOWN_MEANINGS]
            out.append([n, float(np.mean(self.known[n])), *means,
                        self.mean(n, "catalog") - self.mean(n, "independent")])
        return out


def _log_loss(p: np.ndarray, outcome: int) -> float:
    return float(-np.log(max(float(p[outcome]), 1e-300)))


def masked_loo(data: Dataset, models: Mapping[str, Model], *, ess: float | None = None,
               relearn: Callable[[Dataset], Mapping[str, Model]] | None = None,
               progress: Progress | None = None) -> MaskedLOO:
    """Leave one object out with one object feature masked at a time (module docstring).

    ``ess`` None = 10 % of each fold's training rows (as :func:`~graspaff.compiler.evaluate.loo.loo`).
    Needs trials of at least two named objects.
    """
    s = data.schema
    objs = np.asarray(data.objects, dtype=object)
    groups = [(o, np.flatnonzero(objs == o)) for o in sorted(set(data.objects)) if o]
    if len(groups) < 2:
        raise ValueError("leave-one-object-out needs trials of at least two named objects")
    names = tuple(models)
    o_vars, a_vars = list(s.object_vars), list(s.action_vars)
    o_cards = [s.cards[v] for v in o_vars]
    g = s.goal_index
    losses = {n: {m: [] for m in UNKNOWN_MEANINGS} for n in names}
    feat = {n: {m: {s.names[v]: [] for v in o_vars} for m in UNKNOWN_MEANINGS} for n in names}
    known = {n: [] for n in names}
    matched: list[bool] = []
    for k, (obj, rows) in enumerate(groups):
        if progress:
            progress("masked leave-one-object-out", k, len(groups))
        train = data.subset(np.setdiff1d(np.arange(data.n_rows), rows))
        fold = dict(relearn(train)) if relearn else {n: refit(models[n], train, ess=ess)
                                                     for n in names}
        catalog = TrialCatalog.from_data(train)
        indep = {n: stability_compact(fold[n]) for n in names}
        vals = data.values[rows]
        for j, f in enumerate(o_vars):
            for row in vals:
                point = [int(row[v]) for v in o_vars] + [int(row[v]) for v in a_vars]
                point[j] = o_cards[j]          # feature f unknown
                matched.append(bool(catalog.matching(point[:len(o_vars)], o_cards).any()))
                for n in names:
                    for m, p in (("independent", indep[n].at(point)),
                                 ("catalog", catalog_point(indep[n], catalog, s, point))):
                        loss = _log_loss(p, int(row[g]))
                        losses[n][m].append(loss)
                        feat[n][m][s.names[f]].append(loss)
        for row in vals:
            point = [int(row[v]) for v in o_vars] + [int(row[v]) for v in a_vars]
            for n in names:
                known[n].append(_log_loss(indep[n].at(point), int(row[g])))
    if progress:
        progress("masked leave-one-object-out", len(groups), len(groups))
    by_feature = {n: {m: {f: float(np.mean(x)) for f, x in feat[n][m].items()}
                      for m in UNKNOWN_MEANINGS} for n in names}
    settings = {"procedure": "leave one object out, one object feature masked at a time",
                "structure": "re-learned per fold" if relearn else "learned once on all data; "
                             "parameters re-fit per fold",
                "ess": "10% of training rows" if ess is None else ess,
                "objects": len(groups), "loss": "log loss of the outcome, nats"}
    return MaskedLOO(names, {n: {m: np.asarray(v) for m, v in d.items()} for n, d in losses.items()},
                     {n: np.asarray(v) for n, v in known.items()}, np.asarray(matched),
                     by_feature, settings)
