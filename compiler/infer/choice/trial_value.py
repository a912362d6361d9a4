"""The value of a trial: the expected reduction of the query-weighted held-out log loss,
averaged over the structures the data still allow (thesis 7.3; the choice NEXT stores).

**What is asked.** The robot is asked ``P(goal | object, action)`` at *query points*: the
catalog's objects × every action (else the object points seen in the trials × every
action), each with weight 1. The learner answers with the BDeu posterior predictive of its
structure. For one future label ``y`` of a CPT row with posterior ``Dir(α)``, one more
label ``x`` of that row lowers the expected log loss of ``y`` by exactly

    g(α) = I(x; y | α) = H(α/α₀) − Σ_k (α_k/α₀) · H((α + e_k) / (α₀ + 1))     (bits)

(the Bayes risk of the log loss is the predictive entropy). A trial ``(o, a)`` labels one
row of every effect ``e`` — the row of its parent configuration, which the trial fixes up
to the other effects (their values are distributed as the current network says) — and
that row serves every query point that reaches it. So the value of a trial is

    V(o, a) = Σ_e Σ_S w_e(S) Σ_r P_S(r | o, a) · W_S(r) · g(α_S(r)),
    W_S(r) = Σ_q P_S(r | q)                                   (queries reaching row r)

over the effects ``e`` that are the goal or its ancestors; ``S`` runs over parent sets of
``e``:

* **Structure uncertainty.** ``w_e(S)`` is the posterior of the parent set given the data
  (the BDeu score with the structure prior's ESS, uniform prior over parent sets, the
  candidates being what the schema's layering allows and, for effect parents, the effects
  before ``e`` in the current network): the exact modular posterior of each family given
  the current order (Friedman & Koller 2003). A parent the current DAG lacks but the data
  do not rule out keeps weight, so the trials that would reveal it keep value — the greedy
  gain under one DAG never asks for them (docs/follow.md §3). The ``top`` parent sets of
  largest posterior are kept (renormalised).
* **A balanced fraction.** A share ``balance`` of every family's weight goes to the
  *saturated* parent set (every object and action variable): its rows are the trial
  points themselves, so this term is largest for the least-tried points — a round-robin
  mixed in, deterministically (the stored choice must be a function of the data).
* **The learner's prior.** ``α_S(r) = N_S(r) + ESS / (q_S · r_e)`` with the ESS the
  learner uses (10 % of the trials unless set), the same BDeu pseudo-counts ``fit_network``
  adds.

* **Structure evidence** (:func:`evidence_values`, weight ``evidence`` per query point):
  the expected weight of evidence a label brings for each one-parent extension of the
  current family against it (Box & Hill 1967) — large exactly where a missing parent would
  show.
* **A bias term** (:func:`fluid_values` under :func:`plugin_labels`, weight ``plugin``,
  off by default: measured worse on the benchmark and 3× slower): the drop of the loss
  against a fixed-ESS estimate of the truth when the label enters as its expected counts.
  The benchmark's oracle is the same computation with the true network.

Everything is closed form: one count of the trials per kept family, no sampling. Units:
bits of held-out log loss summed over the query points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from graspaff.compiler.learn.bdeu import score_families

__all__ = ["DEFAULT_BALANCE", "DEFAULT_EVIDENCE", "DEFAULT_TOP", "ChoiceSettings",
           "choice_candidates", "choice_families", "configurations", "evidence_values",
           "family_alternatives", "fluid_values", "goal_marginal", "plugin_labels",
           "predict_goal", "predictive_gain", "relevant_effects", "trial_values"]

DEFAULT_BALANCE = 0.25     # share of each family's weight on the saturated parent set
DEFAULT_TOP = 8            # parent sets kept per effect (largest posterior)
DEFAULT_EVIDENCE = 6e-4    # weight of the structure-evidence term, per unit of query weight
_LN2 = float(np.log(2.0))


@dataclass(frozen=True)
class ChoiceSettings:
    """The knobs of the choice (recorded in a table's ``next`` settings)."""

    balance: float = DEFAULT_BALANCE
    top: int = DEFAULT_TOP
    structure_ess: float = 10.0
    max_parents: int = 3
    temperature: float = 1.0
    evidence: float = DEFAULT_EVIDENCE
    variance: float = 1.0      # weight of the posterior-variance term (trial_values)
    plugin: float = 0.0        # weight of the bias term (fluid_values under plugin_labels); measured worse, off
    plugin_points: bool = False  # mix in each point's own label frequencies ...
    plugin_m: float = 2.0      # ... shrunk to the estimate with this many pseudo-labels
    plugin_ess: float = 1.0    # the fixed ESS of the truth's estimate (the learner's grows)

    def record(self) -> dict:
        return {"variance": self.variance, "plugin": self.plugin, "plugin_points": self.plugin_points, "plugin_m": self.plugin_m, "plugin_ess": self.plugin_ess, "evidence": self.evidence, "balance": self.balance, "top": self.top, "structure_ess": self.structure_ess,
                "max_parents": self.max_parents, "temperature": self.temperature}


def _entropy(p: np.ndarray) -> np.ndarray:
    return -(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)).sum(axis=-1)


def predictive_gain(alpha: np.ndarray) -> np.ndarray:
    """g(α) = I(x; y | α) in bits for two exchangeable labels of a ``Dir(α)`` row (last
    axis): the expected drop of the next-but-one label's log loss that one label brings."""
    a = np.asarray(alpha, dtype=np.float64)
    a0 = a.sum(axis=-1, keepdims=True)
    p = a / a0
    k = a.shape[-1]
    after = (a[..., None, :] + np.eye(k)) / (a0[..., None] + 1.0)   # (..., k: observed, k)
    out = _entropy(p) - (p * _entropy(after)).sum(axis=-1)
    return np.maximum(0.0, out) / _LN2


def _keys(codes: np.ndarray, parents: Sequence[int], cards: Sequence[int]) -> np.ndarray:
    """Mixed-radix row keys of ``codes[..., parents]`` (int64; 0 for no parents)."""
    key = np.zeros(codes.shape[:-1], dtype=np.int64)
    for p in parents:
        key = key * int(cards[p]) + codes[..., p]
    return key


def _row_counts(values: np.ndarray, cards: Sequence[int], e: int, parents: Sequence[int],
                need: np.ndarray) -> np.ndarray:
    """``(len(need), r_e)`` counts of ``e``'s states in the trials at the sorted row keys
    ``need`` of ``parents`` (trials in other rows are not counted)."""
    counts = np.zeros((len(need), int(cards[e])))
    if len(values):
        kd = _keys(values, parents, cards)
        pos = np.minimum(np.searchsorted(need, kd), len(need) - 1)
        hit = need[pos] == kd
        np.add.at(counts, (pos[hit], values[hit, e]), 1.0)
    return counts


def family_alternatives(values: np.ndarray, cards: Sequence[int], child: int,
                        candidates: Sequence[int], *, structure_ess: float, max_parents: int,
                        top: int, temperature: float = 1.0) -> list[tuple[tuple[int, ...], float]]:
    """Posterior of the parent sets of ``child`` among ``candidates`` (≤ ``max_parents``):
    ``[(parents, weight)]``, the ``top`` most probable, weights renormalised, best first.
    BDeu with ``structure_ess`` and a uniform prior over parent sets."""
    cands = sorted(int(c) for c in candidates)
    sets, scores = [], []
    for k in range(0, min(max_parents, len(cands)) + 1):
        combos = list(itertools.combinations(cands, k))
        if not combos:
            continue
        arr = np.asarray(combos, dtype=np.int64).reshape(len(combos), k)
        scores.append(np.asarray(score_families(values, tuple(cards), child, arr, structure_ess)))
        sets += combos
    s = np.concatenate(scores) / temperature
    w = np.exp(s - s.max())
    order = np.argsort(-w, kind="stable")[:max(1, top)]
    kept = w[order] / w[order].sum()
    return [(tuple(sets[i]), float(x)) for i, x in zip(order, kept)]


def trial_values(values: np.ndarray, cards: Sequence[int],
                 families: dict[int, Sequence[tuple[Sequence[int], float]]], ess: float,
                 cand_codes: np.ndarray, cand_prob: np.ndarray,
                 query_codes: np.ndarray, query_prob: np.ndarray,
                 query_weight: np.ndarray | None = None) -> np.ndarray:
    """``V`` of the module docstring at every candidate trial, in bits.

    Args:
        values: ``(N, n)`` codes of the trials so far.
        families: per effect, ``[(parent set, weight)]`` (weights summing to 1).
        ess: the learner's parameter ESS.
        cand_codes, cand_prob: ``(P, J, n)`` codes of each candidate under each of ``J``
            configurations of the effects, and ``(P, J)`` their probability under the
            current network (``J`` = 1 with no effect between the actions and the goal).
        query_codes, query_prob: the same for the query points; ``query_weight`` ``(Q,)``
            (default 1 each).
    """
    out = np.zeros(cand_codes.shape[0])
    qw = np.ones(query_codes.shape[0]) if query_weight is None else np.asarray(query_weight, float)
    for e, alts in families.items():
        r = int(cards[e])
        for parents, weight in alts:
            if weight <= 0:
                continue
            parents = tuple(parents)
            q = float(np.prod([cards[p] for p in parents])) if parents else 1.0
            a_cell = ess / (q * r)
            kc, kq = _keys(cand_codes, parents, cards), _keys(query_codes, parents, cards)
            need = np.unique(np.concatenate([kc.ravel(), kq.ravel()]))
            g = predictive_gain(_row_counts(values, cards, e, parents, need) + a_cell)
            reach = np.zeros(len(need))
            np.add.at(reach, np.searchsorted(need, kq).ravel(),
                      (qw[:, None] * query_prob).ravel())
            row_value = reach * g
            out += weight * (cand_prob * row_value[np.searchsorted(need, kc)]).sum(axis=-1)
    return out


def relevant_effects(effect_vars: Sequence[int], goal: int,
                     parents: Sequence[Sequence[int]]) -> list[int]:
    """The goal and the effects among its ancestors, in a topological order."""
    eff = set(effect_vars)
    keep, stack = {goal}, [goal]
    while stack:
        for p in parents[stack.pop()]:
            if p in eff and p not in keep:
                keep.add(p)
                stack.append(p)
    out, done = [], set()
    while len(out) < len(keep):          # Kahn over the kept effects (the DAG is acyclic)
        for e in sorted(keep - done):
            if all(p not in keep or p in done for p in parents[e]):
                out.append(e)
                done.add(e)
    return out


def configurations(cards: Sequence[int], order: Sequence[int], parents, cpt_of,
                   points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Codes ``(P, J, n)`` and probabilities ``(P, J)`` of the ``J`` joint values of the
    effects ``order`` (topological; the goal excluded by the caller) at each point, under
    the CPTs ``cpt_of(e)`` (shape ``(*cards[parents[e]], cards[e])``)."""
    codes = np.asarray(points, dtype=np.int64)[:, None, :]
    prob = np.ones(codes.shape[:2])
    for e in order:
        r = int(cards[e])
        cpt = np.asarray(cpt_of(e), dtype=np.float64).reshape(-1, r)
        p_e = cpt[_keys(codes, parents[e], cards)]                      # (P, J, r)
        codes = np.repeat(codes, r, axis=1)
        codes[:, :, e] = np.tile(np.arange(r), codes.shape[1] // r)
        prob = (prob[:, :, None] * p_e).reshape(prob.shape[0], -1)
    return codes, prob


def choice_families(values: np.ndarray, cards: Sequence[int], *, goal: int,
                    object_vars: Sequence[int], action_vars: Sequence[int],
                    effect_vars: Sequence[int], parents: Sequence[Sequence[int]],
                    allowed: np.ndarray, settings: ChoiceSettings = ChoiceSettings()
                    ) -> dict[int, list[tuple[tuple[int, ...], float]]]:
    """Per relevant effect (the goal and its effect ancestors under ``parents``), the
    parent sets the value averages over with their weights: the posterior's ``top``
    (× 1 − balance) and the saturated set (× balance). ``allowed[j, i]``: j → i may exist."""
    roots = tuple(sorted(set(object_vars) | set(action_vars)))
    candidates = choice_candidates(cards, goal=goal, object_vars=object_vars,
                                   action_vars=action_vars, effect_vars=effect_vars,
                                   parents=parents, allowed=allowed)
    out = {}
    for e, cands in candidates.items():
        alts = family_alternatives(values, cards, e, cands, structure_ess=settings.structure_ess,
                                   max_parents=settings.max_parents, top=settings.top,
                                   temperature=settings.temperature)
        fam = [(s, (1.0 - settings.balance) * w) for s, w in alts]
        if settings.balance > 0:
            fam.append((roots, settings.balance))
        out[e] = fam
    return out


def _predictive(values, cards, e, parents, ess, keys_c):
    """The learner's BDeu predictive of ``e`` under ``parents`` at the candidate keys."""
    r = int(cards[e])
    q = float(np.prod([cards[p] for p in parents])) if parents else 1.0
    need, inv = np.unique(keys_c.ravel(), return_inverse=True)
    post = _row_counts(values, cards, e, parents, need) + ess / (q * r)
    return (post / post.sum(axis=1, keepdims=True))[inv.reshape(keys_c.shape)]


def evidence_values(values: np.ndarray, cards: Sequence[int], current: dict[int, Sequence[int]],
                    candidates: dict[int, Sequence[int]], ess: float, cand_codes: np.ndarray,
                    cand_prob: np.ndarray, max_parents: int) -> np.ndarray:
    """The expected weight of evidence (Box & Hill 1967) one label at each candidate brings
    for each one-parent extension of the current family of each effect against it:
    ``Σ_e Σ_x KL(pred_{pa_e ∪ x} ‖ pred_{pa_e})`` in bits, the predictives the learner's
    (its prior, its counts). A parent the DAG lacks shows as a disagreement at the points
    that would reveal it; the greedy loss gain alone never asks for those."""
    out = np.zeros(cand_codes.shape[0])
    for e, pa in current.items():
        pa = tuple(sorted(pa))
        if len(pa) >= max_parents:
            continue
        base = _predictive(values, cards, e, pa, ess, _keys(cand_codes, pa, cards))
        for x in candidates[e]:
            if x in pa:
                continue
            fam = tuple(sorted(pa + (x,)))
            alt = _predictive(values, cards, e, fam, ess, _keys(cand_codes, fam, cards))
            kl = (alt * (np.log(alt) - np.log(base))).sum(axis=-1) / _LN2
            out += (cand_prob * kl).sum(axis=-1)
    return out


def choice_candidates(cards, *, goal, object_vars, action_vars, effect_vars, parents, allowed):
    """Per relevant effect, the parents the schema's layering allows it (roots, and effects
    before it in the current network)."""
    order = relevant_effects(effect_vars, goal, parents)
    roots = tuple(sorted(set(object_vars) | set(action_vars)))
    allowed = np.asarray(allowed, dtype=bool)
    return {e: [j for j in roots if allowed[j, e]] + [j for j in order[:pos] if allowed[j, e]]
            for pos, e in enumerate(order)}


def _bdeu_cpt(c: np.ndarray, ess: float) -> np.ndarray:
    """The BDeu posterior mean of a family's counts ``c`` ``(q, r)``: ``ESS / (q · r)`` per cell."""
    post = c + ess / c.size
    return post / post.sum(axis=1, keepdims=True)


def predict_goal(counts: dict, parents, order: Sequence[int], cards: Sequence[int], ess: float,
                 goal: int, points: np.ndarray) -> np.ndarray:
    """The learner's ``P(goal | point)`` ``(Q, r_goal)`` from its family counts
    (``counts[e]``: ``(q_e, r_e)`` over ``parents[e]``, mixed-radix rows) and BDeu prior
    ``ESS / (q_e · r_e)`` — what ``fit_network`` + variable elimination answer."""
    def cpt(e):
        return _bdeu_cpt(counts[e], ess)
    mids = [e for e in order if e != goal]
    codes, prob = configurations(cards, mids, parents, cpt, points)
    pg = cpt(goal)[_keys(codes, parents[goal], cards)]
    return (prob[:, :, None] * pg).sum(axis=1)


def fluid_values(counts: dict, parents, order: Sequence[int], cards: Sequence[int], ess: float,
                 goal: int, label_codes: np.ndarray, label_prob: np.ndarray,
                 query_points: np.ndarray, query_target: np.ndarray,
                 query_weight: np.ndarray | None = None, closed_form: bool = True) -> np.ndarray:
    """The drop of ``Σ_q w_q CE(target_q, P(goal | q))`` (bits) when one label of each
    candidate enters the counts as its *expected* counts (``label_codes`` ``(P, J, n)``,
    ``label_prob`` ``(P, J)``: the full labels and how probable they are), the learner's
    prior at ``ess``. The expected counts rather than the expectation over labels: the
    exact one-step expectation never labels an empty row (its first label sharpens the
    row more than it teaches), the mean update does, as a run of labels would."""
    qw = np.ones(len(query_points)) if query_weight is None else np.asarray(query_weight, float)

    def loss(c):
        pred = predict_goal(c, parents, order, cards, ess, goal, query_points)
        return float(-(qw[:, None] * query_target * np.log2(np.clip(pred, 1e-300, 1.0))).sum())

    if closed_form and list(order) == [goal]:
        return _fluid_goal_only(counts[goal], parents[goal], cards, ess, goal, label_codes,
                                label_prob, query_points, query_target, qw)
    base = loss(counts)
    keys = {e: _keys(label_codes, parents[e], cards) for e in order}
    # candidates that add the same expected counts (same rows, same label probabilities)
    # get the same value: one loss per distinct update
    sig = np.concatenate([keys[e] * int(cards[e]) + label_codes[:, :, e] for e in order]
                         + [np.round(label_prob * 2**40).astype(np.int64)], axis=1)
    uniq, first, inv = np.unique(sig, axis=0, return_index=True, return_inverse=True)
    vals = np.zeros(len(uniq))
    for u, p in enumerate(first):
        c = {}
        for e in order:
            inc = np.zeros_like(counts[e])
            np.add.at(inc, (keys[e][p], label_codes[p, :, e]), label_prob[p])
            c[e] = counts[e] + inc
        vals[u] = base - loss(c)
    return vals[np.asarray(inv).ravel()]


def _fluid_goal_only(c: np.ndarray, pa, cards, ess, goal, label_codes, label_prob,
                     query_points, query_target, qw) -> np.ndarray:
    """:func:`fluid_values` when the goal is the only effect that matters: a candidate
    changes one row, so only the queries of that row change — closed form, vectorised."""
    r = int(cards[goal])
    a = ess / c.size
    rows = _keys(label_codes[:, 0, :], pa, cards)                       # (P,)
    inc = np.zeros((len(rows), r))
    np.add.at(inc, (np.repeat(np.arange(len(rows)), label_codes.shape[1]),
                    label_codes[:, :, goal].ravel()), label_prob.ravel())
    before = (c[rows] + a) / (c[rows] + a).sum(axis=1, keepdims=True)
    after = (c[rows] + inc + a) / (c[rows] + inc + a).sum(axis=1, keepdims=True)
    target = np.zeros_like(c)                                           # Σ_q w_q t_q per row
    np.add.at(target, _keys(query_points, pa, cards), qw[:, None] * query_target)
    return (target[rows] * (np.log2(after) - np.log2(before))).sum(axis=1)


def plugin_labels(values: np.ndarray, counts: dict, parents, order: Sequence[int],
                  cards: Sequence[int], ess: float, roots: Sequence[int], points: np.ndarray,
                  m: float | None) -> tuple[np.ndarray, np.ndarray]:
    """An estimate of the truth at each point, for :func:`fluid_values`: the full labels
    ``(P, J, n)`` of the effects ``order`` and their probabilities ``(P, J)`` — the point's
    own label frequencies shrunk to the learner's predictive with ``m`` pseudo-labels,
    ``(n_{p,j} + m · pred(j | p)) / (n_p + m)`` (``m`` None: ``pred`` alone), ``pred`` the
    learner's structure with the fixed ``ess`` (the learner's grows with the trials). Where a point has trials this sees what the
    learner's prior (ESS growing with the trials) and its structure smooth away."""
    def cpt(e):
        return _bdeu_cpt(counts[e], ess)
    codes, prob = configurations(cards, list(order), parents, cpt, points)
    if m is None:                      # the structure's estimate alone
        return codes, prob
    cols = sorted(set(roots) | set(order))
    radix = [int(cards[c]) for c in cols]

    def key(x):
        k = np.zeros(x.shape[:-1], dtype=np.int64)
        for c, r in zip(cols, radix):
            k = k * r + x[..., c]
        return k
    kc = key(codes)                                                # (P, J)
    n_pj = np.zeros(kc.shape)
    if len(values):
        kd = np.sort(key(values))
        n_pj = (np.searchsorted(kd, kc, side="right") - np.searchsorted(kd, kc)).astype(float)
    n_p = n_pj.sum(axis=1, keepdims=True)
    return codes, (n_pj + m * prob) / (n_p + m)


def goal_marginal(codes: np.ndarray, prob: np.ndarray, goal: int, r: int) -> np.ndarray:
    """``(P, r)`` distribution of the goal from full labels and their probabilities."""
    return np.stack([(prob * (codes[:, :, goal] == k)).sum(axis=1) for k in range(r)], axis=1)
