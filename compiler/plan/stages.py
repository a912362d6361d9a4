"""A build's plan as data: its stages (what each costs, what breaks a limit), the limits,
and the one-line refusal (:meth:`BuildPlan.refusal`); :mod:`.planner` fills it in."""

from __future__ import annotations

from dataclasses import dataclass, field

from graspaff.compiler.plan import costs
from graspaff.compiler.plan.costs import Cost

__all__ = ["BuildPlan", "Stage", "fmt_bytes"]


def fmt_bytes(b: float) -> str:
    if b >= 1 << 30:
        return f"{b / 2**30:,.2f} GiB"
    return f"{b / 2**20:,.0f} MiB"


def _fmt_s(s: float) -> str:
    return f"{s:,.0f} s" if s >= 10 else f"{s:.1f} s"


@dataclass
class Stage:
    """One stage: who it is for, what it does, what it costs; ``problem`` if it cannot run."""

    networks: tuple[str, ...]
    name: str
    cost: Cost
    detail: str = ""
    problem: str = ""          # a hard limit broken: "<estimate> (limit <limit>)"
    fix: str = ""              # what to change
    after_learning: bool = False
    worst: Cost | None = None  # when the cost depends on the run (DP+MCMC's doublings)

    def line(self) -> str:
        who = ", ".join(self.networks)
        extra = f" — {self.detail}" if self.detail else ""
        return (f"  {who}: {self.name}: ~{_fmt_s(self.cost.seconds)}, "
                f"~{fmt_bytes(self.cost.bytes)}{extra}")


@dataclass
class BuildPlan:
    """The stages of one build, the limits and the DP+MCMC bound chosen."""

    stages: list[Stage]
    max_bytes: int
    max_seconds: float
    networks: tuple[str, ...]
    mcmc_max_samples: int | None = None
    notes: list[str] = field(default_factory=list)
    interval_bootstrap: int | None = None   # the resamples the intervals average over
    bootstrap_note: str = ""                # why fewer than the default, when so

    @property
    def seconds(self) -> float:
        return costs.BASE_SECONDS + sum(s.cost.seconds for s in self.stages)

    @property
    def worst_seconds(self) -> float:
        """The time if every bounded stage runs to its bound (what the limit is checked on)."""
        return costs.BASE_SECONDS + sum((s.worst or s.cost).seconds for s in self.stages)

    @property
    def peak_bytes(self) -> int:
        return costs.BASE_BYTES + max((s.cost.bytes for s in self.stages), default=0)

    def lines(self) -> list[str]:
        """The plan as printed by ``--plan`` and at the start of progress."""
        if self.max_seconds == float("inf"):
            limits = f"limit {fmt_bytes(self.max_bytes)}, --max-memory"
        else:
            limits = (f"limits {_fmt_s(self.max_seconds)}, {fmt_bytes(self.max_bytes)}; "
                      f"--max-time, --max-memory")
        worst = (f", at most ~{_fmt_s(self.worst_seconds)}"
                 if self.worst_seconds > self.seconds * 1.05 else "")
        out = [f"plan: ~{_fmt_s(self.seconds)}{worst}, peak ~{fmt_bytes(self.peak_bytes)} ({limits})"]
        out += [s.line() for s in self.stages]
        out += [f"  {n}" for n in self.notes]
        return out

    def refusal(self, command: str = "build") -> str | None:
        """One line naming what is too big and what to change, or ``None`` if the plan fits.

        Hard limits first (the table format, the DP, the factor limit), then any stage whose
        memory alone breaks ``max_bytes``, then — only if nothing else is wrong — the total
        time, blamed on the largest stages until the rest would fit."""
        for s in self.stages:
            if not s.problem and costs.BASE_BYTES + s.cost.bytes > self.max_bytes:
                s.problem = (f"~{fmt_bytes(costs.BASE_BYTES + s.cost.bytes)} "
                             f"(limit {fmt_bytes(self.max_bytes)}, --max-memory)")
        bad = [s for s in self.stages if s.problem]
        if not bad and self.worst_seconds > self.max_seconds:
            total = self.worst_seconds
            for s in sorted(self.stages, key=lambda s: -(s.worst or s.cost).seconds):
                sec = (s.worst or s.cost).seconds
                s.problem = (f"~{_fmt_s(sec)} of a ~{_fmt_s(self.worst_seconds)} build "
                             f"(limit {_fmt_s(self.max_seconds)}, --max-time)")
                bad.append(s)
                total -= sec
                if total <= self.max_seconds:
                    break
        if not bad:
            return None
        first: dict[tuple, Stage] = {}
        for s in bad:                                   # one problem per network group
            first.setdefault(s.networks, s)
        bad = list(first.values())
        parts = [f"network {', '.join(s.networks)}, stage {s.name}: {s.problem}" for s in bad]
        fixes = list(dict.fromkeys(s.fix for s in bad if s.fix))
        drop = {n for s in bad for n in s.networks}
        keep = [n for n in self.networks if n not in drop and not (n == "bma" and "dpmcmc" in drop)]
        if keep and drop:
            nets = f"--networks {','.join(keep)}"
            if "dp" in drop:
                nets += f" --default {keep[0]}"
            fixes.append(f"drop {', '.join(n for n in self.networks if n in drop)} ({nets})")
        return (f"{command} refused before learning: " + "; ".join(parts)
                + ("; to fit: " + ", or ".join(fixes) if fixes else ""))
