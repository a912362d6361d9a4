"""The table format module and the writer's fixed-point / projection steps."""

from __future__ import annotations

import math
import re
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from graspaff.compiler.emit.tables import NetworkArrays, project, quantize, table_bytes, table_payload
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import loads_table

PROV = {"trials_sha256": "0" * 64, "n_trials": 0, "compiler_version": "test", "params": {},
        "seed": 0, "built_at": 0}


def random_arrays(schema, rng, name="r", dirichlet=1.0, support_max=50) -> NetworkArrays:
    """Random but valid full-space arrays (rows on the simplex), independent of any model."""
    eo = tuple(schema.cards[i] + 1 for i in schema.object_vars)
    ea = tuple(schema.cards[i] + 1 for i in schema.action_vars)
    r, na = schema.cards[schema.goal_index], schema.n_actions()
    return NetworkArrays(
        name=name, method="random",
        stability=rng.dirichlet([dirichlet] * r, size=eo + ea),
        support=rng.integers(0, support_max, size=eo + ea),
        pda=rng.dirichlet([dirichlet] * na, size=eo), pea=rng.dirichlet([dirichlet] * na, size=eo))


# --- fixed point ----------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1), st.floats(0.05, 5.0))
def test_quantize_rows_sum_to_scale_and_stay_within_one_unit(r, seed, alpha):
    p = np.random.default_rng(seed).dirichlet([alpha] * r, size=64)
    q = quantize(p)
    assert q.dtype.kind == "i" and (q >= 0).all()
    assert (q.sum(axis=-1) == fmt.SCALE).all()
    assert np.abs(q - p * fmt.SCALE).max() < 1 + 1e-6


def test_quantize_is_largest_remainder_with_ties_to_the_lower_index():
    # 1/8 * 65535 = 8191.875 each: seven units are missing, the first seven get them.
    q = quantize(np.full((1, 8), 1 / 8))
    assert q.tolist() == [[8192] * 7 + [8191]]
    # Float noise must not decide a tie: 0.3 * 65535 = 19660.5 twice, one spare unit. The
    # second entry is larger by float noise only (0.1 + 0.2 != 0.3), so the lower index wins.
    q = quantize(np.array([[0.3, 0.1 + 0.2, 0.4]]))
    assert q.tolist() == [[19661, 19660, 26214]]
    # The same two rows with the noise on the other entry: the same answer.
    assert quantize(np.array([[0.1 + 0.2, 0.3, 0.4]])).tolist() == [[19661, 19660, 26214]]
    # The largest remainder wins the spare unit regardless of position.
    q = quantize(np.array([[0.30000, 0.30001, 0.39999]]))
    x = np.array([0.30000, 0.30001, 0.39999]) * fmt.SCALE
    assert q.sum() == fmt.SCALE and np.abs(q - x).max() < 1


def test_quantize_refuses_bad_rows():
    with pytest.raises(ValueError):
        quantize(np.array([[0.5, -0.1, 0.6]]))
    with pytest.raises(ValueError):
        quantize(np.array([[0.0, 0.0]]))
    with pytest.raises(ValueError):
        quantize(np.array([[np.nan, 1.0]]))


# --- projection ------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 4), min_size=1, max_size=5), st.data())
def test_project_drops_exactly_the_constant_axes(shape, data):
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    const = [data.draw(st.booleans()) for _ in shape]
    small = [1 if c else n for n, c in zip(shape, const)]
    base = rng.integers(0, 1000, size=tuple(small) + (3,))
    q = np.broadcast_to(base, tuple(shape) + (3,)).copy()
    kept, reduced = project(q, len(shape))
    # Lossless: the reduced block, broadcast back, is the original.
    expand = reduced.reshape(tuple(shape[k] if k in kept else 1 for k in range(len(shape))) + (3,))
    assert np.array_equal(np.broadcast_to(expand, q.shape), q)
    # Every planted constant axis (or one of length 1) is dropped; a varying one never is.
    for k, n in enumerate(shape):
        varies = not np.array_equal(q, np.broadcast_to(np.take(q, [0], axis=k), q.shape))
        assert (k in kept) == varies


def test_c_strides():
    assert fmt.c_strides([5, 3, 4, 4, 4]) == [192, 64, 16, 4, 1]
    assert fmt.c_strides([5, 3]) == [3, 1]
    assert fmt.c_strides([]) == []


# --- canonical packing and the container -----------------------------------------------------

def test_canonical_sorts_keys_and_converts_numpy_scalars():
    a = fmt.canonical({"b": (1, np.int64(2)), "a": {"y": np.float64(0.5), "x": True}})
    assert list(a) == ["a", "b"] and list(a["a"]) == ["x", "y"]
    assert a["b"] == [1, 2] and type(a["b"][1]) is int and type(a["a"]["y"]) is float
    assert msgpack.packb(fmt.canonical({"b": 1, "a": 2})) == msgpack.packb(fmt.canonical({"a": 2, "b": 1}))
    with pytest.raises(ValueError, match="non-finite"):
        fmt.canonical({"x": float("nan")})
    with pytest.raises(ValueError, match="cannot store"):
        fmt.canonical({"x": object()})
    with pytest.raises(ValueError, match="keys"):
        fmt.canonical({1: 2})


def test_encode_decode_roundtrip_and_container_layout(schema):
    rng = np.random.default_rng(1)
    nets = [random_arrays(schema, rng, "a"), random_arrays(schema, rng, "b")]
    data = table_bytes(schema, nets, default="b", provenance=PROV)
    box = msgpack.unpackb(data, raw=False)
    assert list(box) == ["format", "version", "sha256", "payload"]  # header first
    assert box["format"] == fmt.FORMAT_NAME and box["version"] == fmt.FORMAT_VERSION
    assert box["sha256"] == fmt.payload_digest(box["payload"])
    contents = fmt.decode_table(data)
    assert contents.version == fmt.FORMAT_VERSION == 2 and contents.sha256 == box["sha256"] and contents.size == len(data)
    assert contents.payload["default_network"] == 1
    # Same content -> same bytes; different content -> different bytes.
    assert table_bytes(schema, nets, default="b", provenance=PROV) == data
    assert table_bytes(schema, nets, default="a", provenance=PROV) != data


def test_random_blocks_do_not_project_and_are_shared_when_identical(schema):
    rng = np.random.default_rng(2)
    a = random_arrays(schema, rng, "a")
    twin = NetworkArrays("twin", "random", a.stability, a.support, a.pda, a.pea)
    p = table_payload(schema, [a, twin], provenance=PROV)
    assert len(p["blocks"]) == 4  # the twin shares all four blocks
    n_obj = len(schema.object_vars)
    stab = p["blocks"][p["networks"][0]["blocks"]["stability"]]
    assert stab["axes"] == list(range(n_obj + len(schema.action_vars)))
    assert len(stab["data"]) == 960 * 15 * 3 * 2


def test_writer_refuses_wrong_shapes_and_names(schema):
    rng = np.random.default_rng(3)
    a = random_arrays(schema, rng, "a")
    bad = NetworkArrays("a", "x", a.stability[:-1], a.support, a.pda, a.pea)
    with pytest.raises(ValueError, match="stability has shape"):
        table_payload(schema, [bad], provenance=PROV)
    with pytest.raises(ValueError, match="duplicate"):
        table_payload(schema, [a, a], provenance=PROV)
    with pytest.raises(ValueError, match="default network"):
        table_payload(schema, [a], default="zz", provenance=PROV)
    with pytest.raises(ValueError, match="at least one"):
        table_payload(schema, [], provenance=PROV)


def test_large_support_counts_switch_to_u32(schema):
    rng = np.random.default_rng(4)
    a = random_arrays(schema, rng, "a", support_max=10)
    big = NetworkArrays("a", "x", a.stability, a.support * 0 + 70000 + a.support, a.pda, a.pea)
    p = table_payload(schema, [big], provenance=PROV)
    sup = p["blocks"][p["networks"][0]["blocks"]["support"]]
    assert sup["dtype"] == "u32"
    t = loads_table(fmt.encode_table(p))
    assert t.support_raw(5, 3, 0) == int(big.support.reshape(960, 15)[5, 3])


def test_format_md_matches_the_module():
    text = (Path(fmt.__file__).parents[2] / "FORMAT.md").read_text()
    assert f"`{fmt.FORMAT_NAME}`" in text and f"version {fmt.FORMAT_VERSION}" in text
    assert str(fmt.SCALE) in text and fmt.PROB_DTYPE in text
    for kind in fmt.BLOCK_KINDS:
        assert f"`{kind}`" in text
    from graspaff.runtime import errors
    for name in re.findall(r"`(\w+Error)`", text):
        assert hasattr(errors, name), name
    assert math.isclose(1 / fmt.SCALE, 1.5259e-05, rel_tol=1e-3)
