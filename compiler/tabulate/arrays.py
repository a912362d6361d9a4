"""Step 2 of the build: one network's exact answers, credible intervals, misfit flags and
next-trial data (:func:`network_arrays`), and the structures its intervals average over."""

from __future__ import annotations

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.emit.tables import NetworkArrays, as_compact, quantize
from graspaff.compiler.infer import misfit as misfit_flags   # by module: a test chooses the flagged points
from graspaff.compiler.infer.inference import Compact, stability_compact, support_compact
from graspaff.compiler.infer.choice.next_trial import ROW, next_compact, settings as next_settings
from graspaff.compiler.infer.choice.trial_table import MAX_POINTS, grid_size, value_compact
from graspaff.compiler.infer.choice.trial_value import ChoiceSettings
from graspaff.compiler.infer.uncertainty import DEFAULT_DRAWS, interval_compact
from graspaff.compiler.infer.unknowns import (DEFAULT_UNKNOWN, TrialCatalog, answers,
                                              catalog_stability, resolve_pea_prior)
from graspaff.compiler.infer.extrapolation import evidence_weights, fit_hierarchies
from graspaff.compiler.learn.bootstrap import (BOOTSTRAP_METHODS, bootstrap_parents,
                                               bootstrap_structures, saturated_network)
from graspaff.compiler.learn.params import Ensemble
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.compiler.tabulate.base import NETWORK_METHODS, Progress, _plain

def network_arrays(name: str, model, data: Dataset, *, structure: dict | None = None,
                   settings: dict | None = None, unknown: str | None = None,
                   pea_prior: str | None = None, intervals: bool = False,
                   interval_level: float = 0.9, interval_draws: int | None = None,
                   seed: int = 0, next_trial: bool = True, structures=None,
                   hierarchy_cache: dict | None = None,
                   structure_ess: float = DEFAULT_SETTINGS.structure_ess) -> NetworkArrays:
    """Exact answers of ``model``, each over the axes it depends on, ready for the writer;
    with ``intervals`` also the credible interval of the desired goal state
    (:mod:`graspaff.compiler.infer.uncertainty`; under the ``independent`` meaning of unknown).

    Cost in proportion to what is stored: every answer is computed by variable elimination
    over its own axes (:mod:`graspaff.compiler.infer.inference`), never over the whole space.
    ``unknown`` and ``pea_prior`` as in :func:`rebuild`; what was built is recorded in the
    network's settings (``unknown``: the meaning, its fallback reason if any, the PEA prior).
    With ``next_trial`` (and a model with Dirichlet posteriors) also the stored next-trial
    choice (:mod:`graspaff.compiler.infer.choice.next_trial`, the NEXT message).
    ``hierarchy_cache``: shared by the networks of one build (:func:`interval_hierarchy`);
    ``structure_ess``: the build's BDeu ESS, which the intervals' nested folds re-choose the
    goal's parents with.
    """

    ans = answers(model, data, unknown=unknown or DEFAULT_UNKNOWN,
                  pea_prior=resolve_pea_prior(data.schema, pea_prior))
    settings = {**(settings or {}), "unknown": _plain(ans.record)}
    interval = misfit = None
    if intervals:
        answer, meaning = None, ans.record["unknown"]
        if meaning == "catalog":      # intervals of the answer the table stores
            catalog = TrialCatalog.from_data(data)

            def answer(net):
                return catalog_stability(net, catalog, stability_compact(net))
        drawn, hierarchy = interval_hierarchy(model, data, structures, cache=hierarchy_cache,
                                              structure_ess=structure_ess)
        iv = interval_compact(model, level=interval_level, seed=seed, mean=ans.stability,
                              draws=DEFAULT_DRAWS if interval_draws is None else interval_draws,
                              structures=drawn, answer=answer, unknown=meaning,
                              hierarchy=hierarchy)
        interval = _hull(iv.compact, ans.stability, data.schema.goal_state)
        settings["interval"] = iv.settings()
        # which entries' own trials contradict the stored point (INTERVAL's misfit flag)
        misfit = misfit_flags.misfit_points(data, ans.stability)
        settings["misfit"] = misfit.settings()
    support = support_compact(model, data)
    nxt = None
    if next_trial and _has_posteriors(model):
        # exploit must agree with BEST, which reads the stored PDA: hand over that one
        pda = as_compact(ans.pda, "pda", data.schema)
        # the stored choice: the trial's value (compiler/infer/choice/trial_value.py) where the
        # schema's grid allows it, else the information gain
        choice = ChoiceSettings() if grid_size(data.schema) <= MAX_POINTS else None
        gain = None if choice is None else value_compact(
            model, data.values, choice, max_points=_next_points_budget(
                [ans.stability, support, ans.pda, ans.pea, interval]))
        nxt = next_compact(model, Compact(pda.axes, quantize(pda.values), pda.n_axes), support,
                           gain=gain)
        settings["next"] = next_settings(None if choice is None else choice.record())
    return NetworkArrays(name=name, method=getattr(model, "method", name), stability=ans.stability,
                         support=support, pda=ans.pda, pea=ans.pea,
                         structure=structure or {}, settings=settings, interval=interval,
                         misfit=misfit, next=nxt)


def interval_hierarchy(model, data: Dataset, structures=None, *, cache: dict | None = None,
                       structure_ess: float = DEFAULT_SETTINGS.structure_ess):
    """The saturated goal family with each drawn structure's answer as its prior (the
    ``structures`` the intervals average over, else the model's own members), every
    structure's strength fitted by leave-one-object-out
    (:func:`~graspaff.compiler.infer.extrapolation.fit_hierarchies`; ``cache`` shares the
    fits between networks; ``structure_ess``: the nested folds' BDeu ESS); ``None`` where the goal's parents already are the saturated
    ones (EN) or the family is too large
    (:data:`~graspaff.compiler.learn.bootstrap.MAX_SATURATED_ROWS`).

    Returns ``(structures, hierarchies)``: with a hierarchy the structures are reweighted
    by their goal family's marginal likelihood (:func:`~graspaff.compiler.infer.extrapolation.evidence_weights`);
    without one, ``structures`` as given and ``None``."""
    base = model.members[0][1] if isinstance(model, Ensemble) else model
    if getattr(base, "posteriors", None) is None:
        return structures, None
    sat = saturated_network(data, base, ess=base.settings.get("ess"))
    members = (list(structures) if structures else
               list(model.members) if isinstance(model, Ensemble) else [(1.0, model)])
    if any(getattr(m, "posteriors", None) is None for _, m in members):
        return structures, None
    hierarchies = fit_hierarchies(data, members, sat, cache=cache, structure_ess=structure_ess)
    if hierarchies is None:
        return structures, None
    weights = evidence_weights(members, hierarchies)
    return [(w, m) for w, (_, m) in zip(weights, members)], hierarchies


# a network's blocks together stay below this (the size target, tests/compile/table/test_build.py)
_NETWORK_BYTES = 60 * 1024


def _next_points_budget(blocks) -> int:
    """Extended object points the next block may span so that the network, its other blocks
    stored as u16, stays within :data:`_NETWORK_BYTES` (at least 64 points)."""
    used = 0
    for b in blocks:
        vals = getattr(b, "values", b)
        if vals is not None:
            used += 2 * int(np.asarray(vals).size)
    return max(64, (_NETWORK_BYTES - used) // (2 * ROW))


def _has_posteriors(model) -> bool:
    members = [m for _, m in model.members] if hasattr(model, "members") else [model]
    return all(getattr(m, "posteriors", None) is not None for m in members)


def interval_structures(ds: Dataset, models: dict, b: int, *, seed: int, layering: bool,
                         structure_ess: float, ess: float | None, say: Progress,
                         found: dict | None = None) -> dict:
    """Per network, the (weight, network) structures its intervals average over: the DAGs
    of ``b`` bootstrap resamples learned by the network's method (``en`` has none: its
    structure is the schema's); ``bma`` mixes its posterior members and the bootstrap DAGs
    half and half. Empty when ``b`` is 0. (The saturated goal family is not one of them: it
    is the layer every drawn structure's answer is the prior of, :func:`interval_hierarchy`.)"""
    if b <= 0:
        return {}
    found = {} if found is None else found    # algo -> resampled DAGs (a prefix is a smaller b)
    out = {}
    for name, (model, _, _) in models.items():
        method = NETWORK_METHODS[name]
        if method not in BOOTSTRAP_METHODS:
            continue
        algo = BOOTSTRAP_METHODS[method]
        if algo not in found:
            say(f"structure bootstrap for the intervals: {b} resamples ({algo})")
            found[algo] = bootstrap_parents(ds, method, b, seed=seed, layering=layering,
                                            ess=structure_ess)
        if isinstance(model, Ensemble):
            base = model.members[0][1]
            boot = bootstrap_structures(ds, base, found[algo][:b], ess=ess)
            mix = ([(0.5 * w, m) for w, m in model.members] + [(0.5 * w, m) for w, m in boot])
        else:
            base = model
            mix = bootstrap_structures(ds, model, found[algo][:b], ess=ess)
        out[name] = mix
    return out


def learned_parents(models: dict) -> dict:
    """Name → parents of each learned network (an ensemble: the union of its members'),
    what :func:`~graspaff.compiler.plan.plan_network` plans its answers over."""
    out = {}
    for name, (model, _, _) in models.items():
        if name == "en":
            continue
        if isinstance(model, Ensemble):
            n = len(model.members[0][1].parents)
            out[name] = [tuple(sorted({p for _, m in model.members for p in m.parents[i]}))
                         for i in range(n)]
        else:
            out[name] = [tuple(p) for p in model.parents]
    return out


def _hull(iv, stab, s: int):
    """The interval widened to hold the point answer (the posterior mean of a skewed
    answer can lie outside its shortest credible interval, e.g. Beta(0.01, 1)): over the
    union of both compacts' axes, ``lo = min(lo, p)`` and ``hi = max(hi, p)``."""
    axes = tuple(sorted(set(iv.axes) | set(stab.axes)))
    shape = tuple(max(a, b) for a, b in zip(iv.on_axes(axes).shape[:len(axes)],
                                            stab.on_axes(axes).shape[:len(axes)]))
    p = np.broadcast_to(stab.on_axes(axes)[..., s], shape)
    v = np.broadcast_to(iv.on_axes(axes), shape + (2,))
    out = np.stack([np.minimum(v[..., 0], p), np.maximum(v[..., 1], p)], axis=-1)
    return Compact(axes, np.ascontiguousarray(out), iv.n_axes)
