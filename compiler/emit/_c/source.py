"""The text of the generated source: the table's data, then the fixed C.

The blocks as ``static const`` arrays, the misfit keys, the schema's constant arrays, two
functions that turn an extended index into a block's row (the strides folded in as
literals), then the fixed fragments in one order: lookups, one accessor per kind, misfit,
best actions, frames, the handler. Private to :mod:`graspaff.compiler.emit.export_c`.
"""

from __future__ import annotations

from graspaff import __version__
from graspaff.compiler.emit._c.answers import (BEST_ACTIONS, KIND_WRAPPER_ACTION, KIND_WRAPPER_OBJECT,
                                               MISFIT_LOOKUPS)
from graspaff.compiler.emit._c.frames import FRAMES
from graspaff.compiler.emit._c.handler import HANDLER
from graspaff.compiler.emit._c.lookups import LOOKUPS
from graspaff.compiler.emit._c.text import c_array, c_comment, c_string, c_strides, ext_cards, render, schema_sha256
from graspaff.compiler.emit._c.measured import BIN_CODE, measured_arrays

__all__ = ["source_text"]


def _strings(decl: str, names) -> str:
    body = ",\n".join(f"    {c_string(n)}" for n in names)
    return f"{decl} = {{\n{body}\n}};\n"


def _row_fn(name: str, cards) -> str:
    """``Σ st[k] · code_k`` of an extended index, the extended strides folded in as literals."""
    ext = ext_cards(cards)
    st = c_strides(ext)
    terms = []
    for k, (e, s) in enumerate(zip(ext, st)):
        code = "e" if len(ext) == 1 else (f"(e / {s}u)" if k == 0 else
                                          f"(e % {e}u)" if s == 1 else f"(e / {s}u % {e}u)")
        terms.append(f"st[{k}] * {code}")
    body = "\n           + ".join(terms)
    return (f"static uint32_t gx_{name}(const uint32_t *st, uint32_t e)\n{{\n"
            f"    return {body};\n}}\n")


def _block_arrays(c) -> str:
    L = c.layout
    axes = list(L.object_names) + list(L.action_names)
    out = []
    p, P = c.prefix, c.P
    for b in c.blocks:
        kept = [a for a, s in zip(axes, b.strides) if s]
        n_rows = len(b.values) // b.row_len
        out.append(f"/* block {b.index}: {c_comment(b.kind)} of {c_comment(', '.join(b.users))}; "
                   f"varies over {c_comment(', '.join(kept) or 'nothing')}; {n_rows} row{'s' if n_rows != 1 else ''} of {b.row_len} */\n"
                   f"static const {_ctype(b.width)} {p}_block_{b.index}[{len(b.values)}] = {{\n"
                   f"{c_array(b.values)}\n}};\n")
    rows = []
    for b in c.blocks:
        rows.append(f"    {{ {p}_block_{b.index}, {{ {', '.join(f'{s}u' for s in b.strides)} }}, "
                    f"{b.width}u, {b.row_len}u }}")
    out.append(f"static const {p}_block {p}_blocks[{P}_N_BLOCKS] = {{\n" + ",\n".join(rows) + "\n};\n")
    nb = ",\n".join("    { " + ", ".join(f"{r}u" for r in row) + " }" for row in c.net_blocks)
    out.append(f"/* per network, per kind: its block (255 = none) */\n"
               f"static const uint8_t {p}_network_blocks[{P}_N_NETWORKS][{P}_N_KINDS] = {{\n{nb}\n}};\n")
    out.append(f"static const uint8_t {p}_kind_has_action[{P}_N_KINDS] = {{ "
               f"{', '.join('1u' if k.has_action else '0u' for k in c.kinds)} }};\n")
    out.append(f"static const uint8_t {p}_kind_row_len[{P}_N_KINDS] = {{ "
               f"{', '.join(f'{k.row_len}u' for k in c.kinds)} }};\n")
    return "\n".join(out)


def _misfit_arrays(c) -> str:
    """The flagged entries' sorted keys (one run per distinct set) and each network's run."""
    m, p, P = c.misfit, c.prefix, c.P
    ktype = "uint64_t" if m.wide else "uint32_t"
    # C99 has no empty array: one unused key; 64-bit keys spelt unsigned long long
    keys = (",\n".join("    " + ", ".join(f"{k}{'ull' if m.wide else 'u'}" for k in m.keys[i:i + 12])
                       for i in range(0, len(m.keys), 12)) if m.keys else "    0u")
    return (f"/* misfit: sorted keys obj_ext * N_ACTION_POINTS + act_ext of the flagged entries; "
            f"network k's are keys[first[k] .. first[k] + count[k]) */\n"
            f"typedef {ktype} {p}_misfit_key;\n"
            f"static const {p}_misfit_key {p}_misfit_keys[{max(len(m.keys), 1)}] = {{\n{keys}\n}};\n"
            f"static const uint32_t {p}_misfit_first[{P}_N_NETWORKS] = {{ "
            f"{', '.join(f'{x}u' for x in m.first)} }};\n"
            f"static const uint32_t {p}_misfit_count[{P}_N_NETWORKS] = {{ "
            f"{', '.join(f'{x}u' for x in m.count)} }};\n")


def _ctype(width: int) -> str:
    return {1: "uint8_t", 2: "uint16_t", 4: "uint32_t"}[width]


def _bytes(values) -> str:
    return ", ".join(f"0x{v:02x}u" for v in values)


def _schema_arrays(c) -> str:
    L, t, p = c.layout, c.table, c.prefix
    ms = max(L.object_cards + L.action_cards)

    def states(all_states):
        rows = []
        for st in all_states:
            cells = [c_string(s) for s in st] + ["0"] * (ms - len(st))
            rows.append("    { " + ", ".join(cells) + " }")
        return ",\n".join(rows)

    obj_ext = c_strides(ext_cards(L.object_cards))
    out = [
        f"const uint8_t {p}_schema_sha256[32] = {{ {_bytes(schema_sha256(t))} }};",
        f"const uint8_t {p}_table_sha256[32] = {{ {_bytes(bytes(t.checksum))} }};",
        f"const uint8_t {p}_object_cards[{c.P}_N_OBJECT_VARS] = {{ {', '.join(f'{x}u' for x in L.object_cards)} }};",
        f"const uint8_t {p}_action_cards[{c.P}_N_ACTION_VARS] = {{ {', '.join(f'{x}u' for x in L.action_cards)} }};",
        f"const uint32_t {p}_object_ext_strides[{c.P}_N_OBJECT_VARS] = {{ {', '.join(f'{x}u' for x in obj_ext)} }};",
        f"const uint32_t {p}_action_ext_strides[{c.P}_N_ACTION_VARS] = "
        f"{{ {', '.join(f'{x}u' for x in c_strides(ext_cards(L.action_cards)))} }};",
        _strings(f"const char *const {p}_network_names[{c.P}_N_NETWORKS]", [t.networks[i] for i in c.nets]),
        _strings(f"const char *const {p}_kind_names[{c.P}_N_KINDS]", [k.name for k in c.kinds]),
        _strings(f"const char *const {p}_object_var_names[{c.P}_N_OBJECT_VARS]", L.object_names),
        _strings(f"const char *const {p}_action_var_names[{c.P}_N_ACTION_VARS]", L.action_names),
        f"const char *const {p}_object_state_names[{c.P}_N_OBJECT_VARS][{c.P}_MAX_STATES] = {{\n"
        f"{states(L.object_states)}\n}};",
        f"const char *const {p}_action_state_names[{c.P}_N_ACTION_VARS][{c.P}_MAX_STATES] = {{\n"
        f"{states(L.action_states)}\n}};",
        _strings(f"const char *const {p}_goal_state_names[{c.P}_N_OUTCOMES]", L.goal_states),
        _strings(f"const char *const {p}_action_names[{c.P}_N_ACTIONS]",
                 [L.action_name(a) for a in range(L.n_actions)]),
    ]
    if L.catalog:
        ext = [sum(s * x for s, x in zip(obj_ext, codes)) for _, codes in L.catalog]
        out += [
            _strings(f"const char *const {p}_catalog_names[{c.P}_N_CATALOG]", [n for n, _ in L.catalog]),
            f"const uint8_t {p}_catalog_codes[{c.P}_N_CATALOG][{c.P}_N_OBJECT_VARS] = {{\n" + ",\n".join(
                "    { " + ", ".join(f"{x}u" for x in codes) + " }" for _, codes in L.catalog) + "\n};",
            f"static const uint32_t {p}_catalog_ext[{c.P}_N_CATALOG] = {{\n{c_array(ext)}\n}};",
        ]
    out.append(f"/* INFO_RESP bytes 1..7 of frame 0 (format, networks, default, built_at) and "
               f"frame 1 (flags, schema sha256[0..3], table sha256[0..1]) */\n"
               f"static const uint8_t {p}_info_frames[2][7] = {{\n"
               f"    {{ {_bytes(c.info[0])} }},\n    {{ {_bytes(c.info[1])} }}\n}};")
    return "\n".join(out) + "\n"


_BLOCK_TYPE = """
#define GX_N_AXES {axes}u
#define GX_N_BLOCKS {blocks}u

/* A stored block: rows in C order of the kept axes; the row of extended point (codes) is
   sum(strides[k] * code_k) over every axis, object axes first; 0 = a dropped axis. */
typedef struct {{
    const void *data;
    uint32_t strides[GX_N_AXES];
    uint8_t width;        /* bytes per value: 1, 2 or 4 */
    uint8_t row_len;      /* values per row */
}} gx_block;
"""


def source_text(c) -> str:
    L = c.layout
    n_axes = len(L.object_names) + len(L.action_names)
    wrappers = []
    for k in c.kinds:
        tmpl = KIND_WRAPPER_ACTION if k.has_action else KIND_WRAPPER_OBJECT
        wrappers.append(tmpl.replace("{kind}", k.cname).replace("{KIND}", k.cname.upper())
                        .replace("{T}", k.ctype))
    generated = (render(_BLOCK_TYPE.format(axes=n_axes, blocks=len(c.blocks)), c.prefix) + "\n"
                 + _block_arrays(c) + "\n"
                 + (_misfit_arrays(c) + "\n" if c.misfit is not None else "")
                 + _schema_arrays(c) + "\n"
                 + render(_row_fn("obj_row", L.object_cards) + "\n" + _row_fn("act_row", L.action_cards),
                          c.prefix))
    code = render(LOOKUPS + "".join(wrappers) + (MISFIT_LOOKUPS if c.misfit is not None else "")
                  + BEST_ACTIONS + FRAMES + HANDLER, c.prefix)
    if c.table.measured:   # measured features: the cut points and gx_bin (_c/measured.py)
        generated += "\n" + render(measured_arrays(c), c.prefix)
        code += render(BIN_CODE, c.prefix)
    return (f"/* {c.prefix}.c: generated by graspaff export-c {__version__} from the table "
            f"{bytes(c.table.checksum).hex()[:16]}; regenerate, do not edit. */\n"
            f"#include \"{c.prefix}.h\"\n{generated}{code}")
