"""The per-entry misfit flag in the table format: the sparse ``misfit`` block, its reader, and
tables built before it (FORMAT.md, "Misfit")."""

from __future__ import annotations

import itertools

import msgpack
import numpy as np
import pytest

from conformance.generate import random_schema
from graspaff.compiler.emit.tables import (NetworkArrays, misfit_keys, table_bytes,
                                           table_payload)
from graspaff.compiler.infer.misfit import Misfit
from graspaff.runtime.errors import CorruptTableError, QueryError
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import loads_table

PROV = {"trials_sha256": "0" * 64, "n_trials": 0, "compiler_version": "test", "params": {},
        "seed": 0, "built_at": 0}


def action_first_schema():
    """A generated non-grasp schema with an action variable declared before every object."""
    s = random_schema(7, order="action_first")
    assert min(s.action_vars) < min(s.object_vars)
    return s


def arrays(schema, rng, name="r", *, interval=True, misfit=None) -> NetworkArrays:
    """Random but valid full-space arrays; an interval that holds the goal state's answer."""
    eo = tuple(schema.cards[i] + 1 for i in schema.object_vars)
    ea = tuple(schema.cards[i] + 1 for i in schema.action_vars)
    r, na = schema.cards[schema.goal_index], schema.n_actions()
    stab = rng.dirichlet([1.0] * r, size=eo + ea)
    p = stab[..., schema.goal_state]
    iv = np.stack([p * 0.5, p + (1 - p) * 0.5], axis=-1) if interval else None
    return NetworkArrays(name=name, method="random", stability=stab,
                         support=rng.integers(0, 9, size=eo + ea),
                         pda=rng.dirichlet([1.0] * na, size=eo),
                         pea=rng.dirichlet([1.0] * na, size=eo), interval=iv,
                         misfit=misfit)


def known_points(schema):
    cards = [schema.cards[i] for i in schema.object_vars + schema.action_vars]
    return list(itertools.product(*[range(c) for c in cards]))


def chosen(schema, k=5, seed=0):
    pts = known_points(schema)
    rng = np.random.default_rng(seed)
    return tuple(sorted(pts[i] for i in rng.choice(len(pts), size=min(k, len(pts)), replace=False)))


def split(schema, point):
    n = len(schema.object_vars)
    return list(point[:n]), list(point[n:])


@pytest.mark.parametrize("which", ["grasp", "action_first"])
def test_flags_round_trip_exactly_and_nothing_else_is_flagged(schema, which):
    s = schema if which == "grasp" else action_first_schema()
    rng = np.random.default_rng(3)
    flagged = chosen(s, 7)
    m = Misfit(flagged, 40, 0.1, "test rule")
    t = loads_table(table_bytes(s, [arrays(s, rng, "a", misfit=m), arrays(s, rng, "b", misfit=())],
                                provenance=PROV))
    assert t.misfit_count("a") == len(flagged) and t.misfit_count("b") == 0
    assert t.misfit_entries("a") == tuple(sorted(
        (t.object_index(split(s, p)[0]), t.action_index(split(s, p)[1])) for p in flagged))
    assert t.misfit_entries("b") == ()
    for p in known_points(s):
        o, a = split(s, p)
        assert t.misfit(o, a, "a") is (p in flagged)
        assert t.misfit(o, a, "b") is False
    # a point with an unknown is never flagged, even next to a flagged one
    o, a = split(s, flagged[0])
    o[0] = None
    assert t.misfit(o, a, "a") is False
    assert t.misfit(split(s, flagged[0])[0], None, "a") is False


def test_the_block_is_sparse_sorted_keys(schema):
    rng = np.random.default_rng(4)
    flagged = chosen(schema, 3)
    p = table_payload(schema, [arrays(schema, rng, misfit=flagged[::-1] + flagged[:1])],
                      provenance=PROV)
    blk = p["blocks"][p["networks"][0]["blocks"]["misfit"]]
    assert set(blk) == {"kind", "dtype", "data"} and blk["dtype"] == "u32"
    keys = list(np.frombuffer(blk["data"], "<u4"))
    assert keys == sorted(keys) and len(keys) == 3     # repeated points stored once
    assert keys == misfit_keys(schema, flagged)
    # key = obj_ext * n_action_points + action_ext (codes in query-axis order)
    t = loads_table(table_bytes(schema, [arrays(schema, rng, misfit=flagged)], provenance=PROV))
    o, a = split(schema, flagged[0])
    assert keys[0] == t.object_index(o) * t.n_action_points + t.action_index(a)
    assert t.misfit_raw(t.object_index(o), t.action_index(a), 0) is True
    assert t.misfit_raw(t.object_index(o), t.action_index(a) + 1, 0) is False


def test_no_intervals_means_none_and_misfit_raw_refuses(schema):
    rng = np.random.default_rng(5)
    t = loads_table(table_bytes(schema, [arrays(schema, rng, "iv", misfit=()),
                                         arrays(schema, rng, "bare", interval=False)],
                                provenance=PROV))
    assert t.misfit([0] * 5, 0, "bare") is None and t.misfit([0] * 5, 0, "iv") is False
    with pytest.raises(QueryError, match="no credible intervals") as e:
        t.misfit_raw(0, 0, 1)
    assert e.value.field == "network"
    for bad in ((t.n_object_points, 0, 0), (0, t.n_action_points, 0), (0, 0, 2), (0, 0, 1.0),
                (-1, 0, 0), (0.0, 0, 0)):
        with pytest.raises(QueryError):
            t.misfit_raw(*bad)
    with pytest.raises(ValueError, match="misfit flags without intervals"):
        table_bytes(schema, [arrays(schema, rng, interval=False, misfit=())], provenance=PROV)


def test_a_table_written_before_the_flag_loads_and_flags_nothing(schema):
    # what the writer made before the misfit block: intervals, no misfit reference
    rng = np.random.default_rng(6)
    t = loads_table(table_bytes(schema, [arrays(schema, rng)], provenance=PROV))
    assert t.format_version == 2
    assert t.misfit([0] * 5, 0) is False and t.misfit_count() == 0


def test_writer_refuses_points_with_unknowns_or_wrong_length(schema):
    rng = np.random.default_rng(7)
    card0 = schema.cards[schema.object_vars[0]]
    for bad in ([(card0, 0, 0, 0, 0, 0, 0)], [(0, 0, 0)], [(-1, 0, 0, 0, 0, 0, 0)]):
        with pytest.raises(ValueError, match="misfit point"):
            table_bytes(schema, [arrays(schema, rng, misfit=bad)], provenance=PROV)


def _payload_with_keys(schema, keys, dtype="u32"):
    rng = np.random.default_rng(8)
    p = table_payload(schema, [arrays(schema, rng, misfit=())], provenance=PROV)
    ref = p["networks"][0]["blocks"]["misfit"]
    p["blocks"][ref] = {"kind": "misfit", "dtype": dtype, "data": fmt.encode_rows(keys, dtype)}
    return p


def test_loader_refuses_bad_keys(schema):
    n_a = 15
    good = 0 * n_a + 0
    unknown_obj = (4 * 192) * n_a            # shape = unknown (ext code 4)
    unknown_act = 0 * n_a + 2                # probe unknown (ext code 2 of the last action axis)
    cases = {"strictly increasing": [good, good], "below": [960 * 15],
             "unknown": [unknown_obj], "axis 6 unknown": [unknown_act]}
    for what, keys in cases.items():
        with pytest.raises(CorruptTableError, match=what):
            fmt.encode_table(_payload_with_keys(schema, keys))
    fmt.encode_table(_payload_with_keys(schema, [good, good + 1, good + 3], dtype="u64"))
    p = _payload_with_keys(schema, [good])
    p["blocks"][p["networks"][0]["blocks"]["misfit"]]["data"] = b"\x00\x00\x00"
    with pytest.raises(CorruptTableError, match="whole number"):
        fmt.encode_table(p)
    p = _payload_with_keys(schema, [good])
    del p["networks"][0]["blocks"]["interval"]
    with pytest.raises(CorruptTableError, match="without an interval"):
        fmt.encode_table(p)


def test_u64_keys_when_the_space_is_large():
    assert fmt.misfit_dtype(1 << 16, 1 << 16) == "u64"
    assert fmt.misfit_dtype((1 << 16) - 1, 1 << 16) == "u32"


def test_packed_tables_answer_the_same(schema, monkeypatch):
    from graspaff.runtime.table import _rows
    rng = np.random.default_rng(9)
    flagged = chosen(schema, 6)
    data = table_bytes(schema, [arrays(schema, rng, misfit=flagged)], provenance=PROV)
    monkeypatch.setattr(_rows, "TUPLE_BUDGET", 0)
    t = loads_table(data)
    assert t.packed
    for p in flagged:
        assert t.misfit(*split(schema, p)) is True
    assert sum(t.misfit(*split(schema, p)) for p in known_points(schema)) == len(flagged)
    assert msgpack.unpackb(data)["version"] == 2


def test_intervals_on_some_networks_only(schema):
    """The lookup path where only some networks store intervals (and so misfit flags):
    indices are checked exactly, and each error names its field."""
    rng = np.random.default_rng(10)
    flagged = chosen(schema, 2)
    bare, iv = arrays(schema, rng, "bare", interval=False), arrays(schema, rng, "iv", misfit=flagged)
    t = loads_table(table_bytes(schema, [bare, iv], provenance=PROV))
    assert not t.has_intervals
    o, a = t.object_index(split(schema, flagged[0])[0]), t.action_index(split(schema, flagged[0])[1])
    lo, hi = t.interval_raw(o, a, 1)
    want = iv.dense("interval", schema).reshape(t.n_object_points, t.n_action_points, 2)[o, a]
    assert abs(lo / t.scale - want[0]) <= 1 / t.scale and abs(hi / t.scale - want[1]) <= 1 / t.scale
    # index 0 is a valid object and action (the range checks start at 0, not 1)
    assert t.interval([0] * 5, [0, 0], "iv") == tuple(x / t.scale for x in t.interval_raw(0, 0, 1))
    assert t.misfit_raw(o, a, 1) is True and t.misfit_raw(0, 0, 1) is (0 in misfit_keys(schema, flagged))
    for fn in (t.interval_raw, t.misfit_raw):
        for args, field in (((0, 1.0, 1), "action"), ((1.0, 0, 1), "object"),
                            ((t.n_object_points, 0, 1), "object"), ((0, -1, 1), "action"),
                            ((0, 0, 2), "network")):
            with pytest.raises(QueryError) as e:
                fn(*args)
            assert e.value.field == field, (fn.__name__, args)
        with pytest.raises(QueryError, match="no credible intervals"):
            fn(0, 0, 0)
    assert t.block_axes("stability", "iv") == tuple(range(7))



def test_the_build_check_catches_flags_that_do_not_read_back(schema):
    """verify_table's misfit check: the stored flags must be exactly the computed ones."""
    import dataclasses
    from graspaff.compiler.emit.verify import TableVerifyError, _verify_misfit
    rng = np.random.default_rng(11)
    flagged = chosen(schema, 4)
    net = arrays(schema, rng, misfit=flagged)
    t = loads_table(table_bytes(schema, [net], provenance=PROV))
    _verify_misfit(t, net, schema, 0)                               # reads back: no error
    for other in (flagged[:3], flagged + chosen(schema, 1, seed=5), ()):
        if set(other) == set(flagged):
            continue
        with pytest.raises(TableVerifyError, match="misfit"):
            _verify_misfit(t, dataclasses.replace(net, misfit=other), schema, 0)
