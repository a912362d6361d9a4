"""Structure learning facade: trials → network structure, as in thesis 2.2 and 4.3.

``learn_structure(data, method, ...)`` runs one of

* ``dp``     — exact DP (Koivisto 2006): posterior edge marginals under the order-modular
               prior and the MAP DAG (Silander & Myllymäki), :mod:`.dp`;
* ``dpmcmc`` — DP+MCMC (Eaton & Murphy 2007): edge frequencies of DAGs sampled under a
               uniform graph prior, proposals from the DP marginals; the chosen DAG is the
               best-scoring one visited, :mod:`.mcmc`;
* ``k2``     — K2 along the schema's node order, :mod:`.k2`;
* ``en``     — the engineered topology of the schema (thesis 4.3.3);

on one of the thesis's data treatments (4.3.1, 4.3.4): interventional (default: the
schema's intervened variables are left out of their own family counts), interventional
plus layering (``layering=True``: the schema's layer mask), or purely observational
(``observational=True``: no row counts as intervened).

Choices (written down where the thesis leaves them open):

* ESS = 10 by default for *structure* scores (:mod:`graspaff.compiler.settings`). On the
  bundled 758 simulated trials this sits on a knife edge: at ESS ≤ 8 DP finds only
  {rigidity, texture} (as K2), from 10 on the true parents (height, rigidity, texture,
  grasp); ``graspaff report``'s sensitivity section shows what every finding does across
  ESS 1–75.8. The parameter learner's ESS (10 % of the rows) is a separate setting.
* DP+MCMC runs several seeded chains until the between-chain spread of every edge
  frequency is below 0.01, bounded (:func:`~graspaff.compiler.learn.chains.run_chains`).
* ``max_parents`` default: the largest k ≤ n − 1 for which the number of families to score,
  Σ_i Σ_{j ≤ k} C(|allowed parents of i|, j), stays within :data:`FAMILY_BUDGET` (2¹⁶), and
  at least min(n − 1, 3). The 8-variable grasp schema gets 7 (no limit); 20 free variables
  get 3; the goal of a layered schema with 16 object features (18 candidate parents) gets 7. Give it explicitly to trade time for fan-in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.errors import GraspaffError
from graspaff.compiler.learn.chains import run_chains, worst_edge
from graspaff.compiler.learn.k2 import k2_search
from graspaff.compiler.learn.bdeu import build_family_table
from graspaff.compiler.learn.dp import exact_dp

__all__ = ["DEFAULT_ESS", "DP_MAX_VARS", "FAMILY_BUDGET", "METHODS", "StructureError",
           "StructureResult", "default_max_parents", "learn_structure"]

METHODS = ("dp", "dpmcmc", "k2", "en")
DEFAULT_ESS = DEFAULT_SETTINGS.structure_ess
FAMILY_BUDGET = 1 << 16  # families scored per learner: ~6 s at 758 rows; see max_parents above
# 2^n subsets × n nodes of float64 (α, best parents) must fit: 24 variables ≈ 3 GiB each.
# The one limit: exact_dp, structure learning and the build planner read it from here.
DP_MAX_VARS = 24
# DP+MCMC defaults: the shared learning settings' convergence rule (compiler/settings.py).
_MCMC_OPTIONS = {**DEFAULT_SETTINGS.mcmc_options(), "thin": 1, "global_fraction": 0.1, "eps": 1e-3}
# With ``samples`` given and no ``max_samples``, the bound is this many times ``samples``
# (the defaults' ratio would be 2^k for k doublings).
MCMC_DOUBLINGS_BOUND = max(1, DEFAULT_SETTINGS.mcmc_max_samples // DEFAULT_SETTINGS.mcmc_samples)


class StructureError(GraspaffError):
    """A structure-learning request that cannot be run as given (method, option, size)."""


@dataclass(frozen=True, eq=False)
class StructureResult:
    """A learned structure.

    Attributes:
        method: ``dp``, ``dpmcmc``, ``k2`` or ``en``.
        names: variable names in schema order.
        edges: ``(n, n)`` float, ``edges[j, i] = P(j → i)`` (0/1 adjacency for k2 and en).
        parents: the chosen DAG, per variable, sorted parent indices.
        settings: what was used (JSON-safe).
        samples: DP+MCMC only — distinct sampled DAGs with their counts, count descending
            (pooled over the chains).
        spread: DP+MCMC only — ``(n, n)`` between-chain spread of each edge frequency.
    """

    method: str
    names: tuple[str, ...]
    edges: np.ndarray
    parents: tuple[tuple[int, ...], ...]
    settings: dict = field(default_factory=dict)
    samples: list | None = None
    spread: np.ndarray | None = None

    def parent_names(self) -> dict[str, tuple[str, ...]]:
        """The chosen DAG as child name → parent names."""
        return {self.names[i]: tuple(self.names[j] for j in pa) for i, pa in enumerate(self.parents)}

    def to_json(self) -> dict:
        """JSON-safe dict: ``method``, ``vars``, ``edges`` (``edges[j][i]`` = P(j → i)),
        ``dag`` (per variable in ``vars`` order, the list of its parents' names),
        ``settings`` and, for dpmcmc, ``samples`` (``[{"dag": ..., "count": ...}]``) and
        ``spread`` (between-chain spread of each edge frequency, same layout as ``edges``)."""
        def dag(parents):
            return [[self.names[j] for j in pa] for pa in parents]
        settings = dict(self.settings)
        if settings.get("worst_edge") is not None:   # by name: [3, 2] said nothing to a person
            j, i = settings["worst_edge"]
            settings["worst_edge"] = [self.names[j], self.names[i]]
        out = {"method": self.method, "vars": list(self.names),
               "edges": [[float(x) for x in row] for row in self.edges],
               "dag": dag(self.parents), "settings": settings}
        if self.samples is not None:
            out["samples"] = [{"dag": dag(p), "count": int(c)} for p, c in self.samples]
        if self.spread is not None:
            out["spread"] = [[float(x) for x in row] for row in self.spread]
        return out


def default_max_parents(allowed: np.ndarray, budget: int = FAMILY_BUDGET) -> int:
    """The fan-in rule of the module docstring for an ``(n, n)`` edge mask."""
    allowed = np.asarray(allowed, dtype=bool)
    n = allowed.shape[0]
    m = allowed.sum(axis=0)
    best = min(n - 1, 3)
    for k in range(n):
        count = sum(sum(math.comb(int(a), j) for j in range(min(k, int(a)) + 1)) for a in m)
        if count > budget:
            break
        best = max(best, k)
    return max(0, min(best, n - 1))


def _treatment(layering: bool, observational: bool) -> str:
    base = "observational" if observational else "interventional"
    return base + ("+layering" if layering else "")


def learn_structure(data: Dataset, method: str, *, layering: bool = False,
                    observational: bool = False, ess: float = DEFAULT_ESS,
                    max_parents: int | None = None, seed: int = 0, progress=None,
                    **method_options) -> StructureResult:
    """Learn a structure from ``data`` (see the module docstring for methods and treatments).

    Args:
        data: the trials.
        method: one of :data:`METHODS`.
        layering: restrict edges by the schema's layers (``schema.allowed_edges(True)``).
        observational: ignore the interventions (thesis 4.3.4).
        ess: BDeu equivalent sample size of the structure score (> 0).
        max_parents: fan-in bound; default :func:`default_max_parents`.
        seed: DP+MCMC seed.
        progress: optional ``callable(stage, done, total)``; stages ``scores``, ``dp``, ``mcmc``.
        **method_options: dpmcmc — ``chains`` (4), ``samples`` (5000 per chain, first
            round), ``max_samples`` (the settings' bound; with ``samples`` given and no
            ``max_samples``, :data:`MCMC_DOUBLINGS_BOUND` × ``samples``), ``budget``
            (seconds, a wall-clock bound; default none), ``on_round`` (called after each
            round with round, samples per chain, spread, distance from the exact marginals),
            ``tol`` (0.01: sample until the
            between-chain spread of every edge frequency is below it; 0: exactly
            ``samples``), ``burn_in`` (500), ``thin`` (1), ``global_fraction`` (0.1),
            ``eps`` (1e-3, clipping of proposal probabilities) — see
            :func:`~graspaff.compiler.learn.chains.run_chains`;
            k2 — ``order`` (variable names; default ``schema.k2_node_order()``).
    """
    if method not in METHODS:
        raise StructureError(f"unknown structure method {method!r}; allowed: {', '.join(METHODS)}")
    if not (isinstance(ess, (int, float)) and math.isfinite(ess) and ess > 0):
        raise StructureError(f"the equivalent sample size must be a positive number (got {ess!r})")
    allowed_opts = {"dpmcmc": set(_MCMC_OPTIONS) | {"budget", "on_round"}, "k2": {"order"}}.get(method, set())
    unknown = set(method_options) - allowed_opts
    if unknown:
        raise StructureError(f"unknown option {sorted(unknown)[0]!r} for method {method!r}; "
                             f"allowed: {', '.join(sorted(allowed_opts)) or 'none'}")
    schema = data.schema
    n = schema.n
    d = data.observational() if observational else data
    allowed = np.array(schema.allowed_edges(layering), dtype=bool)
    if max_parents is None:
        max_parents = default_max_parents(allowed)
    if not isinstance(max_parents, (int, np.integer)) or max_parents < 0:
        raise StructureError(f"max parents must be a whole number ≥ 0 (got {max_parents!r})")
    max_parents = int(min(max_parents, n - 1))
    settings = {"method": method, "treatment": _treatment(layering, observational),
                "layering": bool(layering), "observational": bool(observational),
                "ess": float(ess), "max_parents": max_parents, "rows": d.n_rows,
                "schema": schema.name}

    if method == "en":
        eng = schema.engineered_parents()
        parents = [()] * n
        for child, pas in eng.items():
            parents[schema.index(child)] = tuple(sorted(schema.index(p) for p in pas))
        return _adjacency_result(method, schema.names, tuple(parents), settings)

    if method == "k2":
        names = method_options.get("order") or schema.k2_node_order()
        if sorted(names) != sorted(schema.names):
            raise StructureError(f"the K2 order must name every variable once (got {list(names)}); "
                                 f"variables: {', '.join(schema.names)}")
        order = [schema.index(v) for v in names]
        parents, score = k2_search(d.values, d.intervened, schema.cards, order, ess=ess,
                                   max_parents=max_parents, allowed=allowed)
        settings.update(node_order=[schema.names[i] for i in order], log_score=score)
        return _adjacency_result(method, schema.names, parents, settings)

    if n > DP_MAX_VARS:
        raise StructureError(f"exact DP holds at most {DP_MAX_VARS} variables; the schema has {n} "
                             f"(use k2, or fewer variables)")
    try:
        table, dp = _scored_dp(d, ess, max_parents, allowed, progress)
    except ValueError as exc:  # e.g. a family with more configurations than can be indexed
        raise StructureError(f"{method}: {exc} (lower --max-parents)") from None
    settings.update(families=table.n_families, prior="order-modular",
                    log_evidence=dp.log_evidence, map_log_score=dp.map_score)
    if method == "dp":
        return StructureResult(method, schema.names, dp.edges, dp.map_parents, settings)

    opts = {**_MCMC_OPTIONS, **method_options}
    if "samples" in method_options and "max_samples" not in method_options:
        # test-sized settings are honoured: the bound follows the first round as the
        # defaults do (5 doublings), not the default 160 000 per chain
        opts["max_samples"] = int(opts["samples"]) * MCMC_DOUBLINGS_BOUND
    opts["max_samples"] = max(int(opts["max_samples"]), int(opts["samples"]))
    budget, on_round = opts.pop("budget", None), opts.pop("on_round", None)
    try:
        mc = run_chains(table.lookup(), allowed, max_parents, dp.edges, seed=int(seed),
                        init=dp.map_parents, progress=progress, budget=budget,
                        on_round=on_round, **opts)
    except ValueError as exc:
        raise StructureError(f"dpmcmc: {exc}") from None
    worst = worst_edge(mc.spread, allowed)
    dp_diff = np.where(allowed & ~np.eye(n, dtype=bool), np.abs(mc.edges - dp.edges), 0.0)
    settings.update(prior="uniform", seed=int(seed), **opts, best_log_score=mc.best_score,
                    distinct_dags=len(mc.samples), moves=mc.stats,
                    samples_per_chain=mc.samples_per_chain, converged=mc.converged,
                    bound_hit=(not mc.converged) and opts["tol"] > 0,
                    stopped_by=mc.stopped_by, starts=list(mc.starts),
                    max_spread=float(mc.spread.max()) if mc.spread.size else 0.0,
                    worst_edge=None if worst is None else list(worst),
                    exact_max_error=(None if mc.exact is None else
                                     float(np.abs(mc.edges - mc.exact).max(initial=0.0))),
                    dp_max_difference=float(dp_diff.max(initial=0.0)),
                    rounds=[[int(a), float(b), None if c is None else float(c)]
                            for a, b, c in mc.rounds])
    if budget is not None:
        settings["budget_seconds"] = float(budget)
    return StructureResult(method, schema.names, mc.edges, mc.best_parents, settings,
                           mc.samples, spread=mc.spread)


# The last (family table, exact DP) pair: `graspaff build` learns dp and dpmcmc (and bma)
# from the same data and settings, and both start from the same scores and DP — at 19
# variables that is ~5 s each. One entry, keyed by everything the pair depends on.
_DP_CACHE: dict[tuple, tuple] = {}


def _scored_dp(d, ess, max_parents, allowed, progress):
    key = (d.sha256(), float(ess), int(max_parents), np.asarray(allowed, dtype=bool).tobytes())
    hit = _DP_CACHE.get(key)
    if hit is not None:
        return hit
    table = build_family_table(d.values, d.intervened, d.schema.cards, ess=ess,
                               max_parents=max_parents, allowed=allowed, progress=progress)
    dp = exact_dp(table, progress=progress)
    _DP_CACHE.clear()
    _DP_CACHE[key] = (table, dp)
    return table, dp


def _adjacency_result(method, names, parents, settings) -> StructureResult:
    n = len(names)
    edges = np.zeros((n, n))
    for i, pa in enumerate(parents):
        edges[list(pa), i] = 1.0
    return StructureResult(method, tuple(names), edges, tuple(parents), settings)
