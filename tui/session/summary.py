"""What a labelling session did, for the operator at quit: labels, undos, skips, the
announced trials left unlabelled, a note that was never used. Plain Python, no Textual."""

from __future__ import annotations

from dataclasses import dataclass, field

from graspaff.tui.session.records import TrialSpec

__all__ = ["Tally", "Unlabelled", "summary_lines"]


@dataclass(frozen=True)
class Unlabelled:
    """An announced trial the robot replaced by its next announcement before a label."""

    spec: TrialSpec
    text: str          # "dvd · large-precision/up-down"
    replaced_by: str   # the trial announced instead
    by_key: tuple = ()  # its TrialSpec.key


@dataclass
class Tally:
    """Counts of what this session wrote (trial ids in the order they were written)."""

    recorded: list[int] = field(default_factory=list)
    undone: list[int] = field(default_factory=list)
    skipped: int = 0
    note_dropped_at_quit: str = ""


def summary_lines(session) -> list[str]:
    """The session summary printed when the TUI ends."""
    t: Tally = session.tally
    rec = t.recorded
    ids = f" (#{rec[0]}–#{rec[-1]})" if len(rec) > 1 else (f" (#{rec[0]})" if rec else "")
    out = [f"session of {session.operator or '(no operator)'}: {len(rec)} label(s) "
           f"recorded{ids}, {len(t.undone)} undone, {t.skipped} not executed; "
           f"plan {session.progress.done}/{session.progress.planned}"]
    left = session.left_unlabelled
    if left:
        out.append(f"⚠ {len(left)} announced trial(s) left unlabelled (the robot announced "
                   f"the next one first):")
        out += [f"  {u.text} — replaced by {u.replaced_by} ({u.spec.reason})" for u in left]
    kept = getattr(session.station, "unlinked", None) or []
    if kept:
        out.append(f"⚠ {len(kept)} label(s) taken while the database was away were kept as "
                   f"extra trials, not linked to their plan item (another station labelled "
                   f"it first): " + ", ".join(map(repr, kept)))
    if t.note_dropped_at_quit:
        out.append(f"note \"{t.note_dropped_at_quit}\" was typed but no label took it: "
                   f"not saved")
    return out
