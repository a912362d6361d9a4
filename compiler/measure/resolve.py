"""A build's measured features: the cut points it uses and the codes they give the trials.

:func:`resolve_measured` is the build's first step for a schema with measured features. For
each one it takes the schema's cut points, or learns them from the trials' raw values,
supervised by the goal (:mod:`.held_out`, the default; the other methods :mod:`.cuts`); then it bins
every raw value again with :func:`graspaff.runtime.table.bins.bin_value` — the rule the
runtime and the C export use — so the learner, the table and the robot cannot disagree.
What it returns goes into the table (``measured``, FORMAT.md): per feature the unit, range,
cut points, their origin and, when learned, the data they were learned on.

Several learned features, coordinate ascent: first each alone (``held-out`` leaves the
other learned features out of its family; the other methods see their provisional codes),
then sweeps in schema order with the others' current codes until no cut point changes (at
most :data:`SWEEPS`): deterministic.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspaff.errors import GraspaffError
from graspaff.runtime.table.bins import bin_value
from graspaff.schema import LEARN_METHODS, Schema
from graspaff.trials import Trial, outside_range

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.measure.cuts import learn_cuts
from graspaff.compiler.measure.held_out import OFFSET_ROWS_PER_CELL, held_out_cuts
from graspaff.compiler.measure.select import PARAM_ESS_SHARE, cv_cuts

__all__ = ["SWEEPS", "MeasuredError", "Resolved", "binning", "conditioning", "reach",
           "resolve_measured"]

# Conditioning parents are added while configs · states · goal states stays at most the
# number of rows this many times over (past that the counts are too thin to steer a cut).
_CELLS_PER_ROW = 1.0
#: sweeps of coordinate ascent after the first pass (several learned features), at most
SWEEPS = 4
OBJECT_CANDIDATES = True
# "bdeu": the number of bins chosen by held-out loss (:mod:`.select`); False: by the BDeu
# score alone (the benchmark's ablation, and the method before held-out selection)
SELECT_BY_HELD_OUT = True
#: objects per object cell below which the placement leaves a feature out (:func:`placement`)
OBJECTS_PER_CELL = 5
#: object features the trials can fit as the placement's fixed factor are weighed there,
#: not placed with, while the placement's cells hold few objects (:func:`placement`);
#: False: placed whenever their cells keep their objects (the method before; the
#: benchmark's ablation ``placed-all``)
WEIGH_FIRST = True
#: objects per cell of the placement from which placing with the features is kept (there
#: the factor's pooling buys little and its weighted loss costs ~2× the cut search)
WEIGH_BELOW_OBJECTS_PER_CELL = 10


class MeasuredError(GraspaffError):
    """A build cannot bin the trials' measured features (a trial without a raw value for a
    feature whose cut points are learned)."""


@dataclass(frozen=True)
class Resolved:
    """The trials recoded with the build's cut points, and the table's ``measured`` map."""

    trials: tuple[Trial, ...]
    measured: dict
    cuts: dict[str, tuple[float, ...]]


def conditioning(schema: Schema, var: int, n_rows: int) -> list[int]:
    """The goal's other parents that steer the cut search of ``var``: the actions first,
    then the other object features in schema order, while the cells stay within
    :data:`_CELLS_PER_ROW` per row (the actions always)."""
    r = schema.variables[schema.goal_index].card
    k = schema.variables[var].card
    out, cells = [], k * r
    for i in schema.action_vars:
        out.append(i)
        cells *= schema.variables[i].card
    for i in schema.object_vars:
        if i == var:
            continue
        c = schema.variables[i].card
        if cells * c > _CELLS_PER_ROW * n_rows:
            continue
        out.append(i)
        cells *= c
    return out


def placement(schema: Schema, var: int, groups, leave_out: Sequence[int] = (),
              n_rows: int = 0) -> list[int]:
    """The parents the held-out search places the cut points of ``var`` with: the actions,
    then the other object features in schema order while every object cell (the
    feature's states × theirs) holds at least :data:`OBJECTS_PER_CELL` of the named objects
    on average — below that, a held-out object's cell is often empty of others, and the
    placement would chase which training objects happen to share cells (docs/method.md).

    Weigh first (:data:`WEIGH_FIRST`): while those cells hold fewer than
    :data:`WEIGH_BELOW_OBJECTS_PER_CELL` objects and the ``n_rows`` trials can fit every
    other object feature as the placement's fixed factor
    (:data:`~.held_out.OFFSET_ROWS_PER_CELL` rows in each cell of their configurations ×
    the actions' × goal states, the test :func:`.held_out.held_out_cuts` applies), the
    placement takes the actions alone and leaves them all to that factor: it estimates
    their effect once from the objects of every bin, where placing with them judges each
    bin by the few objects that share its codes."""
    actions = list(schema.action_vars)
    out = list(actions)
    others = [j for j in schema.object_vars if j != var and j not in leave_out]
    n_obj = len(set(groups)) if groups is not None else 0
    cells = schema.variables[var].card
    for j in others:
        c = schema.variables[j].card
        if cells * c * OBJECTS_PER_CELL > n_obj:
            continue
        out.append(j)
        cells *= c
    r = schema.variables[schema.goal_index].card
    if (WEIGH_FIRST and len(out) > len(actions) and n_obj < WEIGH_BELOW_OBJECTS_PER_CELL * cells
            and n_rows >= OFFSET_ROWS_PER_CELL * r
            * math.prod(schema.variables[j].card for j in others + actions)):
        return actions
    return out


def _family_vars(schema: Schema, var: int, leave_out: Sequence[int]) -> list[int]:
    """The goal's other parents in the engineered network: every object feature but ``var``
    (and ``leave_out``), every action."""
    return [j for j in (*schema.object_vars, *schema.action_vars)
            if j != var and j not in leave_out]


def _family(schema: Schema, others: Sequence[int], codes: np.ndarray) -> tuple[np.ndarray, float]:
    """The rows' configuration of ``others`` as compact codes, and how many configurations
    there are: what the held-out loss conditions on."""
    if not others:
        return np.zeros(len(codes), dtype=np.int64), 1.0
    _, zf = np.unique(codes[:, others], axis=0, return_inverse=True)
    return zf.reshape(-1).astype(np.int64), float(np.prod([schema.variables[j].card for j in others]))


def _digest(values: np.ndarray, y: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(values, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(y, dtype="<i8").tobytes())
    return h.hexdigest()


def resolve_measured(trials: Sequence[Trial], schema: Schema, *, ess: float = 10.0,
                     methods: dict[str, str] | None = None) -> Resolved:
    """Cut points and codes for the measured features of ``schema`` (see the module
    docstring). ``ess``: the BDeu equivalent sample size of the cut search (the structure
    learner's). ``methods``: feature name → learning method, overriding the schema's
    (the benchmark compares methods on the same data this way)."""
    methods = methods or {}
    measured = schema.measured_vars
    codes = np.array([t.codes for t in trials], dtype=np.int64).reshape(len(trials), schema.n)
    if not measured:
        return Resolved(tuple(trials), {}, {})
    goal = schema.goal_index
    r = schema.variables[goal].card
    learned = [i for i in measured if schema.variables[i].measure.cuts is None
               or schema.names[i] in methods]
    raw = {}
    for i in measured:
        col = [t.values[i] if t.values else None for t in trials]
        missing = [t for t, v in zip(trials, col) if v is None]
        if i in learned and missing:
            t = missing[0]
            who = f"trial {t.trial_id}" if t.trial_id is not None else "a trial"
            raise MeasuredError(
                f"{who} has no measured {schema.names[i]} ({len(missing)} of {len(trials)} "
                f"trials give a state instead of a number); learned cut points need the raw "
                f"value of every trial: give the schema cuts = [...] or import the values")
        raw[i] = np.array([math.nan if v is None else float(v) for v in col])
        # the store admits only values that bin; one outside the range was stored under a
        # wider one (the schema changed since): name it rather than bin it to unknown
        m = schema.variables[i].measure
        out = np.flatnonzero((raw[i] < m.lo) | (raw[i] > m.hi))   # NaN (a state) is neither
        if len(out):
            raise MeasuredError(outside_range(trials[out[0]], schema, i, float(raw[i][out[0]])))
    cuts: dict[int, tuple[float, ...]] = {}
    for i in measured:
        m = schema.variables[i].measure
        cuts[i] = m.cuts if i not in learned else m.provisional_cuts(schema.variables[i].card)

    def recode(i: int) -> None:
        m = schema.variables[i].measure
        have = ~np.isnan(raw[i])
        codes[have, i] = [bin_value(float(x), cuts[i], m.lo, m.hi) for x in raw[i][have]]

    for i in measured:
        recode(i)
    y = codes[:, goal]
    info: dict[int, dict] = {}

    def learn(i: int, leave_out: Sequence[int]) -> tuple[float, ...]:
        v = schema.variables[i]
        method = methods.get(v.name, v.measure.learn or LEARN_METHODS[0])
        max_states = v.measure.max_states or v.card
        groups = [t.object or "" for t in trials] if OBJECT_CANDIDATES else None
        chosen = None
        if method == "held-out":
            fam = _family_vars(schema, i, leave_out)
            zf, q_other = _family(schema, fam, codes)
            # placed given the actions and the object features placement() admits, the
            # number of bins by the whole family (compiler/measure/held_out.py says why)
            placed = placement(schema, i, groups, leave_out, len(trials))
            place = _family(schema, placed, codes)
            rest = [j for j in schema.object_vars if j != i and j not in leave_out
                    and j not in placed]
            offset = _family(schema, rest, codes) if rest else None
            found, chosen = held_out_cuts(raw[i], y, zf, r=r, n_states=v.card, q_other=q_other,
                                          max_states=max_states, groups=groups, place=place,
                                          offset=offset)
            par, ess_used = fam, PARAM_ESS_SHARE * len(trials)
        else:
            par = conditioning(schema, i, len(trials))
            z = np.zeros(len(trials), dtype=np.int64)
            q0 = 1
            for j in par:
                z = z * schema.variables[j].card + codes[:, j]
                q0 *= schema.variables[j].card
            ess_used = ess
            if method == "bdeu" and SELECT_BY_HELD_OUT:
                zf, q_other = _family(schema, _family_vars(schema, i, ()), codes)
                found, chosen = cv_cuts(raw[i], y, z, zf, r=r, q0=q0, n_states=v.card,
                                        max_states=max_states, ess=ess, q_other=q_other,
                                        groups=groups)
            else:
                found = learn_cuts(method, raw[i], y, z, r=r, q0=q0, n_states=v.card,
                                   max_states=max_states, ess=ess, groups=groups)
        info[i] = {"method": method, "n_trials": len(trials),
                   "values_sha256": _digest(raw[i], y),
                   "conditioned_on": [schema.names[j] for j in par], "ess": float(ess_used)}
        if chosen is not None and method == "held-out":
            info[i]["cuts_by_held_out_loss"] = {
                **{k: chosen[k] for k in ("folds", "bins", "candidates")},
                "bins_by": "nested" if "nested_loss" in chosen else "plain",
                "placed_on": [schema.names[j] for j in placed],
                "weighed_on": [schema.names[j] for j in rest] if chosen["weighed"] else []}
        elif chosen is not None:
            info[i]["bins_by_held_out_loss"] = {"folds": chosen["folds"], "bins": chosen["bins"]}
        # learned cuts lie strictly inside the declared range (training values do)
        return tuple(c for c in found if v.measure.lo < c < v.measure.hi)

    # coordinate ascent: first each feature alone (the held-out method leaves the other
    # learned features out of the family; the others see their provisional codes), then
    # sweeps in schema order with the others' current codes until no cut point changes
    first = {i: learn(i, [j for j in learned if j != i]) for i in learned}
    for i, c in first.items():
        cuts[i] = c
        recode(i)
    sweeps = 0
    while len(learned) > 1 and sweeps < SWEEPS:
        sweeps += 1
        changed = False
        for i in learned:
            c = learn(i, ())
            changed |= c != cuts[i]
            cuts[i] = c
            recode(i)
        if not changed:
            break
    for i in learned:
        if "cuts_by_held_out_loss" in info[i]:
            info[i]["cuts_by_held_out_loss"]["sweeps"] = sweeps
    out = {}
    for i in measured:
        v = schema.variables[i]
        entry = {"unit": v.measure.unit, "range": [float(v.measure.lo), float(v.measure.hi)],
                 "cuts": [float(c) for c in cuts[i]],
                 "origin": f"learned:{info[i]['method']}" if i in info else "schema"}
        if i in info:
            entry["learned_on"] = info[i]
        out[v.name] = entry
    new = tuple(Trial(codes=tuple(row), object=t.object, trial_id=t.trial_id,
                      operator=t.operator, recorded_at=t.recorded_at, note=t.note,
                      values=t.values) for t, row in zip(trials, codes.tolist()))
    return Resolved(new, out, {schema.names[i]: cuts[i] for i in measured})


def reach(schema: Schema, cuts: dict[str, Sequence[float]]) -> tuple[int, ...]:
    """Per variable, how many of its states a value can reach: ``len(cuts) + 1`` for a
    measured feature binned with ``cuts`` (name → cut points, :attr:`Resolved.cuts`), every
    state for the others. A measured feature whose learned cut points use fewer bins than
    it has states (a schema's own cuts always give every state one) leaves its top states to
    no measurement: the networks fit them as structural zeros
    (:class:`~graspaff.compiler.dataset.Dataset`, docs/method.md)."""
    out = list(schema.cards)
    for i in schema.measured_vars:
        if schema.names[i] in cuts:
            out[i] = min(out[i], len(cuts[schema.names[i]]) + 1)
    return tuple(out)


def binning(schema: Schema):
    """``None`` for a schema without measured features, else the trials → :class:`Dataset`
    function that bins them as ``graspaff build`` does, the states no bin reaches as
    structural zeros (:func:`reach`; for ``learn`` and ``report``, so every command sees the
    codes the table's cut points give and fits as the build fits)."""
    if not schema.measured_vars:
        return None

    def binned(trials: Sequence[Trial]) -> Dataset:
        res = resolve_measured(trials, schema)
        return Dataset.from_trials(res.trials, schema, reach(schema, res.cuts))
    return binned
