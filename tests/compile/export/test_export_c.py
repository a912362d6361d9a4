"""``graspaff export-c``: the generated C answers every point and every frame byte for byte
as the Python runtime and the CAN bridge do, builds warning-free (host gcc and, when
installed, arm-none-eabi-gcc for Cortex-M4 -Os), uses no library call, no RAM, no recursion.

The C harness (``tests/support/c/export_harness.c``) is compiled once per table (module fixtures)
and only calls the generated API; the references are the runtime's own lookups, its query
API by codes, and :class:`~graspaff.runtime.transport.can_bridge.BridgeCore` over a
:class:`~graspaff.runtime.protocol.responder.Responder`. INFO is compared against a reference written
from the two-frame INFO_RESP specification of the format-2 protocol change
(``export_c_support.info_reference``), since the Python side of that change lands separately.

Tables: the shipped grasp table (5 networks), the protocol tests' synthetic grasp table
(every flag: ties, novel points), and a non-grasp schema built here by the compiler
(3 features of 3/2/4 states, 2 action variables -> 6 actions in 2 PDA frames, a 4-state goal
that travels as u8, a second effect), served on another base id.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

import export_c_support as S
from graspaff.compiler.emit.export_c import generate
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import Table, default_table_path
from helpers import schema_toml
from misfit_support import flagged_table

HOST = S.compiler()

OTHER_SCHEMA = schema_toml(
    "push3",
    [("mass", "object", ["light", "medium", "heavy"]), ("base", "object", ["flat", "round"]),
     ("size", "object", ["s", "m", "l", "xl"]),
     ("push", "action", ["low", "mid", "high"]), ("angle", "action", ["left", "right"]),
     ("outcome", "effect", ["slid", "tipped", "still", "fell"]),
     ("noise", "effect", ["quiet", "loud"])],
    goal="outcome", state="slid", weights={"slid": 2, "tipped": -1, "still": 0, "fell": -2},
    objects={"box": ["heavy", "flat", "l"], "ball": ["light", "round", "s"],
             "can": ["medium", "round", "m"]})


class Built:
    """A table, its export and the harness built against it."""

    def __init__(self, folder: Path, table_bytes: bytes, prefix: str, base_id: int = 0x600,
                 contents=None, next_trial: bool = False, intervals: bool = True):
        self.contents = contents or fmt.decode_table(table_bytes)
        table = Table(self.contents)
        # the reference: the table as the export answers it (with or without NEXT, INTERVAL)
        plain = (next_trial or not table.has_next) and (intervals or not table.has_intervals)
        self.table = table if plain else S.WithoutNext(table, next_trial=next_trial,
                                                       intervals=intervals)
        self.base_id, self.prefix = base_id, prefix
        self.export = generate(self.contents, prefix, next_trial=next_trial, intervals=intervals)
        from graspaff.compiler.emit.export_c import write_export
        write_export(self.export, folder)
        self.folder = folder
        self.exe = S.build_harness(HOST, folder, prefix,
                                   base_id=None if base_id == 0x600 else base_id)


def _other_table_bytes(tmp: Path) -> bytes:
    from graspaff.compiler import tabulate as B
    from graspaff.schema import load_schema
    (tmp / "push3.toml").write_text(OTHER_SCHEMA)
    rng = np.random.default_rng(5)
    rows = ["mass,base,size,push,angle,outcome,noise"]
    for _ in range(400):
        m, b, s, p, a = (int(rng.integers(0, c)) for c in (3, 2, 4, 3, 2))
        w = np.array([1 + p, 1 + b + a, 1 + m, 0.5 + s / 2])
        rows.append(f"{m + 1},{b + 1},{s + 1},{p + 1},{a + 1},{rng.choice(4, p=w / w.sum()) + 1},"
                    f"{rng.integers(1, 3)}")
    (tmp / "push3.csv").write_text("\n".join(rows) + "\n")
    B.rebuild(tmp / "push3.msgpack", B.BuildSettings(networks=("dp", "k2", "en"), default="k2",
                                                     built_at=1_765_584_000),
              data=tmp / "push3.csv", schema=load_schema(tmp / "push3.toml"))
    # chosen misfit flags (the compiler's rule may flag none on these trials): a different
    # set per network, so the C's per-network key runs and its binary search are exercised
    data, _, _ = flagged_table((tmp / "push3.msgpack").read_bytes(), n=9, seed=3)
    return data


@pytest.fixture(scope="module")
def bundled(tmp_path_factory):
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    return Built(tmp_path_factory.mktemp("bundled"), default_table_path().read_bytes(), "grasp")


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    from proto_support import synthetic_table_bytes
    return Built(tmp_path_factory.mktemp("synthetic"), synthetic_table_bytes(seed=23, n_networks=3),
                 "syn", base_id=0x7E0)


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    tmp = tmp_path_factory.mktemp("other")
    return Built(tmp / "c", _other_table_bytes(tmp), "push3", base_id=0x100, next_trial=True)


@pytest.fixture(scope="module")
def bundled_default(tmp_path_factory):
    """The shipped table exported as `graspaff export-c` does by default: no INTERVAL, no NEXT."""
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    return Built(tmp_path_factory.mktemp("bundled-default"), default_table_path().read_bytes(),
                 "graspd", intervals=False)


@pytest.fixture(scope="module")
def bundled_next(tmp_path_factory):
    """The shipped table exported with --next-trial (NEXT and NEXT_SET in C)."""
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    return Built(tmp_path_factory.mktemp("bundled-next"), default_table_path().read_bytes(),
                 "graspn", next_trial=True)


@pytest.fixture(scope="module")
def extended(tmp_path_factory):
    """The synthetic table plus an interval kind and an unknown one (format 2 style)."""
    if HOST is None:
        pytest.skip("no host C compiler (gcc) on this machine")
    from proto_support import synthetic_table_bytes
    contents = S.with_extra_kinds(fmt.decode_table(synthetic_table_bytes(seed=4, n_networks=2)), seed=9)
    return Built(tmp_path_factory.mktemp("extended"), b"", "ext", base_id=0x200, contents=contents)


TABLES = ["bundled", "synthetic", "other", "bundled_next"]


@pytest.mark.parametrize("which", TABLES)
def test_every_point_answers_as_the_runtime(which, request):
    b = request.getfixturevalue(which)
    got = S.run(b.exe, "points")
    want_ext = S.expected_points(b.table, by_codes=False)
    want_codes = S.expected_points(b.table, by_codes=True)
    assert len(got) == len(want_ext) + len(want_codes)
    assert got[:len(want_ext)] == want_ext, "lookups by extended index differ"
    assert got[len(want_ext):] == want_codes, "lookups by codes differ"


@pytest.mark.parametrize("which", TABLES)
def test_every_valid_frame_answers_as_the_bridge(which, request):
    b = request.getfixturevalue(which)
    frames = S.valid_frames(b.table, b.base_id, random.Random(11))
    got, want = S.c_answers(b.exe, frames), S.python_answers(b.table, frames, b.base_id)
    bad = [(f, g, w) for f, g, w in zip(frames, got, want) if g != w]
    assert not bad, f"{len(bad)} of {len(frames)} frames differ, first: {bad[0]}"
    # the frames really were valid ones: no refusal among the answers
    assert all(can_id != b.base_id + 0x1F for ans in got for can_id, _ in ans)


@pytest.mark.parametrize("which,seed,n", [("bundled", 1, 100_000), ("synthetic", 2, 30_000),
                                          ("other", 3, 100_000), ("bundled_default", 4, 30_000)])
def test_random_frames_answer_as_the_bridge(which, seed, n, request):
    b = request.getfixturevalue(which)
    frames = S.random_frames(b.table, b.base_id, n, seed)
    got, want = S.c_answers(b.exe, frames), S.python_answers(b.table, frames, b.base_id)
    bad = [(f, g, w) for f, g, w in zip(frames, got, want) if g != w]
    assert not bad, f"{len(bad)} of {len(frames)} frames differ, first: {bad[0]}"
    # every kind of answer and every refusal code the C can give occurred
    offsets = {can_id - b.base_id for ans in want for can_id, _ in ans}
    assert offsets >= {0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x1F}
    codes = {p[1] for ans in want for can_id, p in ans if can_id == b.base_id + 0x1F}
    assert codes == {1, 2, 3, 4, 6}
    assert sum(not ans for ans in want) > 1000      # ids that are not requests: no answer


def test_status_flags_all_occur(synthetic):
    """The synthetic table makes every flag happen in the C answers (ties, novel points)."""
    frames = S.valid_frames(synthetic.table, synthetic.base_id, random.Random(5))
    flags = 0
    for ans in S.c_answers(synthetic.exe, frames):
        for can_id, p in ans:
            if can_id - synthetic.base_id in (0x10, 0x12, 0x13):
                flags |= p[1] & 0x0F
            elif can_id - synthetic.base_id == 0x11:
                flags |= p[1] & 0x0F
    assert flags == 0x0F


def test_info_is_the_two_frame_layout(bundled, bundled_next):
    """INFO_RESP per the protocol change, spelled out byte by byte for the shipped table."""
    (ans,) = S.c_answers(bundled.exe, [(0x604, 8, bytes((0x40, 1, 2, 3, 4, 5, 6, 7)))])
    schema = bytes.fromhex(bundled.table.provenance["schema_sha256"])
    assert ans == [(0x614, bytes((0x40, 0x02, 5, 0, 0, 0, 0, 0))),          # version 2, 5 nets, default 0, built 0
                   (0x614, bytes((0x40, 0x11)) + schema[:4] + bundled.table.checksum[:2])]  # intervals
    (ans,) = S.c_answers(bundled_next.exe, [(0x604, 8, bytes((0x40, 1, 2, 3, 4, 5, 6, 7)))])
    assert ans[1] == (0x614, bytes((0x40, 0x15)) + schema[:4] + bundled.table.checksum[:2])  # + next
    assert schema[:4] == bytes.fromhex("407a7688")
    (short,) = S.c_answers(bundled.exe, [(0x604, 3, bytes((0x41, 0, 0)))])
    assert short == [(0x61F, bytes((0x41, 2, 4, 0xFF, 3, 0, 0, 0)))]


def test_protocol_md_examples(bundled, bundled_next):
    """The refusal examples of PROTOCOL.md, as the C answers them (layouts are exact there),
    and its NEXT examples as the --next-trial export answers them."""
    cases = [((0x600, 8, "33FFFF01010202 00"), "33030009 02000000"),
             ((0x601, 8, "3407 05FFFF0F0000"), "34040101 07000000"),
             ((0x609, 8, "35000000 00000000"), "35 01 09 FF 09 00 00 00"),
             ((0x600, 4, "36FF08FF"), "36 02 00 FF 04 00 00 00"),
             ((0x602, 8, "38FF1EFFFF0F0000"), "38 06 02 02 1E 00 00 00")]
    frames = [(i, d, bytes.fromhex(h.replace(" ", ""))) for (i, d, h), _ in cases]
    got = S.c_answers(bundled.exe, frames)
    assert got == [[(0x61F, bytes.fromhex(w.replace(" ", "")))] for _, w in cases]
    nxt = [((0x607, "60FF05FFFF0F0010"), (0x617, "6008060513890000")),
           ((0x607, "62FFFF01F00F0010"), (0x617, "620E00FF14120000")),
           ((0x608, "63FF0100FFFF1F00"), (0x618, "6308031313DC0000"))]
    got = S.c_answers(bundled_next.exe, [(i, 8, bytes.fromhex(h)) for (i, h), _ in nxt[:3]])
    assert got == [[(i, bytes.fromhex(h))] for _, (i, h) in nxt[:3]]
    (ans,) = S.c_answers(bundled.exe, [(0x607, 8, bytes.fromhex(nxt[0][0][1]))])
    assert ans == [(0x61F, bytes.fromhex("60 01 07 FF 07 00 00 00".replace(" ", "")))]


def test_api_edge_cases(bundled, other):
    for b in (bundled, other):
        lines = dict(line.split(" ", 1) for line in S.run(b.exe, "errors").decode().splitlines())
        t = b.table
        assert lines == {
            "stability_bad_network": "4", "stability_bad_object": "3", "stability_bad_action": "3",
            "support_bad_network": "4", "pda_bad_object": "3", "pda_bad_network": "4",
            "object_code_at_card": "3", "action_code_at_card": "3", "stability_codes_bad": "3",
            "catalog_past_end": "6", "known_action_past_end": "3",
            "known_action_last": f"0 {t.action_index(t.n_actions - 1)}",
            "row_bad_kind": "8", "row_len_bad_kind": "0",
            "schema_matches": "1", "schema_differs": "0",
            "handle_short_buffer": "-1", "handle_null_out": "-1", "handle_response_id": "0",
            "handle_below_base": "0", "handle_empty_no_data": "1"}


def test_other_schema_uses_its_own_layout(other):
    t = other.table
    assert (t.n_object_points, t.n_action_points, t.n_actions, len(t.schema.goal_states)) == (60, 12, 6, 4)
    h = (other.folder / "push3.h").read_text()
    for line in ("#define PUSH3_N_OUTCOMES 4u", "#define PUSH3_PDA_FRAMES 2u", "PUSH3_OUTCOME_FELL = 3",
                 "PUSH3_ACTION_HIGH_RIGHT = 5", "PUSH3_OBJECT_CAN = 2", "PUSH3_NET_EN = 2"):
        assert line in h
    assert "grasp" not in h.lower() or "graspaff" in h.lower()
    # a 4-state goal travels as u8: round(raw * 255 / 65535), from the bridge's own answer above
    (ans,) = S.c_answers(other.exe, [(0x100, 8, bytes((7, 0xFF, 0, 0xFF, 0xFF, 0xFF, 0, 0)))])
    raw = t.stability_raw(t.object_index("box"), t.action_index(0), t.default_network)
    u8 = bytes(ans[0][1][2:6])
    assert sum(u8) == 255                          # a distribution on the wire too
    assert all(abs(c - v * 255 / 65535) < 1 for c, v in zip(u8, raw))


def test_generic_kinds_and_interval(extended):
    """Kinds beyond format 1: an interval block is served on request 0x06 (the format-2
    layout) and announced in INFO; an unknown kind is still exported and readable."""
    b = extended
    assert b.export.kinds == ("stability", "support", "pda", "pea", "interval", "mystery")
    h = (b.folder / "ext.h").read_text()
    assert "#define EXT_HAS_INTERVAL 1" in h and "int ext_interval_ext(" in h
    assert "int ext_mystery_ext(unsigned net, uint32_t obj_ext, uint32_t *out);" in h
    assert S.run(b.exe, "rows") == S.expected_rows(b.contents, b.export.kinds)
    rng = random.Random(8)
    frames = [(b.base_id + 6, d, data) for i, d, data in S.valid_frames(b.table, b.base_id, rng)
              if i == b.base_id]
    frames += [(b.base_id + 6, d, data) for _, d, data in S.random_frames(b.table, b.base_id, 20_000, 8)]
    got, want = S.c_answers(b.exe, frames), S.interval_answers(b.table, b.contents, frames, b.base_id)
    bad = [(f, g, w) for f, g, w in zip(frames, got, want) if g != w]
    assert not bad, f"{len(bad)} of {len(frames)} differ, first: {bad[0]}"
    (info,) = S.c_answers(b.exe, [(b.base_id + 4, 8, bytes(8))])
    assert info[1][1][1] == 0x11                 # frame 1: intervals stored | index 1 << 4
    # the other requests still answer as the bridge does
    rest = S.random_frames(b.table, b.base_id, 5000, 9)
    rest = [f for f in rest if f[0] != b.base_id + 6]
    assert S.c_answers(b.exe, rest) == S.python_answers(b.table, rest, b.base_id)


def test_the_default_export_leaves_intervals_out_and_says_so(bundled_default, bundled):
    """Without --intervals the C keeps no interval block, answers INTERVAL UNKNOWN_MESSAGE
    (as the bridge over the same table without intervals) and INFO clears bit 0."""
    assert "interval" not in bundled_default.export.kinds and "interval" in bundled.export.kinds
    assert bundled_default.export.data_bytes < bundled.export.data_bytes
    frames = [(bundled_default.base_id + 0x06, 8, bytes([7, 0xFF, 0, 0xFF, 0xFF, 0x0F, 0, 0]))]
    got = S.c_answers(bundled_default.exe, frames)
    assert got == S.python_answers(bundled_default.table, frames, bundled_default.base_id)
    (can_id, data), = got[0]
    assert can_id == bundled_default.base_id + 0x1F and data[1] == 1    # UNKNOWN_MESSAGE


def test_interval_answers_carry_the_misfit_bit(other, bundled):
    """INTERVAL_RESP's bit 2 is MISFIT in the C as in the bridge: set at every flagged entry
    of every network, clear at the other actions of the same objects and with an unknown;
    the shipped table exports one key per flagged entry of a network with flags of its own
    (networks with the same flags share a run)."""
    t = other.table
    assert other.export.misfit_keys == sum(t.misfit_count(k) for k in range(len(t.networks))) > 0
    b = bundled.table
    runs = {tuple(b.misfit_entries(k)) for k in range(len(b.networks))}
    assert bundled.export.misfit_keys == sum(len(r) for r in runs) > 0
    h = (other.folder / "push3.h").read_text()
    assert "int push3_misfit_ext(unsigned net, uint32_t obj_ext, uint32_t act_ext, uint8_t *out);" in h
    frames, want = [], []
    for net in range(len(t.networks)):
        for o in range(t.n_object_points):
            oc = t.ext_codes(o, "object")
            for a in range(t.n_action_points):
                ac = t.ext_codes(a, "action")
                nib = [15 if c is None else c for c in oc + ac]
                frames.append((other.base_id + 6, 8, S._frame(net, net, 0xFF, nib)))
                want.append(t.misfit_raw(o, a, net))
                if want[-1]:
                    assert None not in oc + ac
    got = S.c_answers(other.exe, frames)
    assert [bool(ans[0][1][1] & 0x04) for ans in got] == want
    assert sum(want) == other.export.misfit_keys
    assert got == S.python_answers(t, frames, other.base_id)
