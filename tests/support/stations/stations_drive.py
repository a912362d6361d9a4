"""Stations and an importer as processes against one PostgreSQL store, for the fault tests
and the benchmark. Each process appends to its log: ``try UID`` before a label, ``ack UID``
once the session returned it (recorded or journaled), so a checker knows exactly which labels
were acknowledged.

    python stations_drive.py station URL NAME JOURNAL LOG [PAUSE]
    python stations_drive.py importer URL CSV LOG   (the file, three times)
"""

from __future__ import annotations

import os
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))


def _log(f, line: str) -> None:
    f.write(line + "\n")
    f.flush()
    os.fsync(f.fileno())


def _retry(fn, deadline: float = 120.0):
    from graspaff.errors import StoreUnavailable
    t0 = time.monotonic()
    while True:
        try:
            return fn()
        except StoreUnavailable:
            if time.monotonic() - t0 > deadline:
                raise
            time.sleep(0.3)


def open_station(url: str, name: str, journal: str, *, beat: float = 0.5, ttl: float = 5.0):
    """A session on the store's active plan under station ``name``: the lease is claimed
    once (retried while the database is away), then the session is opened (retried)."""
    import socket

    from graspaff.store import TrialStore
    from graspaff.tui.plan import Plan
    from graspaff.tui.session import Session
    from graspaff.tui.station import Station

    store = _retry(lambda: TrialStore.open(url))
    st = _retry(lambda: Station(store, name=name, holder=f"{name} pid {os.getpid()}",
                                journal=journal, beat=beat, ttl=ttl, host=socket.gethostname(),
                                pid=os.getpid()))
    return _retry(lambda: Session(store, Plan.active(store), operator=name, station=st,
                                  mode="plan"))


def _synced(s, f, since: float, limit: float = 5.0) -> None:
    """After a reconnect: tick until this session's done items are the store's (other
    stations label meanwhile, so compare again until equal); log how long it took, or
    that it did not within ``limit`` seconds."""
    from graspaff.errors import StoreError
    while True:
        try:
            s.tick()
            if s.station.offline is None:
                sql = set(s.store.done_items(s.plan.id))
                mine = set(s.done)
                if mine == sql:
                    _log(f, f"sync ok {time.monotonic() - since:.3f} {len(sql)}")
                    return
        except StoreError:
            pass
        if time.monotonic() - since > limit:
            _log(f, f"sync FAIL {time.monotonic() - since:.3f} tui {s.progress.done} "
                    f"sql {len(s.store.done_items(s.plan.id)) if s.station.offline is None else '?'}")
            return
        time.sleep(0.1)


def station(url: str, name: str, journal: str, log: str, pause: float = 0.0) -> int:
    rng = random.Random(f"{name}-{os.getpid()}")
    s = open_station(url, name, journal)
    g = s.schema.variables[s.schema.goal_index].card
    with open(log, "a") as f:
        _log(f, f"start {os.getpid()}")
        reconnects = s.station.reconnects
        while True:
            s.tick()
            if s.station.reconnects != reconnects:   # an outage ended: progress = SQL?
                reconnects = s.station.reconnects
                _synced(s, f, time.monotonic())
            if s.current is None:  # the others hold what is left, or the plan is done
                if s.station.offline is None and s.progress.complete:
                    break
                if s.station.waiting:
                    _log(f, "waiting")
                time.sleep(0.2)
                s.advance()
                continue
            uid = s.station.next_uid
            item = s.current.plan_item
            _log(f, f"try {uid} {item}")
            rec = s.label(rng.randrange(g))
            _log(f, f"ack {uid} {time.time():.6f} {item}")
            if rec.trial_id < 0:
                _log(f, f"journal {uid} {item}")
            if pause:
                time.sleep(pause)
        # The plan is done as far as this station knows: upload what is journaled.
        while s.station.offline or (s.station.journal is not None and len(s.station.journal)):
            s.station.tick(force=True)
            time.sleep(0.3)
        for u in s.station.unlinked:
            _log(f, f"unlinked {u.trial_id} {u.item}")
        _log(f, "done")
    return 0


def importer(url: str, csv: str, log: str) -> int:
    """Import ``csv`` three times, each a whole file in one transaction (idempotent by trial
    id: the second and third find every trial present), retrying through faults."""
    from graspaff.store import TrialStore
    from graspaff.trials import read_trials_csv
    store = _retry(lambda: TrialStore.open(url))
    trials = read_trials_csv(csv, store.schema)
    with open(log, "a") as f:
        for k in range(3):
            res = _retry(lambda: store.import_trials(trials))
            _log(f, f"import {k} {res.new} {res.present}")
            time.sleep(0.5)
        _log(f, "done")
    return 0


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:]
    if cmd == "station":
        sys.exit(station(*rest[:4], *(float(x) for x in rest[4:5])))
    sys.exit(importer(*rest))
