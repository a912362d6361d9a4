"""Structure uncertainty by the non-parametric bootstrap (Friedman, Goldszmidt & Wyner 1999).

"Another data set of the same design could give another DAG": resample the trials with
replacement ``b`` times, learn the structure of each resample with the network's own method,
and fit every distinct structure's parameters on *all* the trials. The result is a list of
``(weight, network)`` pairs — the original structure counted once more than its bootstrap
share — that the credible intervals average over
(:func:`~graspaff.compiler.infer.uncertainty.interval_compact` ``structures``). The point
answers do not change: the table still answers with the network it learned.

Resampling is stratified by object (each object keeps its number of trials; its trials are
drawn with replacement), so the design — which objects, how often — stays the experiment's
and only the outcomes vary, as they would in a repetition of the same experiment.
Seeded from ``seed``; the same trials and seed give the same structures.

Cost: ``b`` structure searches of the method (DP on the grasp schema: ~0.1–0.3 s each), so
the default ``b`` is small (:data:`DEFAULT_BOOTSTRAP`) and ``graspaff build
--interval-bootstrap B`` sets it (0 turns structure averaging off).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.learn.params import Network, fit_network
from graspaff.compiler.learn import structure   # by module: a test that forbids learning replaces it

__all__ = ["BOOTSTRAP_METHODS", "DEFAULT_BOOTSTRAP", "MAX_SATURATED_ROWS",
           "bootstrap_parents", "bootstrap_structures", "saturated_network", "saturated_parents"]

DEFAULT_BOOTSTRAP = 12
# The saturated family — the goal given the engineered parents (the schema's
# [structure.engineered], else every object and action variable) — is the layer under every
# structure in the intervals: its cells' prior is the drawn structure's answer, with a
# strength fitted by leave-one-object-out (graspaff.compiler.infer.extrapolation).
# Above this many goal rows the saturated family is left out (its intervals would cost more
# than the table they describe).
MAX_SATURATED_ROWS = 1 << 14
# Methods whose structure the bootstrap relearns; "en" is fixed by the schema, and dpmcmc's
# and bma's sampler is replaced by exact DP's MAP on each resample (same score, same prior).
BOOTSTRAP_METHODS = {"dp": "dp", "dpmcmc": "dp", "k2": "k2"}


def _resample(data: Dataset, rng: np.random.Generator) -> np.ndarray:
    """Row indices of one object-stratified bootstrap resample (sorted: deterministic)."""
    objs = data.values[:, list(data.schema.object_vars)]
    _, group = np.unique(objs, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    rows = []
    for g in range(int(group.max()) + 1 if group.size else 0):
        idx = np.flatnonzero(group == g)
        rows.append(rng.choice(idx, size=idx.size, replace=True))
    return np.sort(np.concatenate(rows)) if rows else np.zeros(0, dtype=np.int64)


def bootstrap_parents(data: Dataset, method: str, b: int, *, seed: int = 0,
                      layering: bool = True, ess: float = 10.0) -> list[tuple[tuple[int, ...], ...]]:
    """The structures (parent tuples) learned by ``method`` on ``b`` bootstrap resamples."""
    algo = BOOTSTRAP_METHODS[method]
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xB007])
    out = []
    for _ in range(b):
        sub = data.subset(_resample(data, rng))
        res = structure.learn_structure(sub, algo, layering=layering, ess=ess, seed=int(seed))
        out.append(tuple(tuple(sorted(int(p) for p in pa)) for pa in res.parents))
    return out


def bootstrap_structures(data: Dataset, base: Network, parents: Sequence[Sequence[Sequence[int]]], *,
                         ess: float | None = None) -> list[tuple[float, Network]]:
    """``(weight, network)`` pairs: ``base`` (weight 1 + its bootstrap count) and every other
    distinct bootstrap structure (weight its count), all fitted on the whole of ``data``."""
    key0 = tuple(tuple(sorted(int(p) for p in pa)) for pa in base.parents)
    counts: dict[tuple, int] = {key0: 1}
    for ps in parents:
        key = tuple(tuple(sorted(int(p) for p in pa)) for pa in ps)
        counts[key] = counts.get(key, 0) + 1
    ranked = sorted(counts.items(), key=lambda kv: (kv[0] != key0, -kv[1], kv[0]))
    total = sum(counts.values())
    out = []
    for k, (key, c) in enumerate(ranked):
        net = base if key == key0 else fit_network(
            data, key, name=f"{base.name}~{k}", method=base.method, ess=ess,
            counts=base.settings.get("counts", "design"))
        out.append((c / total, net))
    return out


def saturated_parents(schema) -> tuple[int, ...] | None:
    """The goal's parents in the saturated family (the engineered ones, else every object and
    action variable), or ``None`` when that family has more than :data:`MAX_SATURATED_ROWS`
    rows and is left out (the build's planner asks this too)."""
    eng = schema.engineered_parents().get(schema.goal)
    pa = tuple(sorted(schema.index(n) for n in eng)) if eng else \
        tuple(sorted(schema.object_vars + schema.action_vars))
    rows = 1
    for p in pa:
        rows *= schema.cards[p]
    return None if rows > MAX_SATURATED_ROWS else pa


def saturated_network(data: Dataset, base: Network, *, ess: float | None = None) -> Network | None:
    """``base`` with the goal's parents replaced by the engineered ones (every object and
    action variable unless the schema lists them), fitted on ``data``; ``None`` when that
    family has more than :data:`MAX_SATURATED_ROWS` rows or equals ``base``'s."""
    schema = data.schema
    g = schema.goal_index
    pa = saturated_parents(schema)
    if pa is None or tuple(sorted(base.parents[g])) == pa:
        return None
    parents = list(base.parents)
    parents[g] = pa
    return fit_network(data, parents, name=f"{base.name}~saturated", method=base.method,
                       ess=ess, counts=base.settings.get("counts", "design"))
