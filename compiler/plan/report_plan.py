"""The plan of ``graspaff report``: its structure searches, its dense views and its
leave-one-object-out folds, estimated before anything is learned.

The report's tables and its evaluation read answers over the *whole* extended space (dense
views, :data:`~graspaff.compiler.infer.inference.MAX_DENSE_CELLS`), once per network and
fold, and the sensitivity section learns DP and K2 again at every structure ESS of its grid
(and, for the re-learn protocol, in every fold). :func:`plan_report` turns those counts into
stages (:mod:`.costs`) and :meth:`~graspaff.compiler.plan.planner.BuildPlan.refusal` into the
one line ``graspaff report`` refuses with; a dense view beyond the limit is a hard limit.
"""

from __future__ import annotations

from graspaff.compiler.plan import costs
from graspaff.compiler.plan.costs import Cost
from graspaff.compiler.plan.planner import (DEFAULT_MAX_MEMORY, BuildPlan, Stage, plan_build)

__all__ = ["REPORT_NETWORKS", "plan_report"]

REPORT_NETWORKS = ("dp", "dpmcmc", "k2", "en", "bma")
_DENSE_S_PER_CELL = 0.05e-6          # one dense view, per cell, after its compact answer


def plan_report(schema, n_rows: int, n_folds: int, *, grid: int = 8,
                layering: bool = True, mcmc: dict | None = None, rows_per_node=None,
                max_bytes: int = DEFAULT_MAX_MEMORY, max_seconds: float = float("inf")) -> BuildPlan:
    """Stages of a report over ``n_folds`` held-out objects with a sensitivity grid of
    ``grid`` structure ESS values (0: no sensitivity section)."""
    from graspaff.compiler.infer.inference import MAX_DENSE_CELLS
    base = plan_build(schema, REPORT_NETWORKS, n_rows, rows_per_node=rows_per_node,
                      layering=layering, mcmc=mcmc, mcmc_max_given=True, intervals=False,
                      max_bytes=max_bytes, max_seconds=max_seconds)
    stages = [s for s in base.stages if s.name in ("table format", "structure scores", "exact DP",
                                                   "DP+MCMC", "structure search", "parameters")]
    obs = plan_build(schema, ("dp",), n_rows, rows_per_node=[n_rows] * schema.n, layering=False,
                     intervals=False, max_bytes=max_bytes, max_seconds=max_seconds)
    for s in obs.stages:
        if s.name in ("structure scores", "exact DP"):
            stages.append(Stage(("dp observational",), s.name, s.cost, s.detail, s.problem, s.fix))
    ext = 1
    for v in list(schema.object_vars) + list(schema.action_vars):
        ext *= schema.cards[v] + 1
    r = schema.cards[schema.goal_index]
    cells = ext * (r + 1)
    per_view = Cost(cells * _DENSE_S_PER_CELL, cells * 8 * 3)
    views = Stage(REPORT_NETWORKS, "dense views",
                  Cost(per_view.seconds * len(REPORT_NETWORKS) * (n_folds + 1), per_view.bytes),
                  f"{ext:,} extended points × {r} states per network, "
                  f"{len(REPORT_NETWORKS)} networks × {n_folds + 1} fits")
    if ext * r > MAX_DENSE_CELLS:
        views.problem = (f"a dense view of {ext * r:,} cells (limit {MAX_DENSE_CELLS:,}): the "
                         f"report's tables are over the whole extended space")
        views.fix = "fewer object features or states (graspaff build works over the compact axes)"
    stages.append(views)
    if grid:
        learn = sum((s.cost for s in base.stages if s.name in ("structure scores", "exact DP",
                                                               "structure search")), Cost(0.0, 0))
        times = grid * (1 + n_folds)      # both protocols run: once, and re-learned per fold
        stages.append(Stage(("dp", "k2", "en"), "sensitivity",
                            Cost(learn.seconds * times + per_view.seconds * 3 * grid * 2 * n_folds,
                                 max(learn.bytes, per_view.bytes)),
                            f"{grid} structure ESS values × (all data + {n_folds} folds re-learned)",
                            fix="--ess-grid none (no sensitivity section)"))
    return BuildPlan(stages, int(max_bytes), float(max_seconds), REPORT_NETWORKS, None,
                     ["the report learns with the build's settings; figures add ~10 s"])
