"""Helpers for the ``export-c`` tests and benchmark: build the C harness against an export,
run it, and compute what the Python runtime answers for the same points and frames.

The references are the runtime itself: :class:`~graspaff.runtime.table.lookup.Table`'s raw lookups
and its by-codes API for the points, and the CAN bridge's frame handler
(:class:`~graspaff.runtime.transport.can_bridge.BridgeCore` around a :class:`Responder`) for the
frames — except valid INFO requests, which the C answers in the two-frame INFO_RESP layout
of the protocol change that comes with table format 2 (the Python codec's side of that
change lands separately), so they are compared against :func:`info_reference`, written here
from that specification.
"""

from __future__ import annotations

import itertools
import random
import struct
import subprocess
from pathlib import Path

from graspaff.compiler.emit.c_toolchain import HOST_FLAGS, Toolchain, host
from graspaff.runtime.protocol.fastpath import tied
from graspaff.runtime.protocol.wire import INFO, NONE_U8, UNKNOWN, Layout

HARNESS = Path(__file__).resolve().parent / "c" / "export_harness.c"
RECORD = struct.Struct("<HB8s")     # a frame for the harness: id, dlc, data (padded)


def compiler() -> Toolchain | None:
    return host(HOST_FLAGS)


def build_harness(tc: Toolchain, export_dir: Path, prefix: str, *, base_id: int | None = None,
                  out: Path | None = None) -> Path:
    """The harness linked with ``export_dir/prefix.c`` (optionally another base id)."""
    exe = out or export_dir / f"harness-{prefix}"
    extra = [f"-DPREFIX={prefix}", f"-DPREFIX_U={prefix.upper()}", f'-DHEADER="{prefix}.h"']
    if base_id is not None:
        extra.append(f"-D{prefix.upper()}_BASE_ID={base_id:#x}u")
    return tc.compile([HARNESS, export_dir / f"{prefix}.c"], exe, extra=extra, link=True,
                      include=[str(export_dir)])


def run(exe: Path, *args: str, data: bytes = b"") -> bytes:
    res = subprocess.run([str(exe), *args], input=data, capture_output=True, check=False, timeout=120)
    assert res.returncode == 0, res.stderr.decode()
    return res.stdout


# --- points ---------------------------------------------------------------------------------

def _codes(table, ext: int, role: str):
    return list(table.ext_codes(ext, role))


def expected_points(table, *, by_codes: bool) -> bytes:
    """What the harness's ``points`` section writes, computed by the Python runtime: raw
    lookups by extended index, or the query API by codes (None = unknown)."""
    out = bytearray()
    r, n_act = len(table.schema.goal_states), table.n_actions
    nets = [*range(len(table.networks)), table.default_network]
    obj_codes = [_codes(table, o, "object") for o in range(table.n_object_points)]
    act_codes = [_codes(table, a, "action") for a in range(table.n_action_points)]
    stab_fmt, row_fmt = struct.Struct(f"<{r}HI"), struct.Struct(f"<{n_act}H")
    choice = struct.Struct("<BBH")
    for net in nets:
        for o in range(table.n_object_points):
            for a in range(table.n_action_points):
                if by_codes:
                    s = table.stability(obj_codes[o], act_codes[a], net)
                    out += stab_fmt.pack(*s.raw, table.support(obj_codes[o], act_codes[a], net))
                else:
                    out += stab_fmt.pack(*table.stability_raw(o, a, net), table.support_raw(o, a, net))
                if table.has_intervals:
                    oi = table.object_index(obj_codes[o]) if by_codes else o
                    ai = table.action_index(act_codes[a]) if by_codes else a
                    out += struct.pack("<2H", *table.interval_raw(oi, ai, net))
                    out += struct.pack("<B", table.misfit_raw(oi, ai, net))
        for o in range(table.n_object_points):
            oi = table.object_index(obj_codes[o]) if by_codes else o
            pda, pea = table.pda_raw(oi, net), table.pea_raw(oi, net)
            out += row_fmt.pack(*pda) + row_fmt.pack(*pea)
            (b, bv), (p, pv) = table.best_raw(oi, net), table.pea_best_raw(oi, net)
            if by_codes:   # the query API's own answers, not the raw tuples
                b2, bp = table.best_action(obj_codes[o], net)
                assert b2 == b and round(bp * table.scale) == bv
                assert (table.best_actions(obj_codes[o], net) != (b,)) == tied(pda)
            out += choice.pack(b, int(tied(pda)), bv) + choice.pack(p, int(tied(pea)), pv)
    return bytes(out)


# --- frames ---------------------------------------------------------------------------------

def info_reference(table, seq: int) -> list[tuple[int, bytes]]:
    """INFO_RESP as two frames, as the format-2 protocol change specifies them:
    frame 0: seq, format version (bits 0-3, saturating) | 0 << 4, networks, default network,
    built_at u32; frame 1: seq, flags (bit 0 intervals, bit 1 in-process only) | 1 << 4,
    schema sha256[0:4], table payload sha256[0:2]."""
    built = min(max(int(table.built_at), 0), 0xFFFFFFFF)
    f0 = bytes((seq, min(table.format_version, 15), len(table.networks), table.default_network))
    f0 += built.to_bytes(4, "little")
    has_interval = any("interval" in table.network_info(n)["blocks"] for n in range(len(table.networks)))
    prov = table.provenance
    flags = (int(has_interval) | (2 if prov.get("protocol", True) is False else 0)
             | (4 if getattr(table, "has_next", False) else 0))
    schema = prov.get("schema_sha256") or table.schema.to_schema().sha256()
    f1 = bytes((seq, flags | 1 << 4)) + bytes.fromhex(schema)[:4] + bytes(table.checksum)[:2]
    return [(INFO + 0x10, f0), (INFO + 0x10, f1)]


class WithoutNext:
    """A runtime table seen without its next-trial choice (and, with ``intervals=False``,
    without its credible intervals): the reference for an export made without
    ``--next-trial`` / ``--intervals`` (NEXT, NEXT_SET and INTERVAL are unknown messages
    there, and INFO says so)."""

    def __init__(self, table, *, next_trial: bool = False, intervals: bool = True):
        self._table = table
        self.has_next = next_trial and table.has_next
        self.has_intervals = intervals and table.has_intervals

    @property
    def _net_meta(self):
        """The networks' metadata as INFO reads it (without interval blocks if so seen)."""
        nets = self._table._net_meta
        if self.has_intervals:
            return nets
        return [dict(dict(n), blocks={k: v for k, v in dict(n).get("blocks", {}).items()
                                      if k != "interval"}) for n in nets]

    def network_info(self, n):
        info = self._table.network_info(n)
        if not self.has_intervals and "interval" in info["blocks"]:
            info = dict(info, blocks={k: v for k, v in info["blocks"].items() if k != "interval"})
        return info

    def __getattr__(self, name):
        return getattr(self._table, name)


def python_answers(table, frames, base_id: int) -> list[list[tuple[int, bytes]]]:
    """The bridge's answer to every ``(id, dlc, data)`` frame (INFO included: the Python
    bridge's two INFO frames are the reference too; ``info_reference`` spells the same layout
    out byte by byte for the test that pins it)."""
    from graspaff.runtime.transport.can_bridge import BridgeCore
    from graspaff.runtime.protocol.responder import Responder
    core = BridgeCore(Responder(table), base_id)
    out = []
    for can_id, dlc, data in frames:
        got = core.handle_frame(can_id, bytes(data[:dlc]))
        if can_id == base_id + INFO and dlc == 8:   # both references must agree
            assert got == [(base_id + off, p) for off, p in info_reference(table, data[0])]
        out.append(got)
    return out


def c_answers(exe: Path, frames) -> list[list[tuple[int, bytes]]]:
    raw = run(exe, "frames", data=b"".join(RECORD.pack(i, d, bytes(data).ljust(8, b"\0"))
                                            for i, d, data in frames))
    out, pos = [], 0
    for _ in frames:
        n = raw[pos]
        pos += 1
        ans = []
        for _ in range(n):
            can_id, dlc, data = RECORD.unpack_from(raw, pos)
            pos += RECORD.size
            assert dlc == 8
            ans.append((can_id, data))
        out.append(ans)
    assert pos == len(raw)
    return out


def _frame(seq, net, oid, nibbles) -> bytes:
    word = seq | net << 8 | oid << 16
    for k, c in enumerate(nibbles):
        word |= c << (24 + 4 * k)
    return word.to_bytes(8, "little")


def valid_frames(table, base_id: int, rng: random.Random):
    """Every valid request of ``table``: each object (catalog id, or every feature point with
    unknowns) x each network (and the default) x stability at every action point, PDA, PEA,
    best; INTERVAL (when the table stores intervals) at every action point on one network
    per object, in turn; every announcement of a known action; INFO."""
    L = Layout.from_schema(table.schema)
    nets = [NONE_U8, *range(len(table.networks))]
    objects = [(oid, (UNKNOWN,) * len(L.object_cards)) for oid in range(len(L.catalog))]
    objects += [(NONE_U8, f) for f in itertools.product(*[[*range(c), UNKNOWN] for c in L.object_cards])]
    actions = list(itertools.product(*[[*range(c), UNKNOWN] for c in L.action_cards]))
    known = list(itertools.product(*[range(c) for c in L.action_cards]))
    out = []
    for j, (oid, feats) in enumerate(objects):
        for net in nets:
            seq = rng.randrange(256)
            out += [(base_id + off, 8, _frame(seq, net, oid, feats)) for off in (1, 2, 3)]
            out += [(base_id, 8, _frame(seq, net, oid, feats + act)) for act in actions]
        if getattr(table, "has_intervals", False):   # INTERVAL (MISFIT bit): one network
            net = nets[j % len(nets)]                 # per object, in turn, for the cost
            out += [(base_id + 6, 8, _frame(rng.randrange(256), net, oid, feats + act))
                    for act in actions]
        out += [(base_id + 5, 8, _frame(rng.randrange(256), rng.randrange(256), oid, feats + act))
                for act in known]
        if getattr(table, "has_next", False):    # NEXT: every mode, on every network
            for net in nets:
                out += [(base_id + 7, 8, (int.from_bytes(_frame(rng.randrange(256), net, oid, feats),
                                                         "little") | mode << 60).to_bytes(8, "little"))
                        for mode in range(3)]
    if getattr(table, "has_next", False):        # NEXT_SET: windows of candidates
        for _ in range(60):
            first = rng.randrange(max(len(L.catalog), 1))
            width = min(32, len(L.catalog) - first)
            mask = rng.randrange(1, 1 << width)
            out.append((base_id + 8, 8, bytes((rng.randrange(256), rng.choice(nets),
                                               rng.randrange(3), first)) + mask.to_bytes(4, "little")))
    out += [(base_id + INFO, 8, bytes((s, *rng.randbytes(7)))) for s in (0, 0x40, 255)]
    return out


def random_frames(table, base_id: int, n: int, seed: int):
    """``n`` seeded frames that hit every branch: ids in and around the request range, most
    8 bytes long, fields mixing valid codes, unknowns and out-of-range values."""
    rng = random.Random(seed)
    L = Layout.from_schema(table.schema)
    cards = list(L.object_cards) + list(L.action_cards)
    n_nets, n_cat = len(table.networks), len(L.catalog)
    out = []
    for _ in range(n):
        x = rng.random()
        if x < 0.80:
            off = rng.choice((0, 0, 0, 1, 2, 3, 4, 5, 7, 8))
        elif x < 0.92:
            off = rng.randrange(0x06, 0x20)
        else:
            off = rng.choice((-1, -0x10, 0x20, 0x21, rng.randrange(-base_id, 0x800 - base_id)))
        can_id = min(max(base_id + off, 0), 0x7FF)
        dlc = 8 if rng.random() < 0.9 else rng.randrange(0, 9)
        y = rng.random()
        net = NONE_U8 if y < 0.4 else rng.randrange(n_nets) if y < 0.8 else rng.randrange(256)
        y = rng.random()
        oid = NONE_U8 if y < 0.5 else rng.randrange(max(n_cat, 1)) if y < 0.8 else rng.randrange(256)
        nibbles = []
        for k in range(10):
            y = rng.random()
            if k >= len(cards) or y < 0.1:
                nibbles.append(rng.randrange(16))
            elif y < 0.3 or (oid != NONE_U8 and k < len(L.object_cards) and y < 0.9):
                nibbles.append(UNKNOWN)
            else:
                nibbles.append(rng.randrange(cards[k]))
        out.append((can_id, dlc, _frame(rng.randrange(256), net, oid, nibbles)))
    return out


# --- block kinds beyond format 1 (interval, and one the runtime has never heard of) ----------

def with_extra_kinds(contents, seed: int = 0):
    """``contents`` plus an ``interval`` block (rows of 2 u16 lo <= hi over object x action,
    every network) and a ``mystery`` block (rows of 2 u32 over the object axes but the
    first, dropped; network 0 only), as format 2 may add them."""
    import copy
    import dataclasses
    rng = random.Random(seed)
    p = copy.deepcopy(contents.payload)
    sp = p["space"]
    n_o, n_a = sp["n_object_points"], sp["n_action_points"]
    st = [s * n_a for s in sp["object_strides"]] + list(sp["action_strides"])
    iv = []
    for _ in range(n_o * n_a):
        lo = rng.randrange(65536)
        iv.append((lo, rng.randrange(lo, 65536)))
    kept = sp["object_strides"][0]          # rows over the object axes but the first
    m_st = [0] + list(sp["object_strides"][1:])
    mystery = tuple((rng.randrange(1 << 32), rng.randrange(70000)) for _ in range(kept))
    ref_iv, ref_m = len(p["blocks"]), len(p["blocks"]) + 1
    p["blocks"].append({"kind": "interval", "dtype": "u16", "strides": st, "data": b""})
    p["blocks"].append({"kind": "mystery", "dtype": "u32", "strides": m_st, "data": b""})
    for k, net in enumerate(p["networks"]):
        net["blocks"]["interval"] = ref_iv
        if k == 0:
            net["blocks"]["mystery"] = ref_m
    return dataclasses.replace(contents, payload=p, rows=contents.rows + (tuple(iv), mystery))


def expected_rows(contents, kinds) -> bytes:
    """What the harness's ``rows`` section writes, from the payload's strides and rows."""
    p = contents.payload
    sp = p["space"]
    n_obj = len(sp["object_strides"])
    obj_ext = _ext_cards(sp["n_object_points"], sp["object_strides"])
    act_ext = _ext_cards(sp["n_action_points"], sp["action_strides"])
    out = bytearray()
    for net in p["networks"]:
        for kind in kinds:
            ref = net["blocks"].get(kind)
            if ref is None:
                out += struct.pack("<I", 0xFFFFFFFF)
                continue
            st = p["blocks"][ref]["strides"]
            rows = contents.rows[ref]
            acts = [()] if len(st) == n_obj else list(itertools.product(*map(range, act_ext)))
            for oc in itertools.product(*map(range, obj_ext)):
                for ac in acts:
                    row = rows[sum(s * c for s, c in zip(st, oc + ac))]
                    row = row if isinstance(row, tuple) else (row,)
                    out += struct.pack(f"<{len(row)}I", *row)
    return bytes(out)


def _ext_cards(n_points: int, strides) -> list[int]:
    cards, above = [], n_points
    for s in strides:
        cards.append(above // s)
        above = s
    return cards


def interval_answers(table, contents, frames, base_id: int) -> list[list[tuple[int, bytes]]]:
    """The INTERVAL message as the format-2 protocol change specifies it (request = STABILITY's layout; answer on
    0x16: seq, status, lo u16, hi u16, support u16 saturating), built from the bridge's own
    STABILITY answer to the same payload (its checks and status) and the interval rows."""
    p = contents.payload
    stab = python_answers(table, [(base_id, d, data) for _, d, data in frames], base_id)
    out = []
    for (_, _, data), ans in zip(frames, stab):
        (can_id, payload), = ans
        if can_id == base_id + 0x1F:          # the same refusal, about request 6
            out.append([(can_id, payload[:2] + b"\x06" + payload[3:])])
            continue
        w = int.from_bytes(data, "little")
        net = table.default_network if data[1] == NONE_U8 else data[1]
        if data[2] != NONE_U8:
            o = table.object_index(table.schema.catalog[list(table.schema.catalog)[data[2]]])
        else:
            o = table.object_index([None if (w >> (24 + 4 * k)) & 15 == UNKNOWN else (w >> (24 + 4 * k)) & 15
                                    for k in range(len(table.schema.object_vars))])
        n_obj = len(table.schema.object_vars)
        a = table.action_index([None if (w >> (24 + 4 * (n_obj + k))) & 15 == UNKNOWN
                                else (w >> (24 + 4 * (n_obj + k))) & 15
                                for k in range(len(table.schema.action_vars))])
        lo, hi = contents.rows[p["networks"][net]["blocks"]["interval"]][o * table.n_action_points + a]
        sup = min(table.support_raw(o, a, net), 0xFFFF)
        out.append([(base_id + 0x16, struct.pack("<BBHHH", data[0], payload[1], lo, hi, sup))])
    return out
