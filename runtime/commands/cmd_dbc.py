"""``graspaff dbc`` — the protocol's CAN database (DBC), rendered for a base id and schema.

The same text as ``python -m graspaff.runtime.protocol.dbc``; the shipped ``grasp.dbc`` is
its rendering for the grasp schema at base id 0x600 (PROTOCOL.md).
"""

from __future__ import annotations

import argparse

from graspaff.argtypes import CAN_BASE_ID


def configure(p: argparse.ArgumentParser) -> None:
    from graspaff.runtime.protocol.wire import DEFAULT_BASE_ID
    p.add_argument("--base-id", type=CAN_BASE_ID, default=DEFAULT_BASE_ID,
                   help=f"first of the 32 CAN ids the protocol uses (default 0x{DEFAULT_BASE_ID:03X})")
    p.add_argument("--schema", metavar="FILE",
                   help="schema TOML (default: the bundled grasp schema)")
    p.add_argument("--table", metavar="FILE",
                   help="render for this table's schema, with its measured features' cut "
                        "points in their value tables (default: --schema)")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="write the DBC here, atomically (default: print it on stdout)")


def run(args: argparse.Namespace) -> int:
    from graspaff.errors import InputError
    from graspaff.runtime.protocol.dbc import check_base_id, dbc_for_schema
    try:
        check_base_id(args.base_id)
    except ValueError as exc:
        raise InputError(str(exc), column="--base-id", value=hex(args.base_id)) from None
    if args.table:
        from graspaff.runtime.protocol.dbc import dbc_for_table
        from graspaff.runtime.table.lookup import load_table
        text = dbc_for_table(load_table(args.table), args.base_id)
    else:
        text = dbc_for_schema(args.schema, args.base_id)
    if args.output:
        from graspaff.atomic import atomic_write_text
        atomic_write_text(args.output, text, parents=False)   # a mistyped folder is refused
        print(f"wrote {args.output}")
    else:
        print(text, end="")
    return 0
