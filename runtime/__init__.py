"""graspaff.runtime — on the robot controller: load a compiled table, answer in constant time.

Standard library and msgpack only; python-can is imported inside the CAN bridge alone.

::

    from graspaff.runtime import load_table
    table = load_table(path)                  # validated: version, checksum, limits, blocks
    table.stability("bottle", 0)              # Stability(probs, raw, support, novel)
    table.pda({"shape": "long-wide"})         # unknown features are marginalised
    table.best_action([1, 1, None, 0, 1])     # (action index, PDA)

:class:`TableHolder` serves a file and swaps in a new version when it changes (hot reload);
:mod:`graspaff.runtime.errors` holds the exception tree; :mod:`graspaff.runtime.table.format` the
file format (FORMAT.md).
"""

from graspaff.runtime import errors
from graspaff.runtime.errors import QueryError, TableError

# The table API is loaded on first use (PEP 562): importing one small module of the runtime
# (the binning rule in table/bins.py, which the schema and the trial CSV use) must not load
# the whole table reader with it.
_LAZY = {"FORMAT_NAME": "format", "FORMAT_VERSION": "format", "Limits": "format",
         "TableHolder": "reload", "Stability": "lookup", "Table": "lookup",
         "TableSchema": "lookup", "default_table_path": "lookup", "load_table": "lookup",
         "load_table_file": "lookup", "loads_table": "lookup"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib   # lazy (start-up): see _LAZY
        value = getattr(importlib.import_module(f"graspaff.runtime.table.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'graspaff.runtime' has no attribute {name!r}")


__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "Limits", "QueryError", "Stability", "Table",
           "TableError", "TableHolder", "TableSchema", "default_table_path", "errors",
           "load_table", "load_table_file", "loads_table"]
