"""One readable line for an answer (the CLI client's and the demo's output).

Words for people, so it sits with the commands (the transports only move bytes and hand back
:class:`~graspaff.runtime.protocol.answer.Answer` objects).
"""

from __future__ import annotations

from graspaff.runtime.commands.humane import built_at_text, misfit_line, next_text, tie_note
from graspaff.runtime.protocol.answer import Answer
from graspaff.runtime.protocol.codec import (
    MISFIT, NEXT_MODES, NEXT_REASONS, PROB_MAX, BestActionResponse, ErrorResponse, InfoIdentity,
    InfoResponse, IntervalResponse, Layout, NextRequest, NextResponse, NextSetRequest, PdaFrame,
    PeaResponse, StabilityResponse, Status)

__all__ = ["describe_answer"]


def _flag_text(bits: int, *, interval: bool = False) -> str:
    """The status flags in words; on an interval answer bit 2 is MISFIT, not TIE."""
    names = [n for f, n in ((Status.NOVEL, "novel: no trial here"), (Status.MARGINAL, "marginal"),
                            ((MISFIT, misfit_line()) if interval else (0, ""))) if f and bits & f]
    tie = "" if interval or not bits & Status.TIE else "  " + tie_note()
    return (f"  ({', '.join(names)})" if names else "") + tie


def describe_answer(answer: Answer, layout: Layout) -> str:
    """One readable line for an answer (the CLI client's and the demo's output)."""
    first = answer.responses[0]
    if isinstance(first, NextResponse):
        obj = (layout.catalog[first.object_id][0]
               if first.object_id is not None and first.object_id < len(layout.catalog) else None)
        return next_text(layout.action_name(first.action), obj, NEXT_MODES[first.mode],
                         dict(NEXT_REASONS).get(first.reason, str(first.reason)),
                         first.gain_bits, first.score) + _flag_text(first.status)
    if isinstance(first, IntervalResponse):
        return (f"credible interval {first.lo / PROB_MAX:.4f}..{first.hi / PROB_MAX:.4f}, "
                f"support {first.support}" + _flag_text(first.status, interval=True))
    if isinstance(first, ErrorResponse):
        if first.code.name == "UNKNOWN_NETWORK":   # people count networks from 1
            return f"refused: UNKNOWN_NETWORK network {first.value + 1} (1-based)"
        where = f" field {first.field} value {first.value}" if first.field != 255 else ""
        if (first.code.name == "UNKNOWN_MESSAGE"
                and isinstance(answer.request, (NextRequest, NextSetRequest))):
            where += (" (the server's table stores no next-trial choice: build it without "
                      "--no-next-trial)")
        return f"refused: {first.code.name}{where}"
    if isinstance(first, StabilityResponse):
        scale = (1 << layout.prob_bits) - 1
        parts = "  ".join(f"{s} {v / scale:.4f}" for s, v in zip(layout.goal_states, first.probs))
        return parts + _flag_text(first.status)
    if isinstance(first, PdaFrame):
        vals = answer.pda
        best = max(vals)
        parts = "  ".join(f"{layout.action_name(a)} {v:.3f}{'*' if v >= best - 1.5 / PROB_MAX else ''}"
                          for a, v in enumerate(vals))
        return parts + _flag_text(first.flags)
    if isinstance(first, (PeaResponse, BestActionResponse)):
        return f"{layout.action_name(first.action)}  p={first.p:.4f}" + _flag_text(first.status)
    if isinstance(first, (InfoResponse, InfoIdentity)):
        info, ident = answer.info, answer.identity
        parts = []
        if info is not None:
            parts.append(f"table format {info.format_version}, {info.n_networks} network(s) "
                         f"(default network {info.default_network + 1}, 1-based), build time "
                         f"{built_at_text(info.built_at)}")
        if ident is not None:
            flags = [n for f, n in ((1, "intervals"), (2, "in-process only")) if ident.flags & f]
            parts.append(f"schema sha256 {ident.schema_hex}…, table sha256 {ident.table_hex}…"
                         + (f" ({', '.join(flags)})" if flags else ""))
        return "; ".join(parts)
    return "acknowledged"
