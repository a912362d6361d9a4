"""The trial store: every trial ever labelled, in one SQLite file or one PostgreSQL database.

``TrialStore(where, schema)`` opens or creates it; ``where`` is a path (SQLite, WAL,
synchronous FULL: the embedded default) or a ``postgresql://`` URL (several stations, one
experiment; psycopg 3 from the ``[postgres]`` extra, imported only then). Both backends hold
the same tables, run the same versioned migrations (:mod:`graspaff.store.migrations`) and
answer the same API:

* :mod:`~graspaff.store.core` — create/open, versions and migrations, transactions: the
  :class:`TrialStore` the mixins below make up;
* :mod:`~graspaff.store.writes` — trials, retractions, corrections, idempotent import by
  trial id, CSV import;
* :mod:`~graspaff.store.reads` — effective and all trials, rows after an id, counts,
  objects, the change number a follower polls, CSV export;
* :mod:`~graspaff.store.labels` — the TUI's labels (client-generated uids: a retried commit
  never duplicates), resume point, warnings, per-label reads;
* :mod:`~graspaff.store.plans` — plan rows and done items;
* :mod:`~graspaff.store.leases` — one writer per store / per station, plan-item leases;
* :mod:`~graspaff.store.journal` — a station's local journal while the database is away.

The standard library only on the SQLite path: the TUI's data layer and the compiler use it.
"""

from graspaff.store.url import is_url, shown

# The store's classes are loaded on first use (PEP 562): importing graspaff.store.url (every
# command does, to mask passwords) must not load the store, its schema and its SQL with it —
# about 90 ms of every start-up, ``graspaff serve``'s too.
_LAZY = {"TrialStore": "core", "STORE_VERSION": "migrations", "ImportResult": "records",
         "LabelRecord": "records", "Lease": "records", "StationInfo": "records",
         "utc_now": "records"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib   # lazy (start-up): see _LAZY
        value = getattr(importlib.import_module(f"graspaff.store.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'graspaff.store' has no attribute {name!r}")


__all__ = ["ImportResult", "LabelRecord", "Lease", "STORE_VERSION", "StationInfo", "TrialStore",
           "is_url", "shown", "utc_now"]
