"""Which schema and which trials a command uses: one rule for every command.

The schema: an explicit ``--schema FILE``; else, when the data is a trial store
(``.sqlite``, ``.sqlite3``, ``.db``, or a ``postgresql://`` URL) that exists, the schema recorded in it; else the
bundled grasp schema. An explicit schema that differs from a store's is an error (the codes
would mean other things). Standard library only.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from graspaff.schema import Schema, default_schema, load_schema
from graspaff.store.url import check_location, is_url
from graspaff.store import TrialStore

__all__ = ["STORE_SUFFIXES", "bundled_trials_path", "is_store", "resolve_schema"]

STORE_SUFFIXES = (".sqlite", ".sqlite3", ".db")


def is_store(path: str | os.PathLike | None) -> bool:
    """True when ``path`` names a trial store: by its suffix, or a ``postgresql://`` URL."""
    if path is not None:
        check_location(str(path))   # a misspelt URL is refused, never read as a file name
    return path is not None and (is_url(str(path)) or Path(path).suffix.lower() in STORE_SUFFIXES)


def bundled_trials_path() -> Path:
    """The bundled simulated trials (758 rows on the grasp schema)."""
    return Path(str(resources.files("graspaff") / "data" / "trials.csv"))


def resolve_schema(schema_arg: str | os.PathLike | None,
                   data: str | os.PathLike | None = None) -> Schema:
    """``--schema`` if given, else an existing store's recorded schema, else the default."""
    if schema_arg:
        return load_schema(schema_arg)
    if is_store(data):
        recorded = TrialStore.recorded_schema(data)
        if recorded is not None:
            return recorded
    return default_schema()
