"""Render the protocol's message table (``wire.message_specs``) as a DBC file.

The DBC is generated, never edited by hand: ``grasp.dbc`` in this folder is
``render_dbc(Layout.default(), DEFAULT_BASE_ID)``, and a test checks that the shipped file
equals the rendering and that cantools decodes every frame exactly as the codec does. For
another base id or schema, render your own::

    python -m graspaff.runtime.protocol.dbc --base-id 0x700 -o my.dbc [--schema other.toml]

Nodes: ``CONTROLLER`` (the robot controller, sends requests and ANNOUNCE), ``GRASPAFF`` (the
bridge, sends responses) and ``OPERATOR_UI`` (the TUI, listens to ANNOUNCE).
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

from graspaff.argtypes import CAN_BASE_ID

from graspaff.runtime.protocol.wire import DEFAULT_BASE_ID, Field, Layout, MessageSpec, message_specs
from graspaff.errors import GraspaffError

__all__ = ["check_base_id", "dbc_for_schema", "main", "render_dbc", "shipped_dbc_path"]

_NODES = ("CONTROLLER", "GRASPAFF", "OPERATOR_UI")


def check_base_id(base_id: int) -> int:
    """``base_id`` if all 32 ids base..base+0x1F are 11-bit standard ids, else ValueError."""
    if not 0 <= base_id <= 0x7FF - 0x1F:
        raise ValueError(f"base id 0x{base_id:x}: base..base+0x1F must be 11-bit ids, "
                         f"allowed 0x000..0x{0x7FF - 0x1F:03x}")
    return base_id


def shipped_dbc_path() -> Path:
    """Path of the shipped ``grasp.dbc`` (bundled schema, base id 0x600)."""
    return Path(str(resources.files("graspaff.runtime") / "grasp.dbc"))


def _text(s: str) -> str:
    return s.replace('"', "'").replace("\\", "/")


def _receivers(spec: MessageSpec) -> str:
    if spec.sender == "GRASPAFF":
        return "CONTROLLER"
    return "GRASPAFF,OPERATOR_UI" if spec.name == "ANNOUNCE" else "GRASPAFF"


def _as_u32(digest: str) -> str:
    try:
        return f", the little-endian signal value 0x{int.from_bytes(bytes.fromhex(digest[:8]), 'little'):08X}"
    except ValueError:
        return ""


# What a flag signal means where its name alone does not say it.
_PART_NOTES = {"MISFIT": ": this object's own trials with this action contradict the "
                         "network's answer (never set with an unknown)"}


def _signals(spec: MessageSpec) -> list[Field]:
    """The DBC signals of a message: its fields, a field of flags split into one signal per
    flag (``Field.parts``: the status byte's NOVEL ... generation), so that a DBC-only client
    reads each flag without masking."""
    out = []
    for f in spec.fields:
        if f.parts:
            out += [Field(name, f.start + lo, bits, mux=f.mux,
                          comment=f"{f.name} bit{'s' if bits > 1 else ''} {lo}"
                                  f"{'-' + str(lo + bits - 1) if bits > 1 else ''}"
                                  + _PART_NOTES.get(name, ""))
                    for name, lo, bits in f.parts]
        else:
            out.append(f)
    return out


def _signal_lines(spec: MessageSpec) -> list[str]:
    rx = _receivers(spec)
    out = []
    for f in _signals(spec):
        mux = " M" if f.kind == "mux" else (f" m{f.mux}" if f.mux is not None else "")
        hi = (1 << f.bits) - 1
        if f.kind == "prob":
            factor, lo_phys, hi_phys = repr(1.0 / f.scale), "0", "1"
        else:
            factor, lo_phys, hi_phys = "1", "0", str(hi)
        out.append(f' SG_ {f.name}{mux} : {f.start}|{f.bits}@1+ ({factor},0) '
                   f'[{lo_phys}|{hi_phys}] "" {rx}')
    return out


def _measured_labels(states, b) -> list[str]:
    """A measured feature's value table: each state with the interval of numbers it holds."""
    edges = (b.lo, *b.cuts, b.hi)
    out = []
    for k, name in enumerate(states):
        if k + 1 < len(edges):
            close = "]" if k + 2 == len(edges) else ")"
            out.append(f"{name} [{edges[k]!r}, {edges[k + 1]!r}{close} {b.unit}")
        else:
            out.append(f"{name} (no measurement)")
    return out


def render_dbc(layout: Layout | None = None, base_id: int = DEFAULT_BASE_ID,
               bins: dict | None = None) -> str:
    """DBC text of every message for ``layout`` (default: the bundled grasp schema).

    ``bins``: measured feature name → :class:`~graspaff.runtime.table.bins.Bins` (a table's
    cut points): each such signal's value table then names the interval of numbers each
    code holds, and a comment gives the cut points, so a sender bins as the table does."""
    layout = layout or Layout.default()
    check_base_id(base_id)
    specs = sorted(message_specs(layout).values(), key=lambda s: s.offset)
    lines = ['VERSION "graspaff-protocol-1"', "", "NS_ :", "", "BS_:", "",
             "BU_: " + " ".join(_NODES), ""]
    for spec in specs:
        lines.append(f"BO_ {base_id + spec.offset} {spec.name}: 8 {spec.sender}")
        lines += _signal_lines(spec)
        lines.append("")
    digest = layout.schema_sha256 or "unknown"
    lines.append(f'CM_ "graspaff query protocol for schema {_text(layout.schema_name)} sha256 '
                 f'{digest}, base id 0x{base_id:03X}: requests base+0x00..0x0F, responses '
                 f'base+0x10..0x1F. Check at start-up that INFO_RESP frame 1 schema_digest '
                 f'(bytes 2-5) is {digest[:8]}: the first 4 bytes of this sha256{_as_u32(digest)}. Offset 0x06 is '
                 f'INTERVAL (tables that store credible intervals; INTERVAL_RESP status bit 2 is '
                 f'MISFIT, not TIE). Generated by graspaff.runtime.protocol.dbc; see PROTOCOL.md.";')
    for spec in specs:
        cid = base_id + spec.offset
        lines.append(f'CM_ BO_ {cid} "{_text(spec.comment)}";')
        for f in _signals(spec):
            comment = f.comment
            if bins and f.name in bins:
                b = bins[f.name]
                comment = (f"{comment}; " if comment else "") + (
                    f"measured in {b.unit}, range {b.lo!r}..{b.hi!r}, cut points "
                    f"{', '.join(repr(c) for c in b.cuts) or 'none'} ({b.origin}): a value on a "
                    f"cut point is the state above it; NaN or outside the range is 15 (unknown)")
            if comment:
                lines.append(f'CM_ SG_ {cid} {f.name} "{_text(comment)}";')
    lines.append("")
    lines.append('BA_DEF_  "BusType" STRING ;')
    lines.append('BA_DEF_DEF_  "BusType" "CAN";')
    lines.append('BA_ "BusType" "CAN";')
    lines.append("")
    for spec in specs:
        for f in _signals(spec):
            if f.choices:
                choices = f.choices
                if bins and f.name in bins:
                    k = layout.object_names.index(f.name)
                    labels = _measured_labels(layout.object_states[k], bins[f.name])
                    choices = [(v, labels[v] if isinstance(v, int) and v < len(labels) else n)
                               for v, n in f.choices]
                pairs = " ".join(f'{v} "{_text(n)}"' for v, n in choices)
                lines.append(f"VAL_ {base_id + spec.offset} {f.name} {pairs} ;")
    lines.append("")
    return "\n".join(lines)


def dbc_for_schema(schema_path: str | None, base_id: int = DEFAULT_BASE_ID) -> str:
    """The DBC text for the schema in ``schema_path`` (``None``: the bundled grasp schema);
    a measured feature with given cut points gets them in its value table (learned ones
    exist only in a table: :func:`dbc_for_table`)."""
    layout = None
    bins = None
    if schema_path:
        from graspaff.schema import load_schema   # lazy (start-up): serve imports this module too
        from graspaff.runtime.table.bins import Bins   # lazy (start-up): only for a schema file
        schema = load_schema(schema_path)
        layout = Layout.for_protocol(schema)
        bins = {v.name: Bins(v.measure.unit, v.measure.lo, v.measure.hi, v.measure.cuts)
                for v in schema.variables if v.measure is not None and v.measure.cuts is not None}
    return render_dbc(layout, base_id, bins)


def dbc_for_table(table, base_id: int = DEFAULT_BASE_ID) -> str:
    """The DBC text for a loaded table's schema, with its measured features' cut points."""
    return render_dbc(Layout.for_protocol(table.schema.to_schema()), base_id, dict(table.measured))


def main(argv: list[str] | None = None) -> int:
    """``python -m graspaff.runtime.protocol.dbc``: print or write the DBC for a base id and schema."""
    p = argparse.ArgumentParser(prog="python -m graspaff.runtime.protocol.dbc", description=__doc__.split("\n")[0])
    p.add_argument("--base-id", type=CAN_BASE_ID, default=DEFAULT_BASE_ID)
    p.add_argument("--schema", help="schema TOML (default: the bundled grasp schema)")
    p.add_argument("-o", "--output", help="write here (atomically) instead of stdout")
    args = p.parse_args(argv)
    try:
        text = dbc_for_schema(args.schema, args.base_id)
        if args.output:
            from graspaff.atomic import atomic_write_text   # lazy (start-up): tempfile, for -o only
            atomic_write_text(args.output, text, parents=False)
        else:
            print(text, end="")
    except GraspaffError as exc:
        print(f"graspaff dbc: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"graspaff dbc: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
