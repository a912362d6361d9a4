"""Exact answers over the extended query space, computed only over the axes they depend on.

The query space is *extended*: each object feature and each action variable gets one extra
index, ``card``, meaning "unknown". An unknown variable is summed out, i.e. marginalised
under the network's own distribution given the known evidence — exact conditioning, never a
uniform guess. Effects other than the goal are always summed out.

Cost in proportion to what is stored: each answer is a :class:`Compact` — an array over the
extended cards of the few axes it depends on (:mod:`graspaff.compiler.infer.relevance`), computed
by variable elimination (:mod:`graspaff.compiler.infer.elimination`) of ``P(goal, R)`` and one
"sum" slice appended per axis (the unknown value). Nothing here builds the joint over the
whole schema, except :func:`joint` (for small schemas, tests and link strengths) and the
dense ``*_table`` views, which broadcast a compact answer to the full extended shape and
refuse (:class:`ModelTooLargeError`) where that would be too large.

Axis order of every dense table here: object variables (schema order), action variables
(schema order), then the row (goal states, actions). Flattened actions are mixed radix over
the action variables in schema order (C order: for the grasp schema ``grasp * n_probe +
probe``).

An :class:`~graspaff.compiler.learn.params.Ensemble` (BMA) answers with the weighted average of
its members' conditionals, ``Σ_G P(G|D) P(s | e, G, D)``, over the union of their axes. The
weights are not updated by the query's evidence: object and action are set by the
experimenter, not observed.

pgmpy's variable elimination / junction tree is the reference in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.elimination import marginal_joint, plan_elimination
from graspaff.compiler.learn.params import Ensemble, Network, family_counts, rows_for_node
from graspaff.compiler.infer.relevance import pea_object_vars, stability_vars
from graspaff.errors import GraspaffError

__all__ = ["Compact", "MAX_DENSE_CELLS", "MAX_FACTOR_CELLS", "MAX_JOINT_CELLS",
           "ModelTooLargeError", "PEA_PRIORS", "answer_vars", "ext_shape",
           "goal_distribution", "joint", "novelty_table", "pea_compact", "pea_table",
           "query_axes", "stability_compact", "stability_table", "support_compact",
           "support_table"]

# The dense joint of joint(): above this it would need hundreds of MB.
MAX_JOINT_CELLS = 20_000_000
# Any factor built by variable elimination, and any compact answer (float64 cells): 2**24
# cells are 128 MiB, so a build stays well inside a controller-class machine's memory.
MAX_FACTOR_CELLS = 1 << 24
# The dense *_table views (evaluation, report) — the whole extended space times the row.
MAX_DENSE_CELLS = 20_000_000
PEA_PRIORS = ("design", "uniform")


class ModelTooLargeError(GraspaffError):
    """An answer would need more memory than the compiler allows; the message says which
    network, which axes and what to change."""


def query_axes(schema) -> tuple[int, ...]:
    """Variable index of each query axis: object variables, then action variables."""
    return tuple(schema.object_vars) + tuple(schema.action_vars)


def ext_shape(schema) -> tuple[int, ...]:
    """Shape of the extended query space (``card + 1`` per object and action variable)."""
    return tuple(schema.cards[v] + 1 for v in query_axes(schema))


@dataclass(frozen=True, eq=False)
class Compact:
    """An answer over the extended space that varies along ``axes`` only.

    Attributes:
        axes: positions in :func:`query_axes` (ascending) the answer depends on.
        values: shape ``(*[ext card of each axis], *row)``; every other axis is implied
            (the answer is the same for each of its values, unknown included).
        n_axes: how many leading query axes the domain has (all of them for stability and
            support; the object axes for PDA and PEA).
    """

    axes: tuple[int, ...]
    values: np.ndarray
    n_axes: int

    @property
    def row_shape(self) -> tuple[int, ...]:
        return self.values.shape[len(self.axes):]

    def dense(self, ext: Sequence[int]) -> np.ndarray:
        """Broadcast to the full domain ``ext`` (the first ``n_axes`` extended cards)."""
        ext = tuple(ext)[:self.n_axes]
        cells = int(np.prod(ext, dtype=np.int64)) * int(np.prod(self.row_shape, dtype=np.int64))
        if cells > MAX_DENSE_CELLS:
            raise ModelTooLargeError(
                f"a dense view of {cells} cells is above the limit of {MAX_DENSE_CELLS}; "
                f"use the compact answers (graspaff build does)")
        shape = [1] * self.n_axes
        for k, a in enumerate(self.axes):
            shape[a] = self.values.shape[k]
        v = self.values.reshape(tuple(shape) + self.row_shape)
        return np.broadcast_to(v, ext + self.row_shape)

    def at(self, point: Sequence[int]) -> np.ndarray:
        """The row at an extended point (one code per domain axis)."""
        return self.values[tuple(int(point[a]) for a in self.axes)]

    def on_axes(self, axes: Sequence[int]) -> np.ndarray:
        """``values`` broadcast onto a superset ``axes`` of :attr:`axes` (ascending)."""
        axes = tuple(axes)
        shape = [1] * len(axes)
        for k, a in enumerate(self.axes):
            shape[axes.index(a)] = self.values.shape[k]
        return self.values.reshape(tuple(shape) + self.row_shape)


def _describe(schema, vars_) -> str:
    return ", ".join(f"{schema.names[v]} ({schema.cards[v]})" for v in vars_) or "none"


def _guard(what: str, model, schema, vars_, cells: int) -> None:
    if cells > MAX_FACTOR_CELLS:
        raise ModelTooLargeError(
            f"network {model.name!r}: {what} needs {cells:,} cells "
            f"(~{cells * 8 / 2**20:,.0f} MiB; the limit is {MAX_FACTOR_CELLS:,}) because it "
            f"depends on {len(vars_)} variables: {_describe(schema, vars_)}; lower "
            f"--max-parents, use layering, or drop or merge object features the goal depends on")


def _joint_over(net: Network, keep: Sequence[int], what: str) -> np.ndarray:
    """``P(keep)`` by variable elimination, after checking its cost."""
    schema = net.schema
    plan = plan_elimination(net.parents, schema.cards, keep)
    _guard(what, net, schema, keep, plan.max_cells)
    return marginal_joint(net.parents, net.cpts, schema.cards, keep, plan)


def _extend(arr: np.ndarray, n: int) -> np.ndarray:
    """Append the "unknown" slice (the sum) along each of the first ``n`` axes."""
    for k in range(n):
        arr = np.concatenate([arr, arr.sum(axis=k, keepdims=True)], axis=k)
    return arr


def _normalise(a: np.ndarray, axis: int) -> np.ndarray:
    tot = a.sum(axis=axis, keepdims=True)
    # CPTs are BDeu posterior means, strictly positive, so every evidence has mass > 0;
    # guard anyway (a hand-made network may contain zeros) and answer uniform there.
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(tot > 0, a / np.where(tot > 0, tot, 1.0), 1.0 / a.shape[axis])
    return out


def answer_vars(model: Network | Ensemble, what: str = "stability") -> tuple[int, ...]:
    """Variables (query-axis order) the ``stability`` or ``pea`` answer of ``model`` depends on;
    for an ensemble, the union over its members."""
    nets = [m for _, m in model.members] if isinstance(model, Ensemble) else [model]
    fn = stability_vars if what == "stability" else pea_object_vars
    found: set[int] = set()
    for net in nets:
        found.update(fn(net.schema, net.parents))
    return _query_order(model.schema, found)


def _query_order(schema, vars_) -> tuple[int, ...]:
    """``vars_`` in query-axis order (objects, then actions): :class:`Compact` axes ascend,
    and with an action declared before an object schema order would not."""
    q = query_axes(schema)
    return tuple(sorted(vars_, key=q.index))


def _positions(schema, vars_) -> tuple[int, ...]:
    q = query_axes(schema)
    return tuple(q.index(v) for v in vars_)


def _check_stored(model, schema, vars_, row: int, what: str) -> None:
    cells = row
    for v in vars_:
        cells *= schema.cards[v] + 1
    _guard(what, model, schema, vars_, cells)


def _mixture(model: Ensemble, vars_, row: int, n_axes: int, member_answer, what: str) -> Compact:
    """BMA: the members' compact answers, weighted, over the union ``vars_`` of their axes."""
    schema = model.schema
    _check_stored(model, schema, vars_, row, what)
    axes = _positions(schema, vars_)
    total = sum(w * member_answer(m).on_axes(axes) for w, m in model.members)
    shape = tuple(schema.cards[v] + 1 for v in vars_) + (row,)
    return Compact(axes, np.ascontiguousarray(np.broadcast_to(total, shape)), n_axes)


def stability_compact(model: Network | Ensemble) -> Compact:
    """``P(goal | object, action)`` over the axes it depends on (unknown = index ``card``).

    ``values`` has shape ``(*[c + 1 for each axis], r_goal)``; rows sum to 1.
    """
    schema = model.schema
    n_q = len(query_axes(schema))
    r = schema.cards[schema.goal_index]
    if isinstance(model, Ensemble):
        return _mixture(model, answer_vars(model), r, n_q, stability_compact,
                        "P(goal | object, action)")
    vars_ = _query_order(schema, stability_vars(schema, model.parents))
    _check_stored(model, schema, vars_, r, "P(goal | object, action)")
    j = _joint_over(model, (*vars_, schema.goal_index), "P(goal, object, action)")
    return Compact(_positions(schema, vars_), _normalise(_extend(j, len(vars_)), -1), n_q)


def _known_actions(schema, comp: Compact) -> np.ndarray:
    """From a stability compact: ``(*ext object axes of comp, n_actions, r)`` over the known
    actions (broadcast along the action variables the answer does not depend on)."""
    n_obj = len(schema.object_vars)
    a_cards = [schema.cards[v] for v in schema.action_vars]
    # known states only on the action axes (the object axes keep "unknown")
    idx = tuple(slice(None) if a < n_obj else slice(0, a_cards[a - n_obj]) for a in comp.axes)
    v = comp.values[idx]
    n_o = sum(a < n_obj for a in comp.axes)
    shape = list(v.shape[:n_o]) + [1] * len(a_cards)
    for a in comp.axes[n_o:]:
        shape[n_o + a - n_obj] = a_cards[a - n_obj]
    v = np.broadcast_to(v.reshape(tuple(shape) + comp.row_shape),
                        tuple(shape[:n_o]) + tuple(a_cards) + comp.row_shape)
    return v.reshape(tuple(shape[:n_o]) + (-1,) + comp.row_shape)


def pda_compact(model: Network | Ensemble, weights: Sequence[float] | None = None,
                stab: Compact | None = None) -> Compact:
    """PDA (eq. 4 with the shift) over the object axes it depends on:
    ``(*ext object axes, n_actions)``."""
    from graspaff.compiler.infer.affordances import pda   # lazy (cycle): affordances imports this module
    schema = model.schema
    stab = stab or stability_compact(model)
    n_obj = len(schema.object_vars)
    known = _known_actions(schema, stab)
    w = schema.weights if weights is None else weights
    return Compact(tuple(a for a in stab.axes if a < n_obj), pda(known, w), n_obj)


def pea_compact(model: Network | Ensemble, prior: str = "design",
                stab: Compact | None = None) -> Compact:
    """``P(a | o, goal = goal_state)`` (thesis eq. 5) over the object axes it depends on:
    values ``(*ext object axes, n_actions)``, known actions only.

    ``prior`` is P(a | o) in Bayes' rule: ``design`` — the network's own (with root actions
    chosen by the experimenter, the design's action frequencies); ``uniform`` — every action
    equally likely, so PEA ranks actions by ``P(goal_state | a, o)`` alone.
    """
    if prior not in PEA_PRIORS:
        raise ValueError(f"PEA prior must be one of {', '.join(PEA_PRIORS)}, got {prior!r}")
    schema = model.schema
    n_obj = len(schema.object_vars)
    if prior == "uniform":
        stab = stab or stability_compact(model)
        known = _known_actions(schema, stab)[..., schema.goal_state]
        return Compact(tuple(a for a in stab.axes if a < n_obj), _normalise(known, -1), n_obj)
    if isinstance(model, Ensemble):
        return _mixture(model, answer_vars(model, "pea"), schema.n_actions(), n_obj,
                        lambda m: pea_compact(m, prior), "P(action | object, goal)")
    vars_ = pea_object_vars(schema, model.parents)
    _check_stored(model, schema, vars_, schema.n_actions(), "P(action | object, goal)")
    keep = (*vars_, *schema.action_vars, schema.goal_index)
    j = _joint_over(model, keep, "P(goal, action, object)")[..., schema.goal_state]
    j = _extend(j, len(vars_))
    j = j.reshape(j.shape[:len(vars_)] + (-1,))
    return Compact(_positions(schema, vars_), _normalise(j, -1), n_obj)


def support_compact(model: Network | Ensemble, data: Dataset) -> Compact:
    """Training trials behind each answer: the rows used for the goal's CPT (see
    :func:`~graspaff.compiler.learn.params.rows_for_node`) that agree with the query on every
    *known* object/action variable the answer depends on (:func:`answer_vars`; for an
    ensemble the union over its members). Zero means the answer rests on the prior alone
    (thesis 5.3: "the BN has never been exposed to a similar object").

    Values: int64 of shape ``(*[c + 1 for each axis])``.
    """
    schema = data.schema
    g = schema.goal_index
    vars_ = answer_vars(model)
    _check_stored(model, schema, vars_, 1, "the support counts")
    net = model.map_member if isinstance(model, Ensemble) else model
    rows = rows_for_node(data, g, net.settings.get("counts", "design"))
    if vars_:
        counts = family_counts(data, vars_[-1], list(vars_[:-1]), rows)
    else:
        counts = np.asarray(int(rows.sum()))
    counts = _extend(np.asarray(counts, dtype=np.int64), len(vars_))
    return Compact(_positions(schema, vars_), counts, len(query_axes(schema)))


# --- dense views (evaluation, report, small schemas) ---------------------------------------

def stability_table(model: Network | Ensemble) -> np.ndarray:
    """``P(goal | object, action)`` over the whole extended space: float64 of shape
    ``(*[c+1 for object cards], *[c+1 for action cards], r_goal)``; index ``card`` on an
    axis means that variable is unknown (marginalised exactly)."""
    return np.ascontiguousarray(stability_compact(model).dense(ext_shape(model.schema)))


def pea_table(model: Network | Ensemble, prior: str = "design") -> np.ndarray:
    """``P(a | o, goal = goal_state)`` for every extended object point: shape
    ``(*[c+1 for object cards], n_actions)``, known actions only (see :func:`pea_compact`)."""
    return np.ascontiguousarray(pea_compact(model, prior).dense(ext_shape(model.schema)))


def support_table(model: Network | Ensemble, data: Dataset) -> np.ndarray:
    """:func:`support_compact` over the whole extended space (``ext_shape``), int64."""
    return np.ascontiguousarray(support_compact(model, data).dense(ext_shape(data.schema)))


def novelty_table(model: Network | Ensemble, data: Dataset) -> np.ndarray:
    """True where the prediction rests on the prior alone (``support == 0``)."""
    return support_table(model, data) == 0


def joint(net: Network) -> np.ndarray:
    """The full joint ``P(x)`` as an array of shape ``schema.cards`` (schema order); for
    small schemas only (:data:`MAX_JOINT_CELLS`)."""
    cells = int(np.prod(net.schema.cards, dtype=np.int64))
    if cells > MAX_JOINT_CELLS:
        raise ModelTooLargeError(
            f"schema {net.schema.name!r} has a joint of {cells} cells; a dense joint "
            f"supports at most {MAX_JOINT_CELLS} (fewer variables or states)")
    return marginal_joint(net.parents, net.cpts, net.schema.cards, tuple(range(net.schema.n)))


def goal_distribution(model: Network | Ensemble, evidence: Mapping[int, int] | None = None,
                      target: int | None = None) -> np.ndarray:
    """``P(target | evidence)`` for arbitrary evidence (variable index → 0-based state).

    ``target`` defaults to the schema's goal. Any variable may be evidence, including
    effects; it is the general form of what :func:`stability_table` tabulates.
    """
    if isinstance(model, Ensemble):
        return sum(w * goal_distribution(m, evidence, target) for w, m in model.members)
    schema = model.schema
    t = schema.goal_index if target is None else int(target)
    evidence = dict(evidence or {})
    if t in evidence:
        raise ValueError(f"{schema.names[t]} is both the target and evidence")
    for v, s in evidence.items():
        if not 0 <= int(s) < schema.cards[v]:
            raise ValueError(f"state {s} out of range for {schema.names[v]} (0..{schema.cards[v] - 1})")
    ev = sorted(evidence)
    j = _joint_over(model, (*ev, t), f"P({schema.names[t]} | evidence)")
    return _normalise(j[tuple(int(evidence[v]) for v in ev)], axis=0)
