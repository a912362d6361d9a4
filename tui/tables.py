"""Which compiled table the TUI shows predictions from, and how it rebuilds one.

Plain Python, no Textual. The runtime (stdlib + msgpack) loads tables at start-up; the
compiler (numpy, pgmpy: seconds to import) is imported only inside the rebuild callable,
which the app runs in a thread worker.

Where tables live: the one rule of every command (:mod:`graspaff.runtime.table.location`):
``--table FILE``, else ``GRASPAFF_TABLE``, else the per-user data directory (what a rebuild
writes, and what ``graspaff build`` writes), falling back at start-up to the table shipped
with graspaff when no table was built yet.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from graspaff.errors import GraspaffError
from graspaff.schema import Schema
from graspaff.runtime.table.location import table_for_reading, table_for_writing
from graspaff.runtime import load_table

__all__ = ["REBUILD_NETWORKS", "goal_pool", "initial_table_path", "make_rebuilder",
           "rebuild_target", "table_mismatch", "try_load_table"]


def rebuild_target(store_path: Path, table_arg: str | None) -> Path:
    """Where a rebuild writes its table (``store_path`` is kept for callers' symmetry)."""
    return table_for_writing(table_arg).path


def initial_table_path(store_path: Path, table_arg: str | None) -> Path | None:
    """The table to load at start-up (``None``: none available)."""
    loc = table_for_reading(table_arg)
    return loc.path if loc.path.exists() or loc.source != "shipped" else None


def table_mismatch(table: Any, schema: Schema) -> str | None:
    """Why ``table`` cannot predict for ``schema`` (other variables or states), or ``None``."""
    ts = getattr(table, "schema", None)
    if ts is None:
        return None  # a stand-in without a schema (tests): trust it
    mine = (schema.names, schema.cards, schema.goal,
            tuple(tuple(v.state_names) for v in schema.variables))
    theirs = (tuple(ts.names), tuple(ts.cards), ts.goal, tuple(tuple(x) for x in ts.states))
    if mine != theirs:
        return (f"it was built for schema {ts.name!r} with variables {', '.join(ts.names)}, "
                f"the store uses {schema.name!r} ({', '.join(schema.names)})")
    return None


def try_load_table(path: Path | None, schema: Schema) -> tuple[Any, str]:
    """Load a table for predictions; on failure return ``None`` and say why (never raise:
    labelling must work without predictions)."""
    if path is None:
        return None, "no table: predictions off until a rebuild (r)"
    if not path.exists():
        return None, f"no table at {path} yet: press r to build it"
    try:
        table = load_table(path)
    except (GraspaffError, ImportError, OSError) as exc:
        return None, f"table {path} not usable ({exc}); predictions off"
    why = table_mismatch(table, schema)
    if why:
        return None, f"table {path} not used: {why}"
    return table, f"table {path.name}"


def goal_pool(table: Any, schema: Schema, network: str | None = None
              ) -> tuple[int, ...] | None:
    """Variables the goal depends on in the table's network (default: its default network;
    for an ensemble, in any member), to pool the suggestion's cells; ``None`` when the table
    does not say."""
    if table is None:
        return None
    try:
        st = table.network_info(network).get("structure", {})
        g = schema.goal_index
        if st.get("kind") == "dag":
            parents = set(st["parents"][g])
        elif st.get("kind") == "ensemble":
            parents = set().union(*(set(m["parents"][g]) for m in st["members"]))
        else:
            return None
    except (AttributeError, KeyError, IndexError, TypeError, GraspaffError):
        return None
    return tuple(sorted(int(i) for i in parents))


#: Networks a TUI rebuild learns, the first being the default: the fast, non-sampling ones
#: (DP+MCMC and its average are ``graspaff build``'s job; the operator wants fresh
#: predictions within seconds). DP first, as ``graspaff build`` defaults to it.
REBUILD_NETWORKS = ("dp", "en", "k2")


def make_rebuilder(store_path: Path, target: Path, schema: Schema, *,
                   networks: tuple[str, ...] = REBUILD_NETWORKS, seed: int = 0,
                   pool: bool = False, network: str | None = None
                   ) -> Callable[[Callable[[str], None]], tuple[Any, Any]] | None:
    """The rebuild callable for the app's worker, or ``None`` when the compiler is absent.

    It is :func:`graspaff.compiler.tabulate.rebuild` (what ``graspaff build`` runs) on the
    store: it reads the effective trials through its own connection (WAL: the UI keeps
    writing meanwhile), builds and verifies the table and replaces ``target`` atomically, so
    any failure leaves the old file in place. ``pool``: also return the goal's parents in
    the new table's ``network`` (default: its default), for the suggestion's cells.
    """
    import importlib.util
    if any(importlib.util.find_spec(m) is None for m in ("numpy", "pgmpy")):
        return None

    def rebuild(progress: Callable[[str], None]) -> tuple[Any, Any]:
        progress("rebuild: importing the compiler")
        # lazy (start-up): the compiler (numpy, pgmpy) loads on the first rebuild, not with the TUI
        from graspaff.compiler.tabulate import rebuild as build_rebuild  # lazy (start-up)
        from graspaff.compiler.settings import BuildSettings  # lazy (start-up)
        result, _ = build_rebuild(target, BuildSettings(networks=tuple(networks), seed=seed),
                                  data=store_path, schema=schema,
                                  progress=lambda msg: progress(f"rebuild: {msg}"))
        return result.table, goal_pool(result.table, schema, network) if pool else None
    return rebuild
