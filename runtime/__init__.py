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
from graspaff.runtime.table.format import FORMAT_NAME, FORMAT_VERSION, Limits
from graspaff.runtime.table.reload import TableHolder
from graspaff.runtime.table.lookup import (Stability, Table, TableSchema, default_table_path,
                                    load_table, load_table_file, loads_table)

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "Limits", "QueryError", "Stability", "Table",
           "TableError", "TableHolder", "TableSchema", "default_table_path", "errors",
           "load_table", "load_table_file", "loads_table"]
