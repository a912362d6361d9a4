"""The build planner: every stage's cost known before any network is learned
(:mod:`.planner`), from per-stage cost models (:mod:`.costs`)."""

from graspaff.compiler.plan.planner import (DEFAULT_MAX_MEMORY, DEFAULT_MAX_SECONDS, BuildPlan,
                                            Stage, plan_build, plan_network)

__all__ = ["DEFAULT_MAX_MEMORY", "DEFAULT_MAX_SECONDS", "BuildPlan", "Stage", "plan_build",
           "plan_network"]
