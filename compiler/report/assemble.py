"""The thesis's evaluation, end to end: learn, fit, cross-validate, export, write the report.

:func:`build_report` runs chapters 4.3–6.3 of the thesis on a trial set and writes into
``out_dir``:

* ``report.md`` — tables laid out like the thesis's (Tables 4, 5, 7–12, link strengths, the
  uncertainty reduction of 4.4) and a "Does it hold?" section that states each qualitative
  finding of the thesis, the thesis's number beside ours, and whether it holds here;
* ``report.html`` — the same, rendered, one self-contained page (figures embedded);
* ``report.json`` — the key numbers, machine-readable;
* ``figures/*.png`` — Figure 13 (edge marginals), 14–16 (held-out MLE vs inferred) and
  17–18 (P(A | o)) for our networks;
* ``networks/*.bif`` and ``*.xmlbif`` — every learned network (and the BMA's members), for
  pgmpy, GeNIe, SamIam.

Networks: DP (MAP DAG of the exact DP), DP+MCMC (the best DAG the converged chains visited),
K2, EN, and BMA (the pooled DP+MCMC sample, :func:`~graspaff.compiler.learn.params.fit_ensemble`),
all learned with the :mod:`~graspaff.compiler.settings` that ``graspaff build`` uses.
Structures are learned once on all data; cross-validation re-fits parameters per fold, as
the thesis did; :mod:`graspaff.compiler.report.sensitivity` repeats the evaluation over a
grid of structure ESS values and with structures re-learned per fold. Held-out predictions
are also scored for calibration (log loss, Brier, reliability) against the uniform predictor
and, on simulated trials, the true distribution. The comparison with the thesis's own
numbers (only on the thesis's schema) is :mod:`graspaff.compiler.report.findings`; the
markdown is rendered by :mod:`graspaff.compiler.report.render.markdown`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from graspaff.atomic import atomic_write_text
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.evaluate.linkstrength import link_strengths, uncertainty_reduction
from graspaff.compiler.evaluate.loo import (CVResult, affordance_table, calibration, friedman, loo,
                                        medians, pea_pda_differences, rank_counts,
                                        truth_predictor, uniform_predictor, uniform_share)
from graspaff.compiler.infer.affordances import influential_actions
from graspaff.compiler.infer.inference import ModelTooLargeError
from graspaff.compiler.infer.unknowns import resolve_pea_prior
from graspaff.compiler.infer.views import pea_view, stability_view
from graspaff.compiler.learn.params import Ensemble, Network, fit_ensemble, fit_network
from graspaff.compiler.learn import structure   # by module: a test that forbids learning replaces it
from graspaff.compiler.plan.report_plan import missing_text
from graspaff.compiler.report.artifacts import FILE_TAG, write_exports, write_figures
from graspaff.compiler.report.findings import (ORDER, REFERENCE_GRASPS, THESIS, THESIS_THREE,
                                               is_thesis_schema, thesis_findings)
from graspaff.compiler.report.provenance import fixed_in_advance
from graspaff.compiler.report.render.html import render_html
from graspaff.compiler.report.render.markdown import render
from graspaff.compiler.report.robustness import DEFAULT_PLAN, run_robustness, summarise_robustness
from graspaff.compiler.report.sensitivity import ESS_GRID, run_sensitivity, summarise
from graspaff.compiler.settings import DEFAULT_SETTINGS, LearningSettings
from graspaff.errors import GraspaffError

__all__ = ["NETWORK_NAMES", "REFERENCE_GRASPS", "THESIS", "ReportContext", "ReportError",
           "build_report"]

Progress = Callable[[str, int, int], None]

# ``--networks`` names (graspaff build's) -> the report's.
NETWORK_NAMES = {tag: name for name, tag in FILE_TAG.items()}


@dataclass
class ReportContext:
    """Everything the markdown renderer needs."""

    data: Dataset
    data_label: str
    settings: dict
    structures: dict = field(default_factory=dict)     # name -> StructureResult
    models: dict = field(default_factory=dict)         # name -> Network | Ensemble
    cv: CVResult | None = None
    facts: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)        # (caption, relative path)
    learning: LearningSettings = DEFAULT_SETTINGS
    simulated: bool = False
    sensitivity: object = None                         # sensitivity.Sensitivity
    robustness: object = None                          # robustness.Robustness
    exports: list = field(default_factory=list)        # relative paths
    networks: tuple = ORDER                            # the networks evaluated, in ORDER
    skipped: list = field(default_factory=list)        # (section, why and what brings it back)
    elapsed: float = 0.0
    truth: object = None                               # simulate.GroundTruth, if known


def _skip(ctx: ReportContext, section: str, why: str, progress: Progress | None) -> None:
    """Leave ``section`` out, with one line in report.md and in the progress."""
    ctx.skipped.append((section, why))
    if progress:
        progress(f"left out: {section} ({why})", 1, 1)


def _learn(data: Dataset, ls: LearningSettings, seed: int, progress: Progress | None,
           observational: bool = True, networks=ORDER):
    out = {}
    plan = [(name, method, opts) for name, method, opts in
            (("DP", "dp", {}), ("DP+MCMC", "dpmcmc", ls.mcmc_options()), ("K2", "k2", {}),
             ("EN", "en", {}))
            if name in networks or (name == "DP+MCMC" and "BMA" in networks)]
    for k, (name, method, opts) in enumerate(plan):
        if progress:
            progress(f"structure {name}", k, len(plan) + 1)
        out[name] = structure.learn_structure(data, method, seed=seed, progress=progress,
                                    layering=ls.layering and method != "en",
                                    ess=ls.structure_ess, **opts)
    if observational:
        if progress:
            progress("structure DP (observational, Figure 13b)", len(plan), len(plan) + 1)
        out["DP observational"] = structure.learn_structure(data, "dp", observational=True, seed=seed,
                                                  ess=ls.structure_ess)
    return out


def _fit(data: Dataset, structures: dict, ess: float | None, bma_mass: float, bma_max: int,
         networks=ORDER):
    models: dict[str, Network | Ensemble] = {}
    for name in ("DP", "DP+MCMC", "K2", "EN"):
        if name in networks:
            models[name] = fit_network(data, structures[name].parents, name=name,
                                       method=FILE_TAG[name], ess=ess)
    if "BMA" in networks:
        samples = structures["DP+MCMC"].samples
        models["BMA"] = fit_ensemble(data, samples, name="BMA", ess=ess, mass=bma_mass,
                                     max_members=bma_max)
    return models


def _compute(ctx: ReportContext, progress: Progress | None) -> None:
    data, schema, models = ctx.data, ctx.data.schema, ctx.models
    nets = ctx.networks
    three = tuple(m for m in THESIS_THREE if m in nets)
    f = ctx.facts
    f["networks"] = list(nets)
    f["edges"] = {m: models[m].n_edges for m in nets if isinstance(models[m], Network)}
    f["goal_parents"] = {m: [schema.names[p] for p in models[m].goal_parents()]
                         for m in nets if isinstance(models[m], Network)}
    f["link_strengths"], f["uncertainty_reduction"] = {}, {}
    for m in nets:
        try:        # exact marginals of a family / Markov blanket when the joint is too big
            if isinstance(models[m], Network):
                f["link_strengths"][m] = [(schema.names[l.parent], schema.names[l.child], l.bits,
                                           l.percent) for l in link_strengths(models[m])]
                f["uncertainty_reduction"][m] = uncertainty_reduction(models[m])
            else:
                f["uncertainty_reduction"][m] = float(sum(w * uncertainty_reduction(n)
                                                          for w, n in models[m].members))
        except ModelTooLargeError as exc:
            f["link_strengths"].pop(m, None)
            _skip(ctx, f"link strengths and uncertainty reduction of {m}",
                  f"{exc}; fewer parents or states would bring it back", progress)
    fam: dict[tuple[str, ...], int] = {}
    if "DP+MCMC" in ctx.structures:
        for pa, c in ctx.structures["DP+MCMC"].samples:
            key = tuple(schema.names[p] for p in pa[schema.goal_index])
            fam[key] = fam.get(key, 0) + int(c)
    total = sum(fam.values())
    f["goal_family_posterior"] = sorted(((k, c / total) for k, c in fam.items()),
                                        key=lambda kv: (-kv[1], kv[0]))[:5]
    f["bma"] = dict(models["BMA"].settings) if "BMA" in models else None

    relearn = None  # structures learned once from all data (thesis 5.1), unless asked
    if ctx.settings["relearn"]:
        st = ctx.settings

        def relearn(train: Dataset):
            return _fit(train, _learn(train, ctx.learning, st["seed"], None, observational=False,
                                      networks=nets),
                        st["ess_arg"], st["bma_mass"], st["bma_max_members"], networks=nets)
    prior = ctx.settings["pea_prior"]
    ctx.cv = cv = loo(data, models, ess=ctx.settings["ess_arg"], relearn=relearn, progress=progress,
                      pea_prior=prior)
    kl = cv.kl_matrix(nets)
    cols = [nets.index(m) for m in three]
    f["objects"] = [fr.object for fr in cv.folds]
    f["median_kl"] = dict(zip(nets, medians(kl).tolist()))
    f["friedman_three"] = friedman(kl[:, cols])
    f["friedman_all"] = friedman(kl)
    sm, eq = rank_counts(kl[:, cols])
    f["table5_three"] = {m: (int(a), int(b)) for m, a, b in zip(three, sm, eq)}
    sm, eq = rank_counts(kl)
    f["table5_all"] = {m: (int(a), int(b)) for m, a, b in zip(nets, sm, eq)}
    f["uniform_share"] = {m: uniform_share(cv, m) for m in nets}
    f["novel_share"] = {m: float(np.mean(np.concatenate([(fr.support[m] == 0) for fr in cv.folds])))
                        for m in nets}

    if progress:
        progress("affordances", 0, 1)
    f["aff_all"] = {m: affordance_table(models[m], schema, prior) for m in nets}
    # P(a | o, goal state) over every action, as the shipped table stores it (report.json)
    peas = {m: pea_view(models[m], prior) for m in nets}
    f["pea_full"] = {m: {o.name: peas[m][o.features].ravel().tolist() for o in schema.catalog}
                     for m in nets}
    f["aff_cv"] = {m: [(fr.object, fr.affordance[m]) for fr in cv.folds] for m in nets}
    f["table12"] = {(m, s): pea_pda_differences([a for _, a in f[f"aff_{s}"][m]])
                    for m in nets for s in ("all", "cv")}
    f["keep"] = {m: [schema.names[v] for v in influential_actions(stability_view(models[m]), schema)]
                 for m in nets}
    f["pda_uniform_cv"] = {m: sum(1 for _, a in f["aff_cv"][m] if a["pda_uniform"]) for m in nets}
    f["mcmc"] = (_mcmc_facts(ctx.structures["DP+MCMC"]) if "DP+MCMC" in ctx.structures
                 else None)
    predictors = {m: (lambda fr, m=m: fr.q[m]) for m in nets}
    predictors["uniform"] = uniform_predictor
    if ctx.truth is not None:
        predictors["true distribution"] = truth_predictor(schema, ctx.truth)
    f["calibration"] = calibration(cv, predictors)
    missing = [m for m in ORDER if m not in nets]
    if missing and is_thesis_schema(schema):
        f["table7"], f["reference"], f["holds"] = {}, {}, []
        _skip(ctx, "the thesis's findings (\"Does it hold?\", Table 7)",
              f"they compare all five networks and {', '.join(missing)} is left out; "
              f"--networks with all five brings them back", progress)
    else:
        thesis_findings(f, models.get("DP"), schema)
    f["fixed_in_advance"] = fixed_in_advance(schema, ctx.truth) if f["holds"] else {}


def _mcmc_facts(res) -> dict:
    st, spread = res.settings, res.spread
    names = res.names
    worst = st.get("worst_edge")   # an allowed edge, never a self-loop (learn/chains.worst_edge)
    return {"chains": st.get("chains"), "samples_per_chain": st.get("samples_per_chain"),
            "tol": st.get("tol"), "converged": st.get("converged"), "bound_hit": st.get("bound_hit"),
            "max_spread": float(spread.max()) if spread is not None else float("nan"),
            "worst_edge": f"{names[worst[0]]} → {names[worst[1]]}" if worst else "none (no edge is allowed)",
            "rounds": st.get("rounds"),
            "spread": spread.tolist() if spread is not None else None}


def _json_facts(ctx: ReportContext) -> dict:
    f = ctx.facts
    return {
        "data": ctx.data_label, "data_sha256": ctx.data.sha256(), "settings": ctx.settings,
        "edges": f["edges"], "goal_parents": f["goal_parents"],
        "median_kl": f["median_kl"], "friedman_three": list(f["friedman_three"]),
        "friedman_all": list(f["friedman_all"]), "table5_three": f["table5_three"],
        "table5_all": f["table5_all"], "uniform_share": f["uniform_share"],
        "novel_share": f["novel_share"], "uncertainty_reduction": f["uncertainty_reduction"],
        "kl": {fr.object: fr.kl for fr in ctx.cv.folds},
        "table7": f["table7"],
        "table12": {f"{m}/{s}": v for (m, s), v in f["table12"].items()},
        "reference": {f"{m}/{o}": v for (m, o), v in f["reference"].items()},
        "holds": f["holds"], "fixed_in_advance": f.get("fixed_in_advance") or {},
        "bma": f["bma"], "mcmc": f["mcmc"],
        "learning_settings": ctx.learning.to_json(), "simulated": ctx.simulated,
        "calibration": {m: {k: v for k, v in c.items() if k != "reliability"}
                        for m, c in f["calibration"].items()},
        "sensitivity": _sens_json(ctx), "robustness": _robust_json(ctx),
        "pea_prior": ctx.settings["pea_prior"],
        "pea": f["pea_full"],
        "goal_family_posterior": [[list(k), v] for k, v in f["goal_family_posterior"]],
    }


def _sens_json(ctx) -> dict | None:
    sens = ctx.sensitivity
    if sens is None:
        return None
    return {"grid": list(sens.grid),
            "points": {f"{e:g}/{p}": v for (e, p), v in sens.points.items()},
            "findings": summarise(sens)}


def _robust_json(ctx) -> dict | None:
    rob = ctx.robustness
    if rob is None:
        return None
    plan = rob.plan
    return {"plan": {"replicates": plan.replicates, "structure_ess": list(plan.structure_ess),
                     "param_ess": [("10% of the training rows" if e is None else e)
                                   for e in plan.param_ess], "protocols": list(plan.protocols)},
            "source": rob.source, "findings": summarise_robustness(rob),
            "cannot_vary": {k: list(v) for k, v in rob.depends.items()}}


class ReportError(GraspaffError):
    """The trial set cannot be evaluated as the thesis did (too few objects, no catalog)."""


def _check(data: Dataset, label: str) -> None:
    schema = data.schema
    named = sorted({o for o in data.objects if o})
    if len(named) < 2:
        raise ReportError(f"{label}: leave-one-object-out needs trials of at least two named "
                          f"objects (found {len(named)}); fill the 'object' column")
    if data.n_rows == 0 or not schema.object_vars or not schema.action_vars:
        raise ReportError(f"{label}: the report needs trials and a schema with object and "
                          f"action variables")


def build_report(data: Dataset, out_dir: str | Path, *, data_label: str = "", seed: int = 0,
                 settings: LearningSettings = DEFAULT_SETTINGS, ess: float | None = None,
                 samples: int | None = None, burn_in: int | None = None,
                 layering: bool | None = None, bma_mass: float = 0.99, bma_max: int = 50,
                 bma_export: int = 10, figures: bool = True, relearn: bool = False,
                 truth=None, simulated: bool = False, sensitivity_grid=None,
                 pea_prior: str | None = None, robustness=None, networks=None,
                 observational: bool | None = None, why_missing=None,
                 progress: Progress | None = None,
                 build_mcmc_max_samples: int | None = None) -> ReportContext:
    """Run the whole evaluation on ``data`` and write the report into ``out_dir``.

    Learning follows ``settings`` (by default the same :data:`DEFAULT_SETTINGS` as
    ``graspaff build``); ``ess`` (parameters), ``samples``/``burn_in`` (DP+MCMC, per chain)
    and ``layering`` override single fields. Same data, options and seed give byte-identical
    ``report.md``, ``report.json`` and network files (the run time is returned in
    ``ctx.elapsed``, not written). ``figures=False`` skips the PNGs (the slowest part).
    ``relearn=True`` learns every structure again in each cross-validation fold.
    ``truth`` (a :class:`~graspaff.simulate.GroundTruth`) adds the generating distribution
    to the calibration; ``simulated`` says that the trials came from the simulator, whose
    truth was written from the thesis. ``sensitivity_grid``: structure ESS values of the
    sensitivity section (default :data:`~graspaff.compiler.report.sensitivity.ESS_GRID`;
    an empty tuple leaves the section out). ``pea_prior``: PEA's P(a), by default the one
    ``graspaff build`` ships for this schema (:func:`~graspaff.compiler.infer.unknowns.resolve_pea_prior`).
    ``robustness``: a :class:`~graspaff.compiler.report.robustness.RobustnessPlan` (default
    :data:`~graspaff.compiler.report.robustness.DEFAULT_PLAN`; ``None`` fields skip a knob).
    ``networks``: the ``graspaff build --networks`` names to evaluate (default all five);
    sections that need a network left out are skipped with a line in report.md (and the
    thesis's findings, the sensitivity and the robustness sections need DP, EN and K2).
    ``build_mcmc_max_samples``: the DP+MCMC bound a default ``graspaff build`` of these
    trials records (its plan may lower the default), which the head's "the settings a
    default build uses" compares with (default: :data:`DEFAULT_SETTINGS`'s).
    ``observational``: learn the all-observational DP of Figure 13b (default: with the figures
    and DP; ``False`` when the plan says it does not fit). ``why_missing``: network name
    (``en``) -> why it does not fit, for the lines of the sections left out.
    """
    t0 = time.perf_counter()
    _check(data, data_label or "trials")
    ls = settings.replace(param_ess=ess, mcmc_samples=samples, mcmc_burn_in=burn_in,
                          layering=layering)
    if ls.mcmc_max_samples < ls.mcmc_samples:
        ls = ls.replace(mcmc_max_samples=ls.mcmc_samples)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings_d = {"seed": seed, "ess": "10% of the training rows" if ls.param_ess is None else ls.param_ess,
                  "ess_arg": ls.param_ess, "structure_ess": ls.structure_ess,
                  "mcmc_samples": ls.mcmc_samples, "mcmc_burn_in": ls.mcmc_burn_in,
                  "mcmc_chains": ls.mcmc_chains, "mcmc_tol": ls.mcmc_tol,
                  "mcmc_max_samples": ls.mcmc_max_samples,
                  "bma_mass": bma_mass, "bma_max_members": bma_max, "rows": data.n_rows,
                  "relearn": bool(relearn), "layering": bool(ls.layering),
                  "pea_prior": resolve_pea_prior(data.schema, pea_prior),
                  "pea_prior_build": resolve_pea_prior(data.schema, None),
                  # the bound a default build records for these trials (its plan may lower
                  # the default): what "the settings a default build uses" compares with
                  "mcmc_max_samples_build": (DEFAULT_SETTINGS.mcmc_max_samples
                                             if build_mcmc_max_samples is None
                                             else int(build_mcmc_max_samples))}
    ctx = ReportContext(data=data, data_label=data_label, settings=settings_d, learning=ls,
                        simulated=bool(simulated or truth is not None))
    ctx.truth = truth
    nets = ORDER if networks is None else tuple(m for m in ORDER if FILE_TAG[m] in set(networks))
    if not nets:
        raise ReportError(f"no network to evaluate; allowed: {', '.join(FILE_TAG.values())}")
    ctx.networks = nets
    if observational is None:
        observational = figures and "DP" in nets
    elif observational is False and figures and "DP" in nets:
        _skip(ctx, "Figure 13b (edge marginals of an all-observational DP)",
              "its exact DP does not fit the plan's limits; fewer object features bring it back",
              progress)
    ctx.structures = _learn(data, ls, seed, progress, observational=observational, networks=nets)
    ctx.models = _fit(data, ctx.structures, ls.param_ess, bma_mass, bma_max, networks=nets)
    _compute(ctx, progress)
    grid = ESS_GRID if sensitivity_grid is None else tuple(sensitivity_grid)
    lacking = [m for m in THESIS_THREE if m not in nets]
    missing = missing_text([FILE_TAG[m] for m in lacking], dict(why_missing or {}))
    if grid and lacking:
        _skip(ctx, "sensitivity to the structure ESS", missing, progress)
    elif grid:
        ctx.sensitivity = run_sensitivity(data, ls, grid=grid, progress=progress,
                                          pea_prior=settings_d["pea_prior"])
    plan = DEFAULT_PLAN if robustness is None else robustness
    if plan and lacking:
        _skip(ctx, "robustness (seeds × ESS × protocol)", missing, progress)
    elif plan:
        ctx.robustness = run_robustness(data, ls, ctx.facts, plan=plan, truth=truth,
                                        pea_prior=settings_d["pea_prior"], progress=progress)
    if figures:
        write_figures(ctx, out, progress)
    write_exports(ctx, out, bma_export)
    ctx.elapsed = time.perf_counter() - t0
    atomic_write_text(out / "report.json",
                      json.dumps(_json_facts(ctx), indent=1, sort_keys=True, default=_jsonable) + "\n")
    text = render(ctx)
    page = render_html(text, out, title=text.splitlines()[0].lstrip("# "))
    atomic_write_text(out / "report.md", text)
    atomic_write_text(out / "report.html", page)
    return ctx


def _jsonable(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(type(x))
