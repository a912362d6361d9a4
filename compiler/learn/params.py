"""Parameters: BDeu posterior-mean CPTs for a given structure, and weighted ensembles (BMA).

A :class:`Network` is a structure (parent tuples, one per variable, schema order) plus one
CPT per variable as a plain numpy array: ``cpts[i]`` has shape
``(*[cards[p] for p in parents[i]], cards[i])`` — parents in the order of ``parents[i]``,
the child last — and its last axis sums to 1. Every state of the schema is present in every
CPT, observed or not, because the shape comes from the schema, never from the data.

The estimate is the BDeu posterior mean (thesis 4.4, docs/method.md):
``θ_ijk = (N_ijk + α_ijk) / (N_ij + α_ij)`` with ``α_ijk = ESS / (q_i·r_i)`` and
``α_ij = ESS / q_i``; ESS defaults to 10 % of the rows. A variable whose data cannot reach
its top states (:attr:`~graspaff.compiler.dataset.Dataset.reach`: a measured feature binned
into fewer bins than it has states) has structural zeros there: ``α_ijk = 0`` for those
states and ``ESS / (q_i · reach_i)`` for the others, so its own CPT gives an unreachable
state probability 0 — an unknown value is then averaged over the reachable states only.

Which rows count for node i (``counts=`` of :func:`fit_network`):

* ``"design"`` (default): the rows where i was *not* intervened, as in the structure score
  (perfect interventions, Cooper & Yoo) — except for a variable the experimenter set in
  *every* row. Such a variable (all object features and actions of the grasp schema) has no
  observational rows at all, so its CPT would be the flat prior; we count all rows instead,
  i.e. the CPT models the experimental design: how often each value of a feature and each
  action was chosen. It captures which features come together in the tried objects only
  through edges between object features; with layering (the default) there are none —
  every feature is an independent root — so the CPTs say nothing about which feature values
  occur together (the ``catalog`` meaning of unknown in :mod:`graspaff.compiler.infer.unknowns`
  uses the trials' objects for that). These CPTs are what "the network's own distribution"
  of an unknown object feature means under the ``independent`` meaning, what P(a) means in
  PEA's ``design`` prior (eq. 5), and what the link strengths of 4.4 average over. A
  design CPT depends only on parents that are themselves always set: the trials cannot
  say how an outcome would change what the experimenter chose, so an edge
  from an observed variable into a chosen one (which the interventional score leaves
  unconstrained, and DP+MCMC therefore samples freely) is given no influence — the CPT is
  estimated on the always-set parents and repeated along the other parents' axes. For the
  effect the result is identical to pure Cooper & Yoo either way.
* ``"interventional"``: strictly the non-intervened rows (flat prior for always-set roots).
* ``"all"``: every row, interventions ignored (the observational reading of 4.3.4).

pgmpy is not used here; :mod:`graspaff.compiler.pgmpy_adapter` checks these numbers
against pgmpy's ``DiscreteBayesianEstimator`` in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.schema import Schema

__all__ = ["COUNT_POLICIES", "Ensemble", "Network", "always_set", "effective_parents",
           "family_counts", "fit_ensemble", "fit_network", "refit", "rows_for_node"]

COUNT_POLICIES = ("design", "interventional", "all")


@dataclass(frozen=True, eq=False)
class Network:
    """A discrete Bayesian network over a schema's variables.

    Attributes:
        name: display name (e.g. ``"DP"``).
        method: how the structure was obtained (``dp``, ``dpmcmc``, ``k2``, ``en``, ...).
        schema: the schema the codes refer to.
        parents: one tuple of parent indices per variable, schema order.
        cpts: ``cpts[i]`` of shape ``(*[cards[p] for p in parents[i]], cards[i])``.
        settings: what was used (ESS, count policy, rows, ...), JSON-safe.
        posteriors: the Dirichlet posterior of every CPT row, ``N_ijk + α_ijk``, same shapes
            as ``cpts`` (``cpts`` is its mean); ``None`` for a hand-made network. The
            credible intervals (:mod:`graspaff.compiler.infer.uncertainty`) sample from it.
        prior_alphas: the BDeu ``α_ijk`` of each node (of its reachable states).
        reach: per variable, how many of its first states can occur (the data's
            :attr:`~graspaff.compiler.dataset.Dataset.reach`); the rest are structural
            zeros of its CPT and posterior. ``None``: every state.
    """

    name: str
    method: str
    schema: Schema
    parents: tuple[tuple[int, ...], ...]
    cpts: tuple[np.ndarray, ...]
    settings: dict = field(default_factory=dict)
    posteriors: tuple[np.ndarray, ...] | None = None
    # the BDeu pseudo-count α_ijk of every node (constant within a node), so that the
    # intervals can tell the prior part of a posterior from the counts
    prior_alphas: tuple[float, ...] | None = None
    # per variable, how many of its states (the first ones) can occur; the others are
    # structural zeros of its CPT (posterior 0 too); None: every state
    reach: tuple[int, ...] | None = None

    def __post_init__(self):
        cards = self.schema.cards
        if len(self.parents) != len(cards) or len(self.cpts) != len(cards):
            raise ValueError("one parent tuple and one CPT per schema variable")
        for i, (pa, cpt) in enumerate(zip(self.parents, self.cpts)):
            want = tuple(cards[p] for p in pa) + (cards[i],)
            if cpt.shape != want:
                raise ValueError(f"CPT of {self.schema.names[i]} has shape {cpt.shape}, want {want}")
        _check_acyclic(self.parents, self.schema.names)

    @property
    def edges(self) -> list[tuple[int, int]]:
        """Directed edges ``(parent, child)`` in schema order of the child."""
        return [(p, i) for i, pa in enumerate(self.parents) for p in pa]

    @property
    def n_edges(self) -> int:
        return sum(len(pa) for pa in self.parents)

    def goal_parents(self) -> tuple[int, ...]:
        """Parents of the schema's goal effect."""
        return self.parents[self.schema.goal_index]


@dataclass(frozen=True, eq=False)
class Ensemble:
    """Bayesian model averaging over structures: ``members`` are ``(weight, Network)``
    pairs whose weights sum to 1 (normalised sample counts of the DP+MCMC distinct DAGs)."""

    name: str
    method: str
    schema: Schema
    members: tuple[tuple[float, Network], ...]
    settings: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.members:
            raise ValueError("an ensemble needs at least one member")
        total = sum(w for w, _ in self.members)
        if abs(total - 1.0) > 1e-9 or any(w <= 0 for w, _ in self.members):
            raise ValueError(f"member weights must be positive and sum to 1 (sum {total})")

    @property
    def map_member(self) -> Network:
        """The member with the largest weight (first one on ties)."""
        return max(self.members, key=lambda m: m[0])[1]


def _check_acyclic(parents: Sequence[Sequence[int]], names: Sequence[str]) -> None:
    state = [0] * len(parents)  # 0 new, 1 on stack, 2 done

    def visit(v: int) -> None:
        state[v] = 1
        for p in parents[v]:
            if state[p] == 1:
                raise ValueError(f"the structure has a cycle through {names[p]} and {names[v]}")
            if state[p] == 0:
                visit(p)
        state[v] = 2

    for v in range(len(parents)):
        if state[v] == 0:
            visit(v)


def rows_for_node(data: Dataset, i: int, counts: str = "design") -> np.ndarray:
    """Boolean mask of the rows whose values enter node ``i``'s CPT under ``counts``."""
    if counts not in COUNT_POLICIES:
        raise ValueError(f"counts must be one of {', '.join(COUNT_POLICIES)}, got {counts!r}")
    if counts == "all":
        return np.ones(data.n_rows, dtype=bool)
    free = ~data.intervened[:, i]
    if counts == "design" and not free.any():
        return np.ones(data.n_rows, dtype=bool)
    return free


def always_set(data: Dataset) -> np.ndarray:
    """Per variable: True when it was intervened in every row (and there is a row)."""
    return data.intervened.all(axis=0) & (data.n_rows > 0)


def effective_parents(data: Dataset, i: int, parents: Sequence[int], counts: str = "design") -> tuple[int, ...]:
    """The parents whose values enter node ``i``'s CPT: all of them, except that under the
    ``design`` policy an always-set node keeps only its always-set parents."""
    parents = tuple(parents)
    if counts != "design":
        return parents
    fixed = always_set(data)
    if not fixed[i]:
        return parents
    return tuple(p for p in parents if fixed[p])


def _broadcast_parents(cpt: np.ndarray, eff: Sequence[int], parents: Sequence[int],
                       cards: Sequence[int], r: int) -> np.ndarray:
    """A CPT over ``eff`` parents laid out over all ``parents`` (constant along the others)."""
    if tuple(eff) == tuple(parents):
        return cpt
    shape = [cards[p] if p in eff else 1 for p in parents] + [r]
    full = [cards[p] for p in parents] + [r]
    return np.ascontiguousarray(np.broadcast_to(cpt.reshape(shape), full))


def family_counts(data: Dataset, i: int, parents: Sequence[int], rows: np.ndarray | None = None) -> np.ndarray:
    """``N_ijk`` as an array of shape ``(*[cards[p] for p in parents], cards[i])``."""
    cards = data.cards
    fam = list(parents) + [i]
    shape = tuple(cards[v] for v in fam)
    vals = data.values if rows is None else data.values[rows]
    if vals.shape[0] == 0:
        return np.zeros(shape, dtype=np.int64)
    flat = np.ravel_multi_index(tuple(vals[:, v] for v in fam), shape)
    return np.bincount(flat, minlength=int(np.prod(shape))).reshape(shape).astype(np.int64)


def fit_network(data: Dataset, parents: Sequence[Sequence[int]], *, name: str, method: str,
                ess: float | None = None, counts: str = "design") -> Network:
    """BDeu posterior-mean CPTs for the structure ``parents``.

    Args:
        data: training rows.
        parents: one sequence of parent indices per variable (schema order).
        name, method: carried into the :class:`Network`.
        ess: equivalent sample size; ``None`` means 10 % of ``data.n_rows`` (thesis 4.4).
        counts: which rows count for each node (module docstring).
    """
    schema = data.schema
    if len(parents) != schema.n:
        raise ValueError(f"need {schema.n} parent tuples, got {len(parents)}")
    ess_val = 0.1 * data.n_rows if ess is None else float(ess)
    if not ess_val > 0:
        raise ValueError(f"the equivalent sample size must be positive, got {ess_val}")
    pa = tuple(tuple(int(p) for p in ps) for ps in parents)
    cpts, posts, alphas = [], [], []
    for i in range(schema.n):
        eff = effective_parents(data, i, pa[i], counts)
        n_ijk = family_counts(data, i, eff, rows_for_node(data, i, counts)).astype(np.float64)
        q = int(np.prod([schema.cards[p] for p in eff], dtype=np.int64))
        k = schema.cards[i] if data.reach is None else data.reach[i]
        alpha = ess_val / (q * k)
        alphas.append(float(alpha))
        post = n_ijk + alpha
        post[..., k:] = 0.0      # structural zeros: no row can take these states (no counts)
        cpts.append(_broadcast_parents(post / post.sum(axis=-1, keepdims=True), eff, pa[i],
                                       schema.cards, schema.cards[i]))
        posts.append(_broadcast_parents(post, eff, pa[i], schema.cards, schema.cards[i]))
    settings = {"ess": ess_val, "counts": counts, "n_rows": data.n_rows,
                "data_sha256": data.sha256()}
    if data.reach is not None:
        settings["reach"] = list(data.reach)
    return Network(name=name, method=method, schema=schema, parents=pa, cpts=tuple(cpts),
                   settings=settings, posteriors=tuple(posts), prior_alphas=tuple(alphas),
                   reach=data.reach)


def fit_ensemble(data: Dataset, samples: Sequence[tuple[Sequence[Sequence[int]], int]], *,
                 name: str = "BMA", method: str = "bma", ess: float | None = None,
                 counts: str = "design", mass: float = 0.99, max_members: int = 50) -> Ensemble:
    """BMA over sampled structures: ``samples`` are ``(parents, count)`` pairs (DP+MCMC).

    Weights are the normalised sample counts, an estimate of P(G | D). To keep prediction
    cheap we keep the most frequent DAGs until they cover ``mass`` of the samples (at most
    ``max_members``), then renormalise; the dropped tail is reported in ``settings``.
    Ties in count are broken by the parents tuple, so the choice is deterministic.
    """
    if not samples:
        raise ValueError("no structure samples to average over")
    merged: dict[tuple, int] = {}
    for ps, c in samples:
        key = tuple(tuple(sorted(int(p) for p in pa)) for pa in ps)
        merged[key] = merged.get(key, 0) + int(c)
    ranked = sorted(merged.items(), key=lambda kv: (-kv[1], kv[0]))
    total = sum(c for _, c in ranked)
    kept, cum = [], 0
    for key, c in ranked:
        if len(kept) >= max_members or (kept and cum >= mass * total):
            break
        kept.append((key, c))
        cum += c
    members = tuple((c / cum, fit_network(data, key, name=f"{name}[{k}]", method=method,
                                          ess=ess, counts=counts))
                    for k, (key, c) in enumerate(kept))
    settings = {"distinct_dags": len(ranked), "members": len(kept), "samples": total,
                "covered_mass": cum / total, "mass_target": mass, "max_members": max_members,
                "ess": members[0][1].settings["ess"], "counts": counts}
    return Ensemble(name=name, method=method, schema=data.schema, members=members, settings=settings)


def refit(model: Network | Ensemble, data: Dataset, *, ess: float | None = None) -> Network | Ensemble:
    """The same structure(s) with parameters re-estimated on ``data`` (cross-validation)."""
    if isinstance(model, Network):
        return fit_network(data, model.parents, name=model.name, method=model.method, ess=ess,
                           counts=model.settings.get("counts", "design"))
    members = tuple((w, refit(m, data, ess=ess)) for w, m in model.members)
    return Ensemble(name=model.name, method=model.method, schema=model.schema,
                    members=members, settings=dict(model.settings))
