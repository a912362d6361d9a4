"""Which schema a table is for, on the wire: the INFO answer's identity frame and its check.

Why: a client that encodes requests with one schema and reads answers with it gets wrong
answers *labelled with its own state names* from a server of another schema, and nothing
else on the wire would tell it. Every table records its schema's SHA-256 (provenance
``schema_sha256``); INFO's second frame carries its first 4 bytes, and a client compares
them with the digest of the schema it encodes with — once, at start-up (PROTOCOL.md,
"Schema identity"). Pure: no I/O.
"""

from __future__ import annotations

from graspaff.runtime.errors import SchemaMismatch
from graspaff.runtime.protocol.messages import InfoIdentity, InfoResponse
from graspaff.runtime.protocol.wire import InfoFlag, Layout

__all__ = ["check_schema", "describe_schema", "info_frames", "protocol_problem", "table_info_flags",
           "table_schema_sha256"]


def protocol_problem(table) -> str | None:
    """Why ``table`` cannot be served over the CAN/socket protocol, or ``None``: it was built
    for in-process use only, or its schema breaks one of the protocol's limits. (Here, not on
    :class:`~graspaff.runtime.table.Table`: the table layer knows nothing of the wire.)"""
    if table.in_process_only:
        return "it was built with --no-protocol, for in-process use only"
    problem = Layout.problem(table.schema)
    return problem and f"its schema {table.schema.name!r} does not fit the protocol: {problem}"


def table_schema_sha256(table, layout: Layout | None = None) -> str:
    """Hex SHA-256 of ``table``'s schema: the one recorded at build time, else the digest of
    the schema stored in the table (``""`` if neither is available)."""
    recorded = table.provenance.get("schema_sha256") if hasattr(table, "provenance") else None
    if isinstance(recorded, str) and len(recorded) == 64:
        try:
            bytes.fromhex(recorded)
            return recorded.lower()
        except ValueError:
            pass
    if layout is not None and layout.schema_sha256:
        return layout.schema_sha256
    try:
        return table.schema.to_schema().sha256()
    except Exception:
        return ""


def table_info_flags(table) -> int:
    """The INFO identity frame's flags for ``table`` (:class:`InfoFlag` bits)."""
    flags = 0
    nets = getattr(table, "_net_meta", ())
    if any("interval" in dict(n).get("blocks", {}) for n in nets):
        flags |= InfoFlag.INTERVALS
    if getattr(table, "has_next", False):
        flags |= InfoFlag.NEXT_TRIAL
    prov = getattr(table, "provenance", {})
    if getattr(table, "in_process_only", False) or prov.get("in_process_only"):
        flags |= InfoFlag.IN_PROCESS_ONLY
    return int(flags)


def info_frames(seq: int, table, layout: Layout) -> list:
    """The two frames answering INFO for ``table``: :class:`InfoResponse`, :class:`InfoIdentity`."""
    digest = table_schema_sha256(table, layout)
    return [InfoResponse(seq=seq, format_version=min(int(table.format_version), 15),
                         n_networks=min(len(table.networks), 255),
                         default_network=min(int(table.default_network), 255),
                         built_at=min(max(int(table.built_at), 0), 0xFFFFFFFF)),
            InfoIdentity(seq=seq, flags=table_info_flags(table),
                         schema_digest=bytes.fromhex(digest[:8]) if digest else bytes(4),
                         table_digest=bytes(table.checksum)[:2])]


def describe_schema(name: str | None, digest_hex: str) -> str:
    """``'grasp' (sha256 1a2b3c4d…)`` or ``sha256 1a2b3c4d…`` when the name is unknown."""
    d = f"sha256 {digest_hex[:8]}…" if digest_hex else "no recorded digest"
    return f"{name!r} ({d})" if name else d


def check_schema(identity: InfoIdentity, layout: Layout, *, server_name: str | None = None,
                 known: dict[str, str] | None = None) -> None:
    """Raise :class:`SchemaMismatch` unless the server's schema digest prefix (INFO frame 1)
    is the one of ``layout``'s schema. ``known`` maps hex digests to schema names, to name
    the server's schema when the wire gives only its digest (JSON lines give the name too,
    as ``server_name``). A layout or table without a digest cannot be checked: no error."""
    ours = layout.schema_sha256
    theirs = identity.schema_hex
    if not ours or theirs == "00000000" or ours[:8] == theirs:
        return
    if server_name is None:
        server_name = next((n for d, n in (known or {}).items() if d[:8] == theirs), None)
    mine, other = describe_schema(layout.schema_name, ours), describe_schema(server_name, theirs)
    raise SchemaMismatch(
        f"schema mismatch: the server's table is for schema {other}, but this client encodes "
        f"with schema {mine}; its answers would be read with the wrong variables and states. "
        f"Give the table's schema (--schema FILE), or --no-check to ask anyway",
        ours=mine, theirs=other)
