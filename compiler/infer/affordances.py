"""Affordances from effect predictions (thesis 6.2): PDA (eq. 4), PEA (eq. 5), Table 7.

PDA turns ``P(s | o, a)`` into a distribution over actions. Eq. 4 as printed divides the
weighted scores by their sum, which is not a distribution when scores are negative (the
weights are +3 / −1 / −4). As docs/method.md fixes it, the weighted score of each action is
shifted so that the worst action scores 0, then normalised over the actions; if every
action scores the same the answer is uniform (the thesis's "ALL"). Only the shift makes
dvd's PDA of 1.0000 in Table 10 possible: one action better than several equally bad
ones takes all the mass.

PEA is ``argmax_a P(a | o, S = goal_state)`` with that probability; ``P(a | o)`` comes
from the network (:func:`~graspaff.compiler.infer.inference.pea_table`).

Action index = mixed radix over the action variables in schema order (grasp-major for the
grasp schema: ``grasp * n_probe + probe``). When an action variable has no influence on the
goal in a network (the probe under DP), the thesis reports affordances over the remaining
variables (grasps, baseline 0.25): :func:`influential_actions` finds such variables and
:func:`reduce_pda` / :func:`reduce_pea` aggregate them away.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graspaff.compiler.infer.inference import pea_table, query_axes, stability_table
from graspaff.compiler.learn.params import Ensemble, Network
from graspaff.compiler.infer.views import View

__all__ = ["action_codes", "action_label", "best_actions", "influential_actions", "known_slice",
           "object_affordance", "outcome_summary", "pda", "pea", "reduce_pda", "reduce_pea",
           "tied_label"]

TIE = 1e-9  # two affordance probabilities closer than this are the same action quality


def pda(stab_known: np.ndarray, weights: Sequence[float]) -> np.ndarray:
    """Eq. 4 with the shift: ``(..., n_actions, r)`` effect distributions → ``(..., n_actions)``.

    ``weights`` has one entry per effect state (the schema's ``weights``: +3, −1, −4).
    """
    stab = np.asarray(stab_known, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if stab.shape[-1] != w.shape[0]:
        raise ValueError(f"{w.shape[0]} weights for {stab.shape[-1]} effect states")
    score = stab @ w
    shifted = score - score.min(axis=-1, keepdims=True)
    total = shifted.sum(axis=-1, keepdims=True)
    # All-equal scores leave only rounding noise after the shift: call that uniform.
    flat = total <= 1e-12 * max(1.0, float(np.abs(w).max())) * stab.shape[-2]
    n = stab.shape[-2]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(flat, 1.0 / n, shifted / np.where(flat, 1.0, total))


def known_slice(schema) -> tuple[slice, ...]:
    """Index selecting the known states of every object and action axis of a table."""
    return tuple(slice(0, schema.cards[v]) for v in query_axes(schema))


def pea(model: Network | Ensemble) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5 over the extended object space: ``(probs, best)``.

    ``probs`` has shape ``(*ext object cards, n_actions)`` = ``P(a | o, S = goal_state)``;
    ``best`` is its argmax over actions (first on ties), shape ``(*ext object cards)``.
    """
    probs = pea_table(model)
    return probs, probs.argmax(axis=-1)


def influential_actions(stab: np.ndarray, schema, tol: float = 1e-12) -> tuple[int, ...]:
    """Action variables whose value changes some prediction of the goal.

    ``stab`` is a :func:`~graspaff.compiler.infer.inference.stability_table` or a
    :class:`~graspaff.compiler.infer.views.View` of one (then only its compact axes are read:
    an axis the answer does not depend on changes nothing); the check runs over the known
    object and action states. Returns schema indices in schema order.
    """
    if isinstance(stab, View):
        return _influential_compact(stab.compact, schema, tol)
    known = stab[known_slice(schema)]
    n_obj = len(schema.object_vars)
    keep = []
    for k, v in enumerate(schema.action_vars):
        ax = n_obj + k
        if np.abs(known - np.take(known, [0], axis=ax)).max() > tol:
            keep.append(v)
    return tuple(keep)


def _influential_compact(comp, schema, tol: float) -> tuple[int, ...]:
    """:func:`influential_actions` over a compact answer's own axes (the same maximum
    difference: the dense table only repeats these values)."""
    q = query_axes(schema)
    known = comp.values[tuple(slice(0, schema.cards[q[a]]) for a in comp.axes)]
    n_obj = len(schema.object_vars)
    keep = []
    for k, v in enumerate(schema.action_vars):
        if n_obj + k not in comp.axes:
            continue
        ax = comp.axes.index(n_obj + k)
        if np.abs(known - np.take(known, [0], axis=ax)).max() > tol:
            keep.append(v)
    return tuple(keep)


def _action_axes(schema, n_lead: int):
    return {v: n_lead + k for k, v in enumerate(schema.action_vars)}


def reduce_pda(stab_obj: np.ndarray, schema, keep: Sequence[int]) -> np.ndarray:
    """PDA over the kept action variables for one object.

    ``stab_obj`` has shape ``(*action cards, r)`` (known actions); dropped variables have
    no influence, so their axis is constant and is averaged away before eq. 4.
    """
    axes = _action_axes(schema, 0)
    drop = tuple(axes[v] for v in schema.action_vars if v not in keep)
    red = stab_obj.mean(axis=drop) if drop else stab_obj
    r = stab_obj.shape[-1]
    return pda(red.reshape(-1, r), schema.weights)


def reduce_pea(pea_obj: np.ndarray, schema, keep: Sequence[int]) -> np.ndarray:
    """PEA probabilities over the kept action variables: ``P(kept | o, S)`` (marginal)."""
    shape = tuple(schema.cards[v] for v in schema.action_vars)
    p = np.asarray(pea_obj).reshape(shape)
    drop = tuple(k for k, v in enumerate(schema.action_vars) if v not in keep)
    return (p.sum(axis=drop) if drop else p).reshape(-1)


def action_codes(schema, index: int, keep: Sequence[int] | None = None) -> tuple[int, ...]:
    """0-based codes of the kept action variables for a (reduced) action index."""
    keep = tuple(schema.action_vars) if keep is None else tuple(keep)
    return tuple(int(c) for c in np.unravel_index(index, [schema.cards[v] for v in keep]))


def action_label(schema, index: int, keep: Sequence[int] | None = None) -> str:
    """Thesis notation: 1-based codes joined by commas (``"1,2"``; ``"3"`` for grasps only)."""
    return ",".join(str(c + 1) for c in action_codes(schema, index, keep))


def best_actions(p: np.ndarray, tol: float = TIE) -> list[int]:
    """Indices tied (within ``tol``) for the maximum of ``p``."""
    p = np.asarray(p)
    return [int(i) for i in np.flatnonzero(p >= p.max() - tol)]


def tied_label(schema, p: np.ndarray, keep: Sequence[int] | None = None, tol: float = TIE) -> str:
    """Table 10/11 cell: the best action(s) ``"1,1; 1,2"``, or ``"ALL"`` if every one ties."""
    best = best_actions(p, tol)
    if len(best) == len(p) and len(p) > 1:
        return "ALL"
    return "; ".join(action_label(schema, i, keep) for i in best)


def outcome_summary(stab_obj: np.ndarray, actions: Sequence[int], ddof: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Table 7: mean and STD of each outcome's probability over the chosen actions.

    ``stab_obj`` is ``(n_actions, r)`` (or ``(*action cards, r)``) for one object;
    ``actions`` are flat action indices. ``ddof=1`` is the sample STD (MATLAB's ``std``,
    which the thesis used); pass 0 for the population STD.
    """
    r = stab_obj.shape[-1]
    sel = np.asarray(stab_obj).reshape(-1, r)[list(actions)]
    if len(sel) <= ddof:
        return sel.mean(axis=0), np.zeros(r)
    return sel.mean(axis=0), sel.std(axis=0, ddof=ddof)


def object_affordance(model: Network | Ensemble, features: Sequence[int | None], *,
                      keep: Sequence[int] | None = None, stab: np.ndarray | None = None,
                      pea_probs: np.ndarray | None = None) -> dict:
    """PDA and PEA of one object (features ``None`` = unknown), over the kept actions.

    ``keep`` defaults to :func:`influential_actions` of the model (all of them if none is
    influential). Precomputed ``stab`` / ``pea_probs`` tables may be passed to save work.
    Returns ``keep``, ``pda``, ``pea`` (arrays over reduced actions), ``pda_best``,
    ``pea_best`` (indices), ``pda_label``, ``pea_label`` (thesis notation) and the
    probabilities ``pda_prob``, ``pea_prob`` of the first best action.
    """
    schema = model.schema
    stab = stability_table(model) if stab is None else stab
    if pea_probs is None:
        pea_probs = pea_table(model)
    if keep is None:
        keep = influential_actions(stab, schema) or tuple(schema.action_vars)
    idx = tuple(schema.cards[v] if f is None else int(f)
                for v, f in zip(schema.object_vars, features))
    act_known = tuple(slice(0, schema.cards[v]) for v in schema.action_vars)
    p_da = reduce_pda(stab[idx + act_known], schema, keep)
    p_ea = reduce_pea(pea_probs[idx], schema, keep)
    da_best, ea_best = best_actions(p_da), best_actions(p_ea)
    return {"keep": tuple(keep), "pda": p_da, "pea": p_ea,
            "pda_best": da_best, "pea_best": ea_best,
            "pda_label": tied_label(schema, p_da, keep), "pea_label": tied_label(schema, p_ea, keep),
            "pda_prob": float(p_da[da_best[0]]), "pea_prob": float(p_ea[ea_best[0]]),
            "pda_uniform": len(da_best) == len(p_da)}
