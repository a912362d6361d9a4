"""The store's versioned schema, the same steps on SQLite and PostgreSQL.

Version 1: meta, objects, trials, retractions, plans, plan_items. Version 2: plan_state,
label_flags (the TUI's resume point and warnings). Version 3 (several stations, one writer
per store)::

    trials.uid       client-generated id of a label (UUID text, unique): a commit retried
                     after a dropped connection finds its row instead of adding a second one
    trials.station   the station that recorded the label ('' for imports and old rows)
    plan_items.lease_*   which station holds the item now (token, station, expiry on the
                     database's clock); taken with SELECT … FOR UPDATE SKIP LOCKED
    stations         one row per writer lease: on SQLite the single writer of the store,
                     on PostgreSQL one per station name; a heartbeat moves ``expires`` on;
                     host and pid let a start on the same host see that the holder died
    station_state    the resume point of each named station (plan_state stays the one of
                     the single-station store)

Version 4 (measured features)::

    trials.measured  the raw measurements of the trial's measured variables as JSON
                     ({"height": 61.5}; NULL when it has none), kept beside the codes so
                     cut points can be learned or changed later without losing a trial

A new store runs every step in order; an older one runs the steps it lacks when opened
writable. ``{id}``, ``{int}`` and ``{real}`` are the backend's column types.
"""

from __future__ import annotations

__all__ = ["STEPS", "STORE_VERSION", "statements"]

STORE_VERSION = 4

_V1 = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS objects (
    name TEXT PRIMARY KEY,
    features TEXT NOT NULL,
    created_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plans (
    id {id},
    created_at TEXT NOT NULL,
    seed {int} NOT NULL,
    settings TEXT NOT NULL,
    active INTEGER NOT NULL DEFAULT 1);
CREATE TABLE IF NOT EXISTS plan_items (
    id {id},
    plan {int} NOT NULL REFERENCES plans(id),
    position INTEGER NOT NULL,
    object TEXT NOT NULL,
    action TEXT NOT NULL,
    UNIQUE (plan, position));
CREATE TABLE IF NOT EXISTS trials (
    id {id},
    object TEXT NOT NULL DEFAULT '',
    codes TEXT NOT NULL,
    operator TEXT NOT NULL DEFAULT '',
    recorded_at TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT '',
    supersedes {int} REFERENCES trials(id),
    plan_item {int} REFERENCES plan_items(id));
CREATE TABLE IF NOT EXISTS retractions (
    id {id},
    trial {int} NOT NULL UNIQUE REFERENCES trials(id),
    reason TEXT NOT NULL DEFAULT '',
    operator TEXT NOT NULL DEFAULT '',
    retracted_at TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS trials_plan_item ON trials(plan_item);
"""

_V2 = """
CREATE TABLE IF NOT EXISTS plan_state (
    plan {int} PRIMARY KEY REFERENCES plans(id),
    state TEXT NOT NULL,
    updated_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS label_flags (
    trial {int} PRIMARY KEY REFERENCES trials(id),
    warning TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS trials_operator ON trials(operator, id);
"""

_V3 = """
ALTER TABLE trials ADD COLUMN uid TEXT;
ALTER TABLE trials ADD COLUMN station TEXT NOT NULL DEFAULT '';
CREATE UNIQUE INDEX IF NOT EXISTS trials_uid ON trials(uid);
ALTER TABLE plan_items ADD COLUMN lease_token TEXT;
ALTER TABLE plan_items ADD COLUMN lease_station TEXT;
ALTER TABLE plan_items ADD COLUMN lease_expires {real};
CREATE TABLE IF NOT EXISTS stations (
    name TEXT PRIMARY KEY,
    token TEXT NOT NULL,
    holder TEXT NOT NULL,
    since TEXT NOT NULL,
    heartbeat {real} NOT NULL,
    expires {real} NOT NULL,
    host TEXT NOT NULL DEFAULT '',
    pid INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS station_state (
    plan {int} NOT NULL REFERENCES plans(id),
    station TEXT NOT NULL,
    state TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (plan, station));
"""

_V4 = """
ALTER TABLE trials ADD COLUMN measured TEXT;
"""

#: version reached → its statements (run in order, each step in one transaction)
STEPS: dict[int, str] = {1: _V1, 2: _V2, 3: _V3, 4: _V4}


def statements(version: int, types: dict[str, str]) -> list[str]:
    """The statements of step ``version`` with the backend's column ``types``."""
    return [s.strip().format(**types) for s in STEPS[version].split(";") if s.strip()]
