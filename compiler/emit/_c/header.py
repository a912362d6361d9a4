"""The text of the generated header: the firmware's whole view of the table.

Constants, the schema as enums and name arrays, the digests, the types and the prototypes;
names that clash after sanitising are made unique against every identifier the fixed C
defines. Private to :mod:`graspaff.compiler.emit.export_c`; user text reaches C only
through :mod:`.text`.
"""

from __future__ import annotations

import math
import re

from graspaff import __version__
from graspaff.compiler.emit._c.answers import BEST_ACTIONS, MISFIT_LOOKUPS
from graspaff.compiler.emit._c.frames import FRAMES
from graspaff.compiler.emit._c.handler import HANDLER
from graspaff.compiler.emit._c.lookups import LOOKUPS
from graspaff.compiler.emit._c.text import Namer, c_comment, c_string, ext_cards, ident, render, schema_sha256
from graspaff.compiler.emit._c.measured import measured_prototypes

__all__ = ["header_text"]


def _enum(tag: str, entries, comment: str) -> str:
    body = ",\n".join(f"    {name} = {value}" for name, value in entries)
    return f"/* {c_comment(comment)} */\nenum {tag} {{\n{body}\n}};\n"


def _constants(c) -> str:
    t, L, P = c.table, c.layout, c.P
    n_obj_pts = math.prod(ext_cards(L.object_cards))
    n_act_pts = math.prod(ext_cards(L.action_cards))
    max_states = max(L.object_cards + L.action_cards)
    schema_sha = _schema_hex(c)
    lines = [
        ("FORMAT_VERSION", f"{int(t.format_version)}u", "table format version"),
        ("SCALE", f"{int(t.scale)}u", "fixed point: probability = raw / SCALE; rows sum to SCALE"),
        ("BUILT_AT", f"{min(max(int(t.built_at), 0), 0xFFFFFFFF)}u", "build time, unix seconds"),
        ("N_NETWORKS", f"{len(c.nets)}u", ""),
        ("DEFAULT_NETWORK", f"{c.default}u", ""),
        ("N_OBJECT_VARS", f"{len(L.object_cards)}u", "object features, schema order"),
        ("N_ACTION_VARS", f"{len(L.action_cards)}u", "action variables, schema order"),
        ("N_OUTCOMES", f"{len(L.goal_states)}u", f"states of the goal {L.goal_name}"),
        ("GOAL_STATE", f"{t.schema.goal_state}u", "the desired goal state"),
        ("N_ACTIONS", f"{L.n_actions}u", "known actions (mixed radix, last variable fastest)"),
        ("N_OBJECT_POINTS", f"{n_obj_pts}u", "extended object points (unknown = card)"),
        ("N_ACTION_POINTS", f"{n_act_pts}u", "extended action points; the last = all unknown"),
        ("N_CATALOG", f"{len(L.catalog)}u", "catalog objects"),
        ("MAX_STATES", f"{max_states}u", ""),
        ("N_KINDS", f"{len(c.kinds)}u", "block kinds"),
        ("UNKNOWN", "15u", "a code that is not known (the wire's 0xF)"),
        ("NET_DEFAULT", "255u", "network argument: the default network"),
        ("HAS_INTERVAL", "1" if c.has_interval else "0", "the table stores credible intervals"),
        ("HAS_NEXT", "1" if c.has_next else "0", "the table stores the next-trial choice (NEXT)"),
        ("N_MISFIT", f"{len(c.misfit.keys) if c.misfit else 0}u",
         "flagged entries (INTERVAL's MISFIT bit) stored for the exported networks"),
        ("PDA_FRAMES", f"{L.pda_frames}u", "frames of a PDA answer"),
        ("MAX_FRAMES", f"{max(L.pda_frames, 2)}u", "out_frames handle_frame needs at least"),
    ]
    out = []
    for name, value, comment in lines:
        tail = f"   /* {c_comment(comment)} */" if comment else ""
        out.append(f"#define {P}_{name} {value}{tail}")
    for k in c.kinds:
        out.append(f"#define {P}_{k.cname.upper()}_LEN {k.row_len}u   /* values per {c_comment(k.name)} row */")
    out += [
        f"#define {P}_SCHEMA_NAME {c_string(t.schema.name)}",
        f"#define {P}_SCHEMA_SHA256_HEX \"{schema_sha}\"",
        f"#define {P}_TABLE_SHA256_HEX \"{bytes(t.checksum).hex()}\"",
        "",
        f"#ifndef {P}_BASE_ID   /* CAN base id: requests base + 0x00..0x0F, answers + 0x10..0x1F */",
        f"#define {P}_BASE_ID 0x600u",
        "#endif",
        f"#if {P}_BASE_ID > 0x7E0u",
        f"#error \"{P}_BASE_ID must be 0x000..0x7E0\"",
        "#endif",
    ]
    return "\n".join(out) + "\n"


def _schema_hex(c) -> str:
    return schema_sha256(c.table).hex()


_TYPES = """
/* Results: 0 = ok; 1..7 are the protocol's ERROR codes. */
enum gx_result {
    GX_E_ARGUMENT = -1,             /* handle_frame: out_frames too short, or a null pointer */
    GX_OK = 0,
    GX_E_UNKNOWN_MESSAGE = 1,
    GX_E_BAD_LENGTH = 2,
    GX_E_VALUE_OUT_OF_RANGE = 3,    /* a code or an extended index beyond its range */
    GX_E_UNKNOWN_NETWORK = 4,
    GX_E_NO_TABLE = 5,
    GX_E_UNKNOWN_OBJECT = 6,
    GX_E_INTERNAL = 7,
    GX_E_NO_BLOCK = 8               /* the network has no block of this kind */
};

/* A best action: index (mixed radix), its fixed-point value, tie = another action within
   one unit of it (the protocol's TIE flag). */
typedef struct {
    uint8_t action;
    uint8_t tie;
    uint16_t value;
} gx_choice;

/* One classic CAN frame (11-bit id, DLC 8 for every answer). */
typedef struct {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} gx_frame;
"""

_PROTOTYPES = """
/* ---- codes -> extended indices (codes 0-based, GX_UNKNOWN = unknown) ---- */
int gx_object_index(const uint8_t codes[GX_N_OBJECT_VARS], uint32_t *ext);
int gx_action_index(const uint8_t codes[GX_N_ACTION_VARS], uint32_t *ext);
int gx_catalog_index(unsigned id, uint32_t *ext);
int gx_known_action_index(unsigned action, uint32_t *ext);
int gx_action_codes(unsigned action, uint8_t codes[GX_N_ACTION_VARS]);

/* ---- lookups: net = index or GX_NET_DEFAULT; values as stored (raw fixed point) ---- */
int gx_row_ext(unsigned net, unsigned kind, uint32_t obj_ext, uint32_t act_ext,
               uint32_t *out, unsigned n_out);
unsigned gx_row_len(unsigned kind);        /* values per row of a kind, 0 = no such kind */
int gx_kind_by_action(unsigned kind);      /* 1: the kind varies over (object, action) */
@KINDS@
#if GX_HAS_INTERVAL
/* 1 in *out when the entry is flagged misfit: its object's own trials with this action
   contradict the network's answer (never with an unknown); as interval_ext,
   GX_E_NO_BLOCK for a network without intervals */
int gx_misfit_ext(unsigned net, uint32_t obj_ext, uint32_t act_ext, uint8_t *out);
int gx_misfit(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS],
              const uint8_t act[GX_N_ACTION_VARS], uint8_t *out);
#endif
/* best action by PDA / PEA's action: argmax of the row, lowest index on ties */
int gx_best_ext(unsigned net, uint32_t obj_ext, gx_choice *out);
int gx_pea_best_ext(unsigned net, uint32_t obj_ext, gx_choice *out);
int gx_best(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], gx_choice *out);
int gx_pea_best(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], gx_choice *out);

/* 1 when expected equals gx_schema_sha256 (check at start-up), else 0 */
int gx_schema_matches(const uint8_t expected[32]);

/* Answer one received classic CAN data frame (standard 11-bit id; dlc = data bytes 0..8).
   Writes the answer frames to out_frames and returns their number: 0 = not a request id
   (no answer), 1.. = the answer or one ERROR frame, GX_E_ARGUMENT if n_out < GX_MAX_FRAMES.
   Filter extended, remote, error and FD frames before calling. */
int gx_handle_frame(uint32_t id, const uint8_t data[8], uint8_t dlc, gx_frame out_frames[],
                    unsigned n_out);
"""


def _kind_prototypes(c) -> str:
    out = []
    for k in c.kinds:
        K, T = k.cname.upper(), k.ctype
        if k.has_action:
            out.append(f"/* {c_comment(k.name)}: GX_{K}_LEN values per (object, action) */\n"
                       f"int gx_{k.cname}_ext(unsigned net, uint32_t obj_ext, uint32_t act_ext, {T} *out);\n"
                       f"int gx_{k.cname}(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS],\n"
                       f"           const uint8_t act[GX_N_ACTION_VARS], {T} *out);")
        else:
            out.append(f"/* {c_comment(k.name)}: GX_{K}_LEN values per object */\n"
                       f"int gx_{k.cname}_ext(unsigned net, uint32_t obj_ext, {T} *out);\n"
                       f"int gx_{k.cname}(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], {T} *out);")
    return "\n".join(out) + "\n"


def _schema_enums(c, taken) -> str:
    L, P, t = c.layout, c.P, c.table
    namer = Namer(taken)
    parts = []
    parts.append(_enum(f"{c.prefix}_network", [(namer(f"{P}_NET_{ident(t.networks[i])}"), k)
                                                for k, i in enumerate(c.nets)], "networks"))
    parts.append(_enum(f"{c.prefix}_kind", [(f"{P}_KIND_{k.cname.upper()}", j)
                                             for j, k in enumerate(c.kinds)], "block kinds"))
    parts.append(_enum(f"{c.prefix}_object_var", [(namer(f"{P}_VAR_{ident(n)}"), k)
                                                   for k, n in enumerate(L.object_names)],
                       "object features: positions in an object's code array"))
    parts.append(_enum(f"{c.prefix}_action_var", [(namer(f"{P}_VAR_{ident(n)}"), k)
                                                   for k, n in enumerate(L.action_names)],
                       "action variables: positions in an action's code array"))
    for name, states in zip(L.object_names + L.action_names, L.object_states + L.action_states):
        parts.append(_enum(f"{c.prefix}_{ident(name).lower()}_code",
                           [(namer(f"{P}_{ident(name)}_{ident(s)}"), k) for k, s in enumerate(states)],
                           f"codes of {name}"))
    parts.append(_enum(f"{c.prefix}_goal_state",
                       [(namer(f"{P}_{ident(L.goal_name)}_{ident(s)}"), k)
                        for k, s in enumerate(L.goal_states)], f"states of the goal {L.goal_name}"))
    if L.catalog:
        parts.append(_enum(f"{c.prefix}_catalog", [(namer(f"{P}_OBJECT_{ident(n)}"), k)
                                                    for k, (n, _) in enumerate(L.catalog)],
                           "catalog ids (the protocol's object byte)"))
    parts.append(_enum(f"{c.prefix}_action", [(namer(f"{P}_ACTION_{ident(L.action_name(a))}"), a)
                                               for a in range(L.n_actions)], "known actions"))
    return "\n".join(parts)


def _extern_arrays(c) -> str:
    L = c.layout
    p = c.prefix
    out = [
        f"extern const uint8_t {p}_schema_sha256[32];     /* provenance schema_sha256 */",
        f"extern const uint8_t {p}_table_sha256[32];      /* SHA-256 of the table payload */",
        f"extern const uint8_t {p}_object_cards[{c.P}_N_OBJECT_VARS];",
        f"extern const uint8_t {p}_action_cards[{c.P}_N_ACTION_VARS];",
        f"extern const uint32_t {p}_object_ext_strides[{c.P}_N_OBJECT_VARS];",
        f"extern const uint32_t {p}_action_ext_strides[{c.P}_N_ACTION_VARS];",
        f"extern const char *const {p}_network_names[{c.P}_N_NETWORKS];",
        f"extern const char *const {p}_kind_names[{c.P}_N_KINDS];",
        f"extern const char *const {p}_object_var_names[{c.P}_N_OBJECT_VARS];",
        f"extern const char *const {p}_action_var_names[{c.P}_N_ACTION_VARS];",
        f"extern const char *const {p}_object_state_names[{c.P}_N_OBJECT_VARS][{c.P}_MAX_STATES];",
        f"extern const char *const {p}_action_state_names[{c.P}_N_ACTION_VARS][{c.P}_MAX_STATES];",
        f"extern const char *const {p}_goal_state_names[{c.P}_N_OUTCOMES];",
        f"extern const char *const {p}_action_names[{c.P}_N_ACTIONS];",
    ]
    if L.catalog:
        out += [f"extern const char *const {p}_catalog_names[{c.P}_N_CATALOG];",
                f"extern const uint8_t {p}_catalog_codes[{c.P}_N_CATALOG][{c.P}_N_OBJECT_VARS];"]
    return "\n".join(out) + "\n"


def header_text(c) -> str:
    P, t = c.P, c.table
    constants = _constants(c)
    types = render(_TYPES, c.prefix)
    protos = render(_PROTOTYPES.replace("@KINDS@", _kind_prototypes(c)), c.prefix)
    if c.table.measured:   # measured features: gx_bin (compiler/emit/_c/measured.py)
        protos += render(measured_prototypes(c), c.prefix)
    fixed = constants + types + protos + render(LOOKUPS + MISFIT_LOOKUPS + BEST_ACTIONS + FRAMES + HANDLER,
                                                 c.prefix)
    taken = set(re.findall(rf"\b{P}_[A-Z0-9_]+", fixed))
    notes = "".join(f"   Note: {c_comment(n)}\n" for n in c.notes)
    return (
        f"/* {c.prefix}.h: the graspaff table {c_comment(repr(t.schema.name))} as C99, generated by\n"
        f"   graspaff export-c {__version__}; regenerate, do not edit. Networks: "
        f"{c_comment(', '.join(t.networks[i] for i in c.nets))}.\n"
        f"   Table sha256 {bytes(t.checksum).hex()}.\n{notes}"
        f"   No I/O, no heap, no floating point, no recursion. See docs/embedded.md. */\n"
        f"#ifndef {P}_H\n#define {P}_H\n\n#include <stdint.h>\n\n"
        f"#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
        f"{constants}\n{_schema_enums(c, taken)}\n{_extern_arrays(c)}{types}{protos}\n"
        f"#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {P}_H */\n")
