"""The plan of ``graspaff report``: its structure searches, its answers per fold and the
sections it runs or leaves out, estimated before anything is learned.

The report learns the networks ``graspaff build`` would (``--networks``, the same default
and the same hard limits: where build refuses a network, the report refuses it with the
same line and advice), then reads their answers over the *compact* axes
(:class:`~graspaff.compiler.infer.inference.Compact`, as build computes them) at the points
it reports — the catalog objects and the held-out objects — never over the whole extended
space. Per network that is one compact answer for all data and one per leave-one-object-out
fold. The sensitivity section learns DP and K2 again at every structure ESS of its grid (all
data and every fold), the robustness section at every point of its grid; both compare DP,
EN and K2 and are left out, with a line that says so, when one of them is not evaluated.
Figure 13b's all-observational DP is left out (with a line) where its exact DP does not fit.
:meth:`~graspaff.compiler.plan.planner.BuildPlan.refusal` gives the one line ``graspaff
report`` refuses with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from graspaff.compiler.plan import costs
from graspaff.compiler.plan.costs import Cost
from graspaff.compiler.plan.planner import (BuildPlan, DEFAULT_MAX_MEMORY, Stage, _answer_stages,
                                            fmt_bytes, plan_build)

__all__ = ["REPORT_NETWORKS", "ReportPlan", "missing_text", "plan_report"]

REPORT_NETWORKS = ("dp", "dpmcmc", "k2", "en", "bma")   # build's default --networks
_KEEP = ("table format", "structure scores", "exact DP", "DP+MCMC", "structure search",
         "parameters")
_FIT_S_PER_FOLD = 0.02              # re-fitting one network's CPTs on a fold's trials
# The BIF/XMLBIF files go through pgmpy: importing it after numpy, scipy and the compiler
# (the planner's base) takes ~1.5 s CPU and adds ~80 MiB of RSS (measured: 98 -> 178 MiB;
# 161 MiB from a bare compiler import, part of it scipy's); per network file a few ms.
_BIF_IMPORT = Cost(1.5, 80 << 20)
_BIF_S_PER_NETWORK = 0.05


@dataclass
class ReportPlan(BuildPlan):
    """A :class:`BuildPlan` and what the report will leave out (``skipped``: one line each)
    and whether it learns Figure 13b's observational DP."""

    skipped: list = field(default_factory=list)
    observational: bool = False
    sensitivity: bool = False
    robustness: bool = False
    why_missing: dict = field(default_factory=dict)   # network -> the stage that does not fit
    build_stages: list = field(default_factory=list)  # the stages build would also plan

    def refusal(self, command: str = "report") -> str | None:
        """Build's own line first (the stages both learn: so where build refuses a network,
        the report refuses it with the same words and advice), then the report's stages."""
        same = BuildPlan(self.build_stages, self.max_bytes, float("inf"), self.networks)
        return same.refusal(command) or super().refusal(command)

    def lines(self) -> list[str]:
        return super().lines() + [f"  left out: {s}" for s in self.skipped]


def _learning(stages) -> Cost:
    return sum((s.cost for s in stages if s.name in ("structure scores", "exact DP",
                                                      "structure search")), Cost(0.0, 0))


def plan_report(schema, n_rows: int, n_folds: int, *, networks=REPORT_NETWORKS, grid: int = 8,
                robustness_points: int = 0, robustness_learns: int = 0, figures: bool = True,
                relearn: bool = False, layering: bool = True, mcmc: dict | None = None,
                rows_per_node=None, max_bytes: int = DEFAULT_MAX_MEMORY,
                max_seconds: float = float("inf")) -> ReportPlan:
    """Stages of a report of ``networks`` over ``n_folds`` held-out objects with a
    sensitivity grid of ``grid`` structure ESS values (0: none) and a robustness grid of
    ``robustness_points`` points needing ``robustness_learns`` structure searches of DP and
    K2 (0: none)."""
    networks = tuple(networks)
    base = plan_build(schema, networks, n_rows, rows_per_node=rows_per_node, layering=layering,
                      mcmc=mcmc, mcmc_max_given=True, intervals=False, max_bytes=max_bytes,
                      max_seconds=max_seconds)
    stages = [s for s in base.stages if s.name in _KEEP
              or (s.networks == ("en",) and s.name == "answers")]
    skipped: list[str] = []
    # one compact answer per network for all data and per fold (EN's from its known
    # structure, the learned ones' from the planner's guess until they are learned)
    n = schema.n
    objs = sorted(schema.object_vars, key=lambda v: -schema.cards[v])[:2]
    guess = [()] * n
    guess[schema.goal_index] = tuple(sorted(list(objs) + list(schema.action_vars)))
    learned = [x for x in networks if x != "en"]
    per_fit = Cost(0.0, 0)
    if learned:
        one = _answer_stages("x", schema, guess, intervals=False, draws=0, after_learning=True)[0]
        per_fit = Cost(one.cost.seconds * len(learned), one.cost.bytes)
    en = [s for s in stages if s.networks == ("en",) and s.name == "answers"]
    if en and not en[0].problem:
        per_fit = Cost(per_fit.seconds + en[0].cost.seconds, max(per_fit.bytes, en[0].cost.bytes))
    fits = n_folds + 1
    cv = Stage(networks, "answers at the reported points",
               Cost(per_fit.seconds * fits + _FIT_S_PER_FOLD * len(networks) * n_folds,
                    per_fit.bytes),
               f"compact answers of {len(networks)} networks × {fits} fits (all data + "
               f"{n_folds} folds), read at the catalog and held-out points only")
    stages.append(cv)
    stages.append(Stage(networks, "network files (BIF, XMLBIF)",
                        Cost(_BIF_IMPORT.seconds + _BIF_S_PER_NETWORK * len(networks),
                             _BIF_IMPORT.bytes), "through pgmpy (imported for them)"))
    learn = _learning(base.stages)
    if relearn:
        stages.append(Stage(networks, "structures re-learned per fold",
                            Cost(learn.seconds * n_folds, learn.bytes), f"{n_folds} folds",
                            fix="leave out --relearn"))
    obs = plan_build(schema, ("dp",), n_rows, rows_per_node=[n_rows] * n, layering=False,
                     intervals=False, max_bytes=max_bytes, max_seconds=max_seconds)
    observational = False
    if figures and "dp" in networks:
        obs_st = [s for s in obs.stages if s.name in ("structure scores", "exact DP")]
        big = [s for s in obs_st if s.problem
               or costs.BASE_BYTES + s.cost.bytes > max_bytes]
        if big:
            skipped.append(f"Figure 13b (the all-observational DP): {big[0].name} "
                           f"{big[0].problem or '~' + _mib(costs.BASE_BYTES + big[0].cost.bytes)}; "
                           f"fewer object features bring it back")
        else:
            observational = True
            stages += [Stage(("dp observational",), s.name, s.cost, s.detail) for s in obs_st]
    three = ("dp", "en", "k2")
    lacking = [x for x in three if x not in networks]
    why = _why_missing(schema, lacking, n_rows, rows_per_node, layering, max_bytes)
    sens = rob = False
    for label, count, learns in (("sensitivity", grid, grid * (1 + n_folds)),
                                 ("robustness", robustness_points, robustness_learns)):
        if not count:
            continue
        if lacking:
            skipped.append(f"{label}: {missing_text(lacking, why)}")
            continue
        dk = _learning(plan_build(schema, ("dp", "k2"), n_rows, rows_per_node=rows_per_node,
                                  layering=layering, intervals=False).stages)
        three_fit = Cost(per_fit.seconds * 3 / max(1, len(networks)), per_fit.bytes)
        points = count * 2 if label == "sensitivity" else count
        stages.append(Stage(("dp", "k2", "en"), label,
                            Cost(dk.seconds * learns + three_fit.seconds * fits * points,
                                 max(dk.bytes, three_fit.bytes)),
                            f"{learns} structure searches of DP and K2, {points} evaluations",
                            fix=("--ess-grid none (no sensitivity section)" if label == "sensitivity"
                                 else "--replicates 0 or --no-robustness")))
        sens = sens or label == "sensitivity"
        rob = rob or label == "robustness"
    notes = ["the report learns with the build's settings"
             + ("; figures add ~10 s" if figures else "")]
    return ReportPlan(stages, int(max_bytes), float(max_seconds), networks, None, notes,
                      skipped=skipped, observational=observational, sensitivity=sens,
                      robustness=rob, why_missing=why,
                      build_stages=[s for s in base.stages if s.name in _KEEP or
                                    (s.networks == ("en",) and s.name == "answers")])


def _why_missing(schema, lacking, n_rows, rows_per_node, layering, max_bytes) -> dict:
    """For each network of ``lacking`` that would not fit on its own: the stage and the
    estimate that break the limit (so the skip line can name the size)."""
    out = {}
    for x in lacking:
        alone = plan_build(schema, (x,), n_rows, rows_per_node=rows_per_node, layering=layering,
                           intervals=False, max_bytes=max_bytes, max_seconds=float("inf"))
        alone.refusal()                     # marks every stage over the memory limit
        bad = [s for s in alone.stages if s.problem]
        if bad:
            out[x] = f"{bad[0].name}: {bad[0].problem}"
    return out


def missing_text(lacking, why: dict) -> str:
    """Why a section comparing DP, EN and K2 is left out, and what brings it back."""
    named = ", ".join(x.upper() if x != "en" else "EN" for x in lacking)
    sizes = "; ".join(f"{x.upper()} does not fit at this size ({why[x]})" for x in lacking if x in why)
    back = ("fewer object features or states, then --networks with dp, en, k2, bring it back"
            if sizes else "--networks with dp, en, k2 brings it back")
    return (f"it compares DP, EN and K2 and {named} is not evaluated"
            + (f"; {sizes}" if sizes else "") + f"; {back}")


def _mib(b: float) -> str:
    return fmt_bytes(b)
