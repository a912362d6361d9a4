"""Does each finding survive a second data set? The findings over seeds × ESS × protocol.

Every finding of the report (on the thesis's schema its rows of "Does it hold?", on any
schema the headline statements of :func:`generic_findings`) is evaluated again at every
point of a product grid of the four knobs that decide it:

* **data** — the trials given (replicate 0) and ``replicates`` more data sets of the same
  design: drawn from the simulator's ground truth when the trials are simulated
  (:func:`graspaff.simulate.simulate_trials`, seeds ``DEFAULT_SEED + k``), otherwise a
  bootstrap that resamples the trials within every (object, action) cell, so each replicate
  keeps the design's counts;
* **structure ESS** (DP and K2 are learned again; EN's structure is the schema's);
* **parameter ESS** (``None``: 10 % of the training rows, the build default);
* **LOO protocol** — structures once from all trials (thesis 5.1) or re-learned per fold.

Each finding then carries the share of the grid where it holds (over the points where it
is comparable) and, per knob, the range of that share over the knob's values. A finding
that *cannot* change with a knob — an EN-only finding under the structure ESS or the
protocol, an all-data finding under the protocol, a structure-only finding under the
parameter ESS — is marked "cannot vary" for that knob (:func:`invariant_knobs`) instead of
being counted as robust to it.

Cost: structures are cached per (replicate, held-out object, method, structure ESS), so the
parameter-ESS values and the "once" protocol reuse them; only DP, EN and K2 are evaluated
(DP+MCMC and BMA are the DP's structure averaged, and re-sampling them per point would
multiply the run time without informing these findings).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.evaluate.loo import loo
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.report.findings import (FAILS, HOLDS, NOT_COMPARABLE, THESIS_THREE,
                                               is_thesis_schema, thesis_findings)
from graspaff.compiler.settings import LearningSettings
from graspaff.simulate import DEFAULT_SEED, simulate_trials
from graspaff.compiler.report.sensitivity import three_facts
from graspaff.compiler.learn import structure   # by module: a test that forbids learning replaces it

__all__ = ["DEFAULT_PLAN", "KNOBS", "Robustness", "RobustnessPlan", "generic_findings",
           "invariant_knobs", "replicate", "run_robustness", "summarise_robustness"]

Progress = Callable[[str, int, int], None]
KNOBS = ("data", "structure ESS", "parameter ESS", "protocol")


@dataclass(frozen=True)
class RobustnessPlan:
    """The grid: ``replicates`` data sets beside the given one, the structure and parameter
    ESS values (``None`` in ``param_ess``: 10 % of the training rows) and the protocols."""

    replicates: int = 10
    structure_ess: tuple = (2.0, 10.0, 50.0)
    param_ess: tuple = (None, 5.0)
    protocols: tuple = ("once", "relearn")

    def points(self) -> list[tuple]:
        return list(itertools.product(range(self.replicates + 1), self.structure_ess,
                                      self.param_ess, self.protocols))


DEFAULT_PLAN = RobustnessPlan()


@dataclass
class Robustness:
    """``status[point][finding id]`` → verdict; ``findings``: id → text (report order);
    ``source``: how the replicates were drawn; ``plan``."""

    plan: RobustnessPlan
    source: str
    findings: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    depends: dict = field(default_factory=dict)


def replicate(data: Dataset, k: int, truth=None) -> Dataset:
    """Data set ``k`` of the design (``k = 0``: ``data`` itself); see the module docstring."""
    if k == 0:
        return data
    schema = data.schema
    if truth is not None:
        cells = len(schema.catalog) * int(np.prod([schema.cards[v] for v in schema.action_vars]))
        n = min(max(data.n_rows, 3 * cells), 10 * cells)   # the simulator's 3..10 per cell
        trials = simulate_trials(schema, seed=DEFAULT_SEED + k, n_trials=n, truth=truth)
        return Dataset.from_trials(trials, schema)
    rng = np.random.default_rng(20_090 + k)
    names = {o: i for i, o in enumerate(sorted(set(data.objects)))}
    keys = np.column_stack([np.asarray([names[o] for o in data.objects], dtype=np.int64),
                            data.values[:, list(schema.object_vars) + list(schema.action_vars)]])
    _, cell = np.unique(keys, axis=0, return_inverse=True)
    rows = np.empty(data.n_rows, dtype=np.int64)
    for c in range(int(cell.max()) + 1):
        members = np.flatnonzero(cell == c)
        rows[members] = rng.choice(members, size=len(members), replace=True)
    return data.subset(rows)


def _uses(fid: str) -> tuple[frozenset, bool, bool]:
    """(networks read, reads the held-out folds, reads the structure only) of a finding id."""
    three = frozenset(THESIS_THREE)
    parts = fid.split("_")
    if fid in ("k2_sparsest",):
        return three, False, True
    if fid == "k2_parents":
        return frozenset({"K2"}), False, True
    if parts[0] == "table7":
        return frozenset({"DP"}), False, False
    if parts[0] in ("pda", "pea") and len(parts) >= 3:
        return frozenset({parts[1]}), False, False
    if fid.startswith("table12_std_"):
        return frozenset({parts[-1]}), True, False
    if parts[0] == "table12" and len(parts) == 3:
        return frozenset({parts[1]}), parts[2] == "cv", False
    if fid.startswith("table10_congruent_"):
        return frozenset({parts[-1]}), False, False
    if fid == "table11_uniform":
        return frozenset({"DP", "EN"}), True, False
    return three, True, False


def invariant_knobs(fid: str) -> tuple[str, ...]:
    """The knobs that cannot change finding ``fid`` (by construction, not by observation)."""
    nets, cv, structure_only = _uses(fid)
    out = []
    if nets == {"EN"}:
        out.append("structure ESS")        # EN's structure is the schema's
    if not cv or nets == {"EN"}:
        out.append("protocol")             # all-data findings; EN re-learned is EN
    if structure_only:
        out.append("parameter ESS")
    return tuple(out)


def generic_findings(f: dict) -> list[dict]:
    """Schema-free statements of this run (lowest median KL, Friedman, most uniform network)
    as finding rows; their verdict at another point says whether the statement still holds."""
    med, us = f["median_kl"], f["uniform_share"]
    lo = min(med[m] for m in THESIS_THREE)
    best = [m for m in THESIS_THREE if med[m] <= lo + 1e-9]
    rows = [("kl_best", f"{' = '.join(best)} {'has' if len(best) == 1 else 'share'} the lowest "
             "median KL of DP, EN, K2", lambda g: _winners(g["median_kl"], min) == best)]
    p = f["friedman_three"][1]
    if p == p:
        sig = p < 0.05
        rows.append(("friedman_sig", "Friedman test: DP, EN, K2 differ (p < 0.05)" if sig else
                     "Friedman test: no significant difference between DP, EN, K2 (p ≥ 0.05)",
                     lambda g, sig=sig: (g["friedman_three"][1] < 0.05) == sig
                     if g["friedman_three"][1] == g["friedman_three"][1] else None))
    most = _winners(us, max)
    rows.append(("uniform_most", f"{' = '.join(most)} gives the most all-uniform held-out objects",
                 lambda g: _winners(g["uniform_share"], max) == most))
    return [{"id": i, "finding": t, "check": c} for i, t, c in rows]


def _winners(d: dict, pick) -> list[str]:
    v = pick(d[m] for m in THESIS_THREE)
    return [m for m in THESIS_THREE if abs(d[m] - v) <= 1e-9]


class _Structures:
    """Structures per (replicate, held-out object, method, ESS), learned once each."""

    def __init__(self, settings: LearningSettings):
        self.settings, self.store = settings, {}

    def parents(self, rep: int, train: Dataset, held_out: str, method: str, ess: float):
        key = (rep, held_out, method, float(ess))
        if key not in self.store:
            self.store[key] = structure.learn_structure(train, method, layering=self.settings.layering,
                                              ess=ess).parents
        return self.store[key]


def point_models(data: Dataset, cache: _Structures, rep: int, held_out: str, ess: float,
                 param_ess) -> dict:
    """DP, EN, K2 fitted on ``data`` with structures at structure ESS ``ess``."""
    schema = data.schema
    en = [()] * schema.n
    for child, pas in schema.engineered_parents().items():
        en[schema.index(child)] = tuple(sorted(schema.index(p) for p in pas))
    pa = {"DP": cache.parents(rep, data, held_out, "dp", ess),
          "K2": cache.parents(rep, data, held_out, "k2", ess), "EN": tuple(en)}
    return {m: fit_network(data, pa[m], name=m, method=m.lower(), ess=param_ess)
            for m in THESIS_THREE}


def evaluate_point(data: Dataset, cache: _Structures, rep: int, ess: float, param_ess,
                   proto: str, pea_prior: str) -> tuple[dict, dict]:
    """The models on all of ``data`` and the facts of one grid point."""
    models = point_models(data, cache, rep, "", ess, param_ess)
    relearn = None
    if proto == "relearn":
        def relearn(train):
            held = sorted(set(data.objects) - set(train.objects))
            return point_models(train, cache, rep, held[0] if held else "?", ess, param_ess)
    cv = loo(data, models, ess=param_ess, relearn=relearn, pea_prior=pea_prior)
    f = three_facts(data, models, cv, pea_prior)
    return models, f


def run_robustness(data: Dataset, settings: LearningSettings, main_facts: dict, *,
                   plan: RobustnessPlan = DEFAULT_PLAN, truth=None, pea_prior: str = "uniform",
                   progress: Progress | None = None) -> Robustness:
    """Every finding at every point of ``plan``; see the module docstring."""
    schema = data.schema
    thesis = is_thesis_schema(schema)
    source = ("the simulator's ground truth, seeds 2010–" if truth is not None else
              "a bootstrap within every (object, action) cell, seeds ")
    source += f"{2009 + plan.replicates}" if truth is not None else f"1–{plan.replicates}"
    out = Robustness(plan, source if plan.replicates else "the given trials only")
    generic = [] if thesis else generic_findings(main_facts)
    for g in generic:
        out.findings[g["id"]] = g["finding"]
    cache = _Structures(settings)
    points = plan.points()
    reps: dict[int, Dataset] = {}
    for k, point in enumerate(points):
        if progress:
            progress("robustness (seeds × ESS × protocol)", k, len(points))
        rep, ess, pe, proto = point
        if rep not in reps:
            reps = {rep: replicate(data, rep, truth)}      # keep one replicate in memory
        d = reps[rep]
        models, f = evaluate_point(d, cache, rep, ess, pe, proto, pea_prior)
        st = {}
        if thesis:
            thesis_findings(f, models["DP"], schema)
            for row in f["holds"]:
                st[row["id"]] = row["status"]
                out.findings.setdefault(row["id"], row["finding"])
        for g in generic:
            v = g["check"](f)
            st[g["id"]] = NOT_COMPARABLE if v is None else (HOLDS if v else FAILS)
        out.status[point] = st
    if progress:
        progress("robustness (seeds × ESS × protocol)", len(points), len(points))
    out.depends = {fid: invariant_knobs(fid) for fid in out.findings}
    return out


def _knob_values(plan: RobustnessPlan) -> dict:
    return {"data": list(range(plan.replicates + 1)), "structure ESS": list(plan.structure_ess),
            "parameter ESS": list(plan.param_ess), "protocol": list(plan.protocols)}


def summarise_robustness(rob: Robustness) -> dict:
    """Per finding: ``holds``/``comparable`` points, ``share``, ``kind`` (robust: every
    comparable point; never: none; fragile: some; not comparable) and ``knobs``: knob →
    ``"cannot vary"`` or the (lowest, highest) share over that knob's values."""
    out = {}
    values = _knob_values(rob.plan)
    for fid in rob.findings:
        got = {pt: st.get(fid, NOT_COMPARABLE) for pt, st in rob.status.items()}
        comp = [pt for pt, s in got.items() if s != NOT_COMPARABLE]
        ok = [pt for pt in comp if got[pt] == HOLDS]
        share = len(ok) / len(comp) if comp else float("nan")
        kind = ("not comparable" if not comp else "robust" if len(ok) == len(comp) else
                "never" if not ok else "fragile")
        knobs = {}
        for k, knob in enumerate(KNOBS):
            if knob in rob.depends.get(fid, ()):
                knobs[knob] = "cannot vary"
                continue
            if len(values[knob]) < 2:
                knobs[knob] = "not varied"
                continue
            shares = []
            for v in values[knob]:
                sel = [pt for pt in comp if pt[k] == v]
                if sel:
                    shares.append(sum(got[pt] == HOLDS for pt in sel) / len(sel))
            knobs[knob] = (min(shares), max(shares)) if shares else "not comparable"
        out[fid] = {"holds": len(ok), "comparable": len(comp), "points": len(got),
                    "share": share, "kind": kind, "knobs": knobs}
    return out
