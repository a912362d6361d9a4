"""How much every finding depends on one setting: the structure ESS and the LOO protocol.

For each structure ESS of a grid (the report's: :data:`ESS_GRID`) the DP and K2 structures
are learned again (EN is fixed by the schema), and the leave-one-object-out evaluation runs
under both protocols:

* ``once``    — structures learned once from all trials, parameters re-fitted per fold
  (the thesis, 5.1);
* ``relearn`` — every structure learned again from each fold's training trials.

Each setting yields the Friedman p of DP, EN, K2, the median KLs, the DP parents of the goal
and — on the thesis's schema — the verdict of every thesis finding
(:func:`~graspaff.compiler.report.findings.findings_rows`). :func:`summarise` then says, per
finding, at which settings it holds: *robust* (every setting), *fragile* (some) or *never*.
DP+MCMC and BMA are left out here: they are the DP's structure averaged, and re-sampling them
per fold and ESS would multiply the run time without informing these findings.

Structures are cached per (held-out object, method, ESS), so the all-data structures of the
"once" protocol, and those shared with the main report, are learned a single time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.evaluate.loo import (affordance_table, friedman, loo, medians,
                                        pea_pda_differences, rank_counts, uniform_share)
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.report.findings import (FAILS, HOLDS, NOT_COMPARABLE, THESIS_THREE,
                                               findings_rows, is_thesis_schema, thesis_findings)
from graspaff.compiler.settings import LearningSettings
from graspaff.compiler.learn import structure   # by module: a test that forbids learning replaces it

__all__ = ["ESS_GRID", "PROTOCOLS", "Sensitivity", "run_sensitivity", "summarise", "three_facts"]

ESS_GRID = (1.0, 2.0, 5.0, 8.0, 10.0, 20.0, 50.0, 75.8)
PROTOCOLS = ("once", "relearn")
PROTOCOL_TEXT = {"once": "structure once (thesis)", "relearn": "structure re-learned per fold"}
Progress = Callable[[str, int, int], None]


@dataclass
class Sensitivity:
    """The grid's results: ``points[(ess, protocol)]`` → dict with ``friedman`` (stat, p),
    ``median_kl``, ``dp_parents``, ``k2_parents`` and ``status`` (finding id → verdict);
    ``findings``: finding id → its text, in report order."""

    grid: tuple[float, ...]
    protocols: tuple[str, ...]
    points: dict = field(default_factory=dict)
    findings: dict = field(default_factory=dict)


class _Cache:
    def __init__(self, data: Dataset, settings: LearningSettings):
        self.data, self.settings, self.store = data, settings, {}

    def parents(self, train: Dataset, held_out: str | None, method: str, ess: float):
        key = (held_out, method, float(ess))
        if key not in self.store:
            self.store[key] = structure.learn_structure(train, method, layering=self.settings.layering,
                                              ess=ess).parents
        return self.store[key]


def _models(data: Dataset, cache: _Cache, held_out: str | None, ess: float, param_ess):
    schema = data.schema
    en = [()] * schema.n
    for child, pas in schema.engineered_parents().items():
        en[schema.index(child)] = tuple(sorted(schema.index(p) for p in pas))
    pa = {"DP": cache.parents(data, held_out, "dp", ess), "K2": cache.parents(data, held_out, "k2", ess),
          "EN": tuple(en)}
    return {m: fit_network(data, pa[m], name=m, method=m.lower(), ess=param_ess) for m in THESIS_THREE}


def three_facts(data: Dataset, models: dict, cv, pea_prior: str = "design") -> dict:
    """The facts :func:`findings_rows` needs, for the networks in ``models``."""
    schema = data.schema
    names = tuple(models)
    kl = cv.kl_matrix(names)
    f = {"median_kl": dict(zip(names, medians(kl).tolist())),
         "friedman_three": friedman(kl[:, [names.index(m) for m in THESIS_THREE]])
         if set(THESIS_THREE) <= set(names) else (float("nan"),) * 2,
         "edges": {m: models[m].n_edges for m in names},
         "goal_parents": {m: [schema.names[p] for p in models[m].goal_parents()] for m in names},
         "uniform_share": {m: uniform_share(cv, m) for m in names},
         "aff_all": {m: affordance_table(models[m], schema, pea_prior) for m in names},
         "aff_cv": {m: [(fr.object, fr.affordance[m]) for fr in cv.folds] for m in names}}
    sub = kl[:, [names.index(m) for m in THESIS_THREE]] if set(THESIS_THREE) <= set(names) else kl
    sm, eq = rank_counts(sub)
    f["table5_three"] = {m: (int(a), int(b)) for m, a, b in zip(THESIS_THREE, sm, eq)}
    f["table12"] = {(m, s): pea_pda_differences([a for _, a in f[f"aff_{s}"][m]])
                    for m in names for s in ("all", "cv")}
    return f


def run_sensitivity(data: Dataset, settings: LearningSettings, *, grid=ESS_GRID,
                    protocols=PROTOCOLS, progress: Progress | None = None,
                    pea_prior: str = "design") -> Sensitivity:
    """Evaluate DP, EN, K2 at every (structure ESS, protocol); see the module docstring."""
    schema = data.schema
    thesis = is_thesis_schema(schema)
    cache = _Cache(data, settings)
    out = Sensitivity(tuple(float(e) for e in grid), tuple(protocols))
    jobs, k = len(grid) * len(protocols), 0
    for ess in out.grid:
        models = _models(data, cache, None, ess, settings.param_ess)
        for proto in out.protocols:
            if progress:
                progress("sensitivity", k, jobs)
            k += 1
            relearn = None
            if proto == "relearn":
                def relearn(train, ess=ess):
                    held = sorted(set(data.objects) - set(train.objects))
                    return _models(train, cache, held[0] if held else "", ess, settings.param_ess)
            cv = loo(data, models, ess=settings.param_ess, relearn=relearn, pea_prior=pea_prior)
            f = three_facts(data, models, cv, pea_prior)
            point = {"friedman": tuple(f["friedman_three"]), "median_kl": f["median_kl"],
                     "dp_parents": f["goal_parents"]["DP"], "k2_parents": f["goal_parents"]["K2"],
                     "status": {}}
            if thesis:
                thesis_findings(f, models["DP"], schema)
                for row in f["holds"]:
                    point["status"][row["id"]] = row["status"]
                    out.findings.setdefault(row["id"], row["finding"])
            out.points[(ess, proto)] = point
    if progress:
        progress("sensitivity", jobs, jobs)
    return out


def _fmt(e: float) -> str:
    return f"{e:g}"


def summarise(sens: Sensitivity) -> dict:
    """Per finding id: ``kind`` (robust / fragile / never / not comparable) and, per
    protocol, the ESS values where it holds as text."""
    out = {}
    for fid in sens.findings:
        per, all_st = {}, []
        for proto in sens.protocols:
            st = [sens.points[(e, proto)]["status"].get(fid, NOT_COMPARABLE) for e in sens.grid]
            all_st += st
            per[proto] = _ranges(sens.grid, [s == HOLDS for s in st])
        comparable = [s for s in all_st if s != NOT_COMPARABLE]
        if not comparable:
            kind = "not comparable"
        elif all(s == HOLDS for s in comparable):
            kind = "robust"
        elif all(s == FAILS for s in comparable):
            kind = "never"
        else:
            kind = "fragile"
        out[fid] = {"kind": kind, "where": per}
    return out


def _ranges(grid, ok) -> str:
    """ESS values where ``ok`` as runs over the grid: ``"1–8, 50"``; "none"; "all"."""
    if all(ok):
        return "all"
    if not any(ok):
        return "none"
    runs, start = [], None
    for k, good in enumerate(list(ok) + [False]):
        if good and start is None:
            start = k
        elif not good and start is not None:
            a, b = grid[start], grid[k - 1]
            runs.append(_fmt(a) if a == b else f"{_fmt(a)}–{_fmt(b)}")
            start = None
    return ", ".join(runs)


def friedman_range(sens: Sensitivity, proto: str) -> tuple[float, float]:
    """Smallest and largest Friedman p over the grid for one protocol."""
    ps = [sens.points[(e, proto)]["friedman"][1] for e in sens.grid]
    ps = [p for p in ps if p == p]
    return (min(ps), max(ps)) if ps else (float("nan"), float("nan"))


def median_winner(point) -> str:
    """The network with the lowest median KL at one setting (ties joined by '='). """
    med = point["median_kl"]
    best = min(med.values())
    return " = ".join(m for m in THESIS_THREE if np.isclose(med[m], best, rtol=0, atol=1e-12))
