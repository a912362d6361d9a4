"""Small value types and SQL fragments shared by the store's modules."""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass

from graspaff.trials import Trial

__all__ = ["ImportResult", "LabelRecord", "Lease", "StationInfo", "utc_now"]


@dataclass(frozen=True)
class LabelRecord:
    """One trial row with what the TUI needs around it (see :meth:`TrialStore.record`)."""

    trial: Trial
    plan_item: int | None
    supersedes: int | None
    retracted: bool
    warning: str | None


@dataclass(frozen=True)
class ImportResult:
    """What :meth:`TrialStore.import_trials` did: trials added, trials already present."""

    new: int
    present: int

    def __str__(self) -> str:
        return f"{self.present} already present, {self.new} new"


@dataclass(frozen=True)
class Lease:
    """A writer lease (see :meth:`TrialStore.claim`): ``key`` is the row in ``stations``
    (``*`` for the single writer of a SQLite store, else the station's name)."""

    key: str
    station: str
    token: str
    holder: str
    since: str


@dataclass(frozen=True)
class StationInfo:
    """One station of an experiment, as :meth:`TrialStore.stations_overview` reads it."""

    station: str
    holder: str
    since: str
    alive: bool
    item: int | None      # the plan item it holds now
    labels: int           # its effective labels of the plan


def utc_now() -> str:
    """ISO-8601 UTC timestamp with microseconds (sorts as text)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")


# "effective" as a correlated NOT EXISTS (walks the id index backwards).
EFFECTIVE = "NOT EXISTS (SELECT 1 FROM retractions r WHERE r.trial = t.id)"
RECORD_SQL = ("SELECT t.id, t.object, t.codes, t.operator, t.recorded_at, t.note, t.plan_item, "
              "t.supersedes, EXISTS (SELECT 1 FROM retractions r WHERE r.trial = t.id), {flag} "
              "FROM trials t ")
