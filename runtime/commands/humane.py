"""Words for people, shared by every command: build times, close names, network choices.

One rendering of a table's build time (``unrecorded`` for 0, ISO-8601 UTC otherwise), one
"did you mean" for a misspelt name, and one reading of ``--network`` (a name or a 1-based
index, as every other code on the command line). Standard library only.
"""

from __future__ import annotations

import datetime as _dt
import difflib
from typing import Sequence

__all__ = ["MISFIT_TEXT", "built_at_text", "close_names", "did_you_mean", "misfit_line",
           "network_from_arg", "next_text", "tie_note"]

# The one wording of the misfit flag (query, client, TUI): what it says and where to read more.
MISFIT_TEXT = ("this object's own trials with this action disagree with the network "
               "(see docs/method.md)")


def misfit_line(action: str | None = None) -> str:
    """The line printed beside a flagged entry's interval."""
    return f"MISFIT{f' ({action})' if action else ''}: {MISFIT_TEXT}"


def tie_note(others: Sequence[str] | None = None, *, all_tied: bool = False) -> str:
    """The one marking of a tie (query, client, demo, TUI): ``(tied with hook)`` when the
    other best actions are known, ``(tied with another action)`` when only the wire's TIE
    bit is (BEST, PEA, NEXT answers), ``(all actions tie: ALL)`` for the thesis's ALL, ``""``
    for no tie. A tie is an action within one fixed-point unit of the best (the runtime's
    ``best_actions``, the wire's TIE bit)."""
    if all_tied:
        return "(all actions tie: ALL)"
    if others is None:
        return "(tied with another action)"
    return f"(tied with {', '.join(others)})" if others else ""


def next_text(action: str, obj: str | None, mode: str, reason: str, gain_bits: float,
              score: int) -> str:
    """One line for a next-trial answer (NEXT / NEXT_SET; client and query)."""
    on = f" on {obj}" if obj else ""
    return (f"try {action}{on} ({mode}: {reason.replace('_', ' ')}), gain {gain_bits:.4f} bits, "
            f"score {score}")


def built_at_text(built_at: int | float | None) -> str:
    """``2026-12-15T18:32:13Z``, or ``unrecorded`` when the table records no time (0)."""
    if not built_at:
        return "unrecorded"
    try:
        when = _dt.datetime.fromtimestamp(int(built_at), _dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"unrecorded (bad value {built_at!r})"
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


def close_names(word: str, choices: Sequence[str], n: int = 3) -> list[str]:
    """Up to ``n`` of ``choices`` that look like ``word`` (case-insensitive)."""
    lower = {c.lower(): c for c in choices}
    hits = difflib.get_close_matches(word.lower(), list(lower), n=n, cutoff=0.6)
    return [lower[h] for h in hits]


def did_you_mean(word: str, choices: Sequence[str]) -> str:
    """``"did you mean 'dvd'?"`` (or two or three names), or ``""`` when nothing is close."""
    hits = close_names(word, choices)
    if not hits:
        return ""
    return "did you mean " + " or ".join(repr(h) for h in hits) + "?"


def network_from_arg(text: str | None, networks: Sequence[str]) -> int | None:
    """``--network``: a name or a 1-based index → the 0-based index (``None``: default).

    Raises :class:`~graspaff.runtime.errors.UnknownNetwork` naming what is allowed.
    """
    if text is None:
        return None
    t = text.strip()
    if t in networks:
        return list(networks).index(t)
    if t.isdigit() and 1 <= int(t) <= len(networks):
        return int(t) - 1
    from graspaff.runtime.errors import UnknownNetwork
    hint = did_you_mean(t, networks)
    allowed = (", ".join(networks) + f" or 1..{len(networks)}") + (f" ({hint})" if hint else "")
    raise UnknownNetwork("no such network", field="--network", value=text, allowed=allowed)
