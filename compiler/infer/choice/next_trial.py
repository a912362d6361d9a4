"""What to try next (thesis 7.3): the stored per-point choice the runtime answers NEXT from
in constant time, and the expected information gain of a trial.

**What the choice ranks by.** ``next_compact`` takes the per-(object, action) score it
chooses from as ``gain``: the build hands it the trial's *value*
(:mod:`graspaff.compiler.infer.choice.trial_value`: the expected drop of the query-weighted
held-out log loss over the parent sets' posterior, settings ``choice = "loss"``); the
information gain below (``gain_compact``) is what it falls back to on a schema whose grid is
too large for the value (``choice = "gain"``), and what tables built before the value
stored. Both in bits, stored in units of :data:`GAIN_UNIT`.

**The gain of a trial.** A label of the trial (object ``o``, action ``a``) observes every
effect. Under the BDeu posterior the CPT rows are independent Dirichlets (parameter
independence), so by the chain rule over the effects in topological order the mutual
information between the label and all the parameters splits exactly into one term per
effect ``e``:

    I(label; θ | o, a) = Σ_e  Σ_{pa_e} P(pa_e | o, a) · I(x_e; θ_{e | pa_e})
    I(x; θ) for θ ~ Dir(α) = H(E θ) − E_θ H(θ)
                           = H(α/α₀) − [ψ(α₀ + 1) − Σ_k (α_k/α₀) ψ(α_k + 1)]

(the label reveals ``pa_e`` too, so the expectation is outside; see ``tui/suggest.py`` for the
same Dirichlet formula on the store's counts). Only the goal and the effects that are its
ancestors count: their parameters are the ones that move the served answers. An unknown
object feature is marginalised under the network's own distribution, as every other
answer is; an ensemble (BMA) averages its members' gains with their weights. The gain is
computed by variable elimination over the same axes as ``P(goal | o, a)`` — cost in
proportion to what is stored. Units: bits.

**The stored choice.** Per extended object point, for each mode, ``(action, score, gain,
reason)`` as u16 (12 values a row, :data:`ROW`):

* ``exploit`` — the best action by PDA (the same argmax as BEST: lowest index on ties, on the
  stored u16 PDA); score = its PDA (u16 fixed point).
* ``explore`` — the action with the largest gain; score = its gain.
* ``mix`` — maximises ``(PDA_a / max PDA + gain_a / max gain) / 2`` (both normalised over
  this object's actions, equal weights; a term whose maximum is 0 contributes 0); score =
  that value in u16 fixed point. It explores among the actions that are not much worse
  than the best, and exploits once little is left to learn.

``gain`` is in units of :data:`GAIN_UNIT` bits (1e-4 bits, saturating at 65535). Reasons
(:data:`REASONS`): ``never_tried`` (no trial supports the chosen (o, a)), ``best_known``
(the chosen action is the exploit choice and it was tried), ``uncertain`` (tried, but its
labels leave the most to learn), ``learned`` (explore: even the largest gain is below
:data:`LEARNED_BITS`: nothing much is left to learn here); bit 8 (:data:`TIE_BIT`) says
another action scores the same. All integer arithmetic after the gain is quantised, so the
same gains give the same choices on every machine.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.special import digamma

from graspaff.compiler.infer.elimination import ancestral_closure
from graspaff.compiler.infer.inference import (Compact, _check_stored, _extend, _joint_over,
                                               _known_actions, _mixture, _positions,
                                               answer_vars, query_axes)
from graspaff.compiler.infer.relevance import stability_vars
from graspaff.compiler.learn.params import Ensemble, Network

__all__ = ["GAIN_UNIT", "LEARNED_BITS", "MODES", "REASONS", "ROW", "TIE_BIT", "choice_rows",
    "dirichlet_gain", "gain_compact", "next_compact", "settings"]

MODES = ("exploit", "explore", "mix")
REASONS = {1: "never_tried", 2: "best_known", 3: "uncertain", 4: "learned"}
_NEVER, _BEST, _UNCERTAIN, _LEARNED = 1, 2, 3, 4
TIE_BIT = 0x100
GAIN_UNIT = 1e-4          # bits per unit of the stored gain
LEARNED_BITS = 0.01       # explore: below this largest gain, the point counts as learned
ROW = 4 * len(MODES)      # (action, score, gain, reason) per mode
_LN2 = float(np.log(2.0))


def dirichlet_gain(alpha: np.ndarray) -> np.ndarray:
    """I(x; θ) in nats for θ ~ Dir(α) along the last axis (α > 0), vectorised."""
    a = np.asarray(alpha, dtype=np.float64)
    a0 = a.sum(axis=-1, keepdims=True)
    p = a / a0
    h_pred = -(p * np.log(p)).sum(axis=-1)
    e_h = digamma(a0[..., 0] + 1.0) - (p * digamma(a + 1.0)).sum(axis=-1)
    return np.maximum(0.0, h_pred - e_h)   # >= 0 exactly; clip rounding noise


def _letters(vars_) -> str:
    return "".join(chr(ord("a") + k) for k in vars_)


def _network_gain(net: Network) -> Compact:
    schema = net.schema
    if net.posteriors is None:
        raise ValueError(f"network {net.name!r} has no Dirichlet posteriors (hand-made?): "
                         f"no information gain to compute")
    g = schema.goal_index
    vars_ = stability_vars(schema, net.parents)
    _check_stored(net, schema, vars_, 1, "the information gain")
    nodes = [e for e in sorted(ancestral_closure(net.parents, (g,))) if e in schema.effect_vars]
    total = None
    for e in nodes:
        pa = tuple(net.parents[e])
        gain_e = dirichlet_gain(net.posteriors[e]) / _LN2          # bits, shape cards[pa]
        keep = tuple(sorted(set(vars_) | set(pa)))
        joint = _joint_over(net, keep, "P(parents of an effect, object, action)")
        out = _letters([keep.index(v) for v in vars_])
        k_in = _letters(range(len(keep)))
        p_in = _letters([keep.index(v) for v in pa])
        num = np.einsum(f"{k_in},{p_in}->{out}", joint, gain_e)
        den = np.einsum(f"{k_in}->{out}", joint)
        num, den = _extend(np.asarray(num), len(vars_)), _extend(np.asarray(den), len(vars_))
        part = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        total = part if total is None else total + part
    values = np.zeros(tuple(schema.cards[v] + 1 for v in vars_)) if total is None else total
    # np.array, not ascontiguousarray: that one makes a 0-d gain (no axes) 1-d
    return Compact(_positions(schema, vars_), np.array(values, dtype=np.float64)[..., None],
                   len(query_axes(schema)))


def gain_compact(model: Network | Ensemble) -> Compact:
    """Expected information gain (bits) of one label at each extended (object, action)
    point, over the axes ``P(goal | o, a)`` depends on; row shape ``(1,)``."""
    if isinstance(model, Ensemble):
        return _mixture(model, answer_vars(model), 1, len(query_axes(model.schema)),
                        _network_gain, "the information gain")
    return _network_gain(model)


def settings(choice: dict | None = None) -> dict:
    """What a table's ``next`` block means (recorded in each network's settings).

    ``choice`` — the settings of the value the block stores as its gain
    (:mod:`graspaff.compiler.infer.choice.trial_value`); ``None``: the information gain of this
    module (a schema too large for the value's grid)."""
    out = {"modes": list(MODES), "gain_unit_bits": GAIN_UNIT, "learned_bits": LEARNED_BITS,
           "mix": "argmax (PDA/max PDA + gain/max gain) / 2"}
    if choice is None:
        return {**out, "choice": "gain",
                "gain": "expected information gain of one label about the goal's and its "
                        "effect ancestors' CPT rows (bits)"}
    return {**out, "choice": "loss",
            "gain": "expected reduction of the query-weighted held-out log loss of the goal, "
                    "over the parent sets' posterior, with a balanced fraction and a "
                    "structure-evidence term (bits, summed over the query points)",
            "choice_settings": dict(choice)}


def _on(comp: Compact, axes: Sequence[int], values: np.ndarray | None = None) -> np.ndarray:
    """A compact's values (or ``values`` laid out like them) broadcast onto ``axes``."""
    c = comp if values is None else Compact(comp.axes, values, comp.n_axes)
    return c.on_axes(axes)


def choice_rows(pda_q: np.ndarray, gain_q: np.ndarray, support: np.ndarray) -> np.ndarray:
    """The stored rows from integer arrays over ``(..., n_actions)``: the quantised PDA (rows
    sum to the scale), the quantised gain and the support. Returns ``(..., ROW)`` int64."""
    pda_q, gain_q = np.asarray(pda_q, np.int64), np.asarray(gain_q, np.int64)
    support = np.asarray(support, np.int64)
    maxp = pda_q.max(axis=-1, keepdims=True)
    maxg = gain_q.max(axis=-1, keepdims=True)
    norm_p = pda_q * 65535 // np.maximum(maxp, 1)
    norm_g = np.where(maxg > 0, gain_q * 65535 // np.maximum(maxg, 1), 0)
    mix = (norm_p + norm_g) // 2
    out = []
    exploit_a = None
    for mode, score in zip(MODES, (pda_q, gain_q, mix)):
        a = np.argmax(score, axis=-1)                                # lowest index on ties
        top = np.take_along_axis(score, a[..., None], -1)[..., 0]
        tie = (score == top[..., None]).sum(axis=-1) > 1
        g = np.take_along_axis(gain_q, a[..., None], -1)[..., 0]
        tried = np.take_along_axis(support, a[..., None], -1)[..., 0] > 0
        if mode == "exploit":
            exploit_a = a
            reason = np.where(tried, _BEST, _NEVER)
        elif mode == "explore":
            reason = np.where(~tried, _NEVER,
                              np.where(g * GAIN_UNIT < LEARNED_BITS, _LEARNED, _UNCERTAIN))
        else:
            reason = np.where(~tried, _NEVER, np.where(a == exploit_a, _BEST, _UNCERTAIN))
        out += [a, top, g, reason + tie * TIE_BIT]
    return np.stack(out, axis=-1).astype(np.int64)


def next_compact(model: Network | Ensemble, pda: Compact, support: Compact,
                 gain: Compact | None = None) -> Compact:
    """The ``next`` block's rows over the object axes they depend on:
    ``(*ext object axes, ROW)`` int64 (see the module docstring).

    ``pda`` is the network's PDA *as stored* (quantised to u16 by the table writer, so that
    exploit agrees with BEST, which reads the stored row); ``support`` its support counts."""
    schema = model.schema
    n_obj = len(schema.object_vars)
    gain = gain if gain is not None else gain_compact(model)
    g_known = _known_actions(schema, gain)[..., 0]                    # (*obj axes, n_actions)
    s_known = _known_actions(schema, Compact(support.axes, np.asarray(support.values)[..., None],
                                             support.n_axes))[..., 0]
    g_obj = Compact(tuple(a for a in gain.axes if a < n_obj), g_known, n_obj)
    s_obj = Compact(tuple(a for a in support.axes if a < n_obj), s_known, n_obj)
    axes = tuple(sorted(set(pda.axes) | set(g_obj.axes) | set(s_obj.axes)))
    shape = tuple(schema.cards[schema.object_vars[a]] + 1 for a in axes)
    n_act = schema.n_actions()
    pda_q = np.broadcast_to(_on(pda, axes), shape + (n_act,))
    gain_q = np.minimum(65535, np.round(np.asarray(g_obj.on_axes(axes)) / GAIN_UNIT))
    gain_q = np.broadcast_to(gain_q, shape + (n_act,))
    sup = np.broadcast_to(s_obj.on_axes(axes), shape + (n_act,))
    return Compact(axes, np.ascontiguousarray(choice_rows(pda_q, gain_q, sup)), n_obj)
