"""The responder's compiled hot path (``fastpath.py``) against its reference path.

The reference is the codec (``decode_request`` -> messages -> ``encode_response``) that
``test_fuzz.py`` checks against the independent oracle; here every valid table query of two
tables, and random frames, must get byte-identical answers and identical counters from both
paths, and the fast path must really be the one answering valid queries.
"""

from __future__ import annotations

import itertools
import logging
import random

import pytest

from graspaff.runtime.protocol import fastpath as F
from graspaff.runtime.protocol import codec as P
from graspaff.runtime.protocol import responder as R
from graspaff.runtime.protocol.codec import Layout
from graspaff.runtime.protocol.responder import Responder

from proto_support import synthetic_table

L = Layout.default()


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_table(seed=23, n_networks=3)


@pytest.fixture(scope="module")
def shipped():
    from graspaff.runtime.table.lookup import default_table_path, load_table
    return load_table(default_table_path())


def _objects():
    """Every object part of a request: each catalog id, and each feature point (15 = unknown)."""
    for oid in range(len(L.catalog)):
        yield oid, (P.UNKNOWN,) * len(L.object_cards)
    for feats in itertools.product(*[list(range(c)) + [P.UNKNOWN] for c in L.object_cards]):
        yield P.NONE_U8, feats


def _frame(seq, net, oid, nibbles) -> bytes:
    word = seq | net << 8 | oid << 16
    for k, c in enumerate(nibbles):
        word |= c << (24 + 4 * k)
    return word.to_bytes(8, "little")


def _valid_frames(table, rng):
    nets = [P.NONE_U8, *range(len(table.networks))]
    actions = list(itertools.product(*[list(range(c)) + [P.UNKNOWN] for c in L.action_cards]))
    for oid, feats in _objects():
        for net in nets:
            seq = rng.randrange(256)
            for off in (P.PDA, P.PEA, P.BEST):
                yield off, _frame(seq, net, oid, feats)
            for act in actions:
                yield P.STABILITY, _frame(seq, net, oid, feats + act)


@pytest.mark.parametrize("which", ["synthetic", "shipped"])
def test_every_valid_query_gets_the_reference_answer(which, request, monkeypatch):
    table = request.getfixturevalue(which)
    ref = Responder(table, fast_path=False, cache_size=0)
    frames = list(_valid_frames(table, random.Random(3)))
    want = [ref.handle(off, data) for off, data in frames]
    fast = Responder(table, cache_size=0)
    fast.handle(P.INFO, bytes(8))      # builds the plan (INFO itself takes the reference path)

    def no_codec(*a, **k):
        raise AssertionError("a valid query reached the reference decoder")
    monkeypatch.setattr(R, "decode_request", no_codec)
    got = [fast.handle(off, data) for off, data in frames]
    assert got == want
    assert all(type(p) is bytes and len(p) == 8 for out in got for _, p in out)
    fast.counts.pop("InfoRequest")
    assert fast.counts == ref.counts
    # the flags that depend on the frame all occur
    status = {out[0][1][1] & 0x0F for out in got if out[0][0] != P.PDA + 0x10}
    assert {P.Status.NOVEL, P.Status.MARGINAL, P.Status.DEFAULT_NETWORK} <= {
        P.Status(b) for s in status for b in (1, 2, 4, 8) if s & b}


def _random_frame(rng, table):
    """Mostly near-valid requests (so both paths are reached), sometimes anything."""
    off = rng.choice([0, 0, 1, 2, 3, 4, 5, rng.randrange(-2, 0x20)])
    data = bytearray(rng.getrandbits(64).to_bytes(8, "little"))
    data[1] = rng.choice([0xFF, 0, 1, len(table.networks), rng.randrange(256)])
    data[2] = rng.choice([0xFF, 0xFF, 0xFF, rng.randrange(len(L.catalog) + 2), rng.randrange(256)])
    for i in range(3, 7):
        data[i] = rng.choice([0, 1, 0xF, rng.randrange(16)]) | rng.choice([0, 1, 0xF, rng.randrange(16)]) << 4
    if data[2] != 0xFF and rng.random() < 0.8:
        data[3], data[4], data[5] = 0xFF, 0xFF, data[5] | 0x0F
    if rng.random() < 0.05:
        data = data[:rng.randrange(0, 9)]
    return off, bytes(data) if rng.random() < 0.8 else data


def test_random_frames_get_the_reference_answer(synthetic):
    ref = Responder(synthetic, fast_path=False, cache_size=0)
    fast = Responder(synthetic, cache_size=0)
    rng = random.Random(41)
    codes = set()
    for _ in range(30_000):
        off, data = _random_frame(rng, synthetic)
        want = ref.handle(off, data)
        assert fast.handle(off, data) == want, (off, bytes(data).hex())
        if want[0][0] == P.ERROR:
            codes.add(want[0][1][1])
    assert fast.counts == ref.counts
    assert codes >= {1, 2, 3, 4, 6}      # every client error is reached, and answered alike


def test_a_bytearray_payload_gets_bytes_back(synthetic):
    out = Responder(synthetic).handle(P.STABILITY, bytearray(_frame(7, 0xFF, 3, (15,) * 7)))
    assert out[0][0] == 0x10 and type(out[0][1]) is bytes and out[0][1][0] == 7


class _Permuted:
    """The shipped table with a non-mixed-radix object index (two points swapped): the plan
    must refuse it, and the responder must still answer right through the codec."""

    def __init__(self, table):
        self._t, self._last = table, table.n_object_points - 1

    def __getattr__(self, name):
        return getattr(self._t, name)

    def _swap(self, o):
        return {0: self._last, self._last: 0}.get(o, o)

    def object_index(self, obj):
        return self._swap(self._t.object_index(obj))

    def stability_raw(self, o, a, n):
        return self._t.stability_raw(self._swap(o), a, n)

    def support_raw(self, o, a, n):
        return self._t.support_raw(self._swap(o), a, n)

    def pda_raw(self, o, n):
        return self._t.pda_raw(self._swap(o), n)

    def pea_raw(self, o, n):
        return self._t.pea_raw(self._swap(o), n)

    def best_raw(self, o, n):
        return self._t.best_raw(self._swap(o), n)

    def pea_best_raw(self, o, n):
        return self._t.pea_best_raw(self._swap(o), n)


def test_a_table_that_is_not_mixed_radix_gets_no_plan_and_right_answers(shipped, caplog):
    with pytest.raises(ValueError, match="mixed radix"):
        F.compile_plan(_Permuted(shipped), L, 0)
    caplog.set_level(logging.WARNING)
    odd, plain = Responder(_Permuted(shipped), cache_size=0), Responder(shipped, cache_size=0)
    for frame in (_frame(1, 0xFF, 0xFF, (15,) * 7), _frame(2, 0, 0xFF, (0,) * 7),
                  _frame(3, 1, 4, (15,) * 5 + (1, 0))):
        for off in (P.STABILITY, P.PDA, P.PEA, P.BEST):
            assert odd.handle(off, frame) == plain.handle(off, frame)
    assert odd._state[3] is None and "no fast path" in caplog.text


def test_a_reload_switches_plan_and_generation(synthetic, shipped):
    class Holder:
        table = shipped
    r = Responder(Holder, cache_size=0)
    frame = _frame(9, 0, 0xFF, (0,) * 7)
    first = r.handle(P.STABILITY, frame)
    Holder.table = synthetic
    second = r.handle(P.STABILITY, frame)
    want = Responder(synthetic).handle(P.STABILITY, frame)[0][1]   # generation 0 there
    assert first[0][1][1] >> 4 == 0
    assert second[0][1][1] == want[1] | 1 << 4 and second[0][1][2:] == want[2:]
    assert r._state[3].table is synthetic


def test_tied_matches_its_definition():
    rng = random.Random(2)
    for _ in range(20_000):
        row = tuple(rng.choice([0, 1, 2, 3, 50, 51, 52]) for _ in range(rng.randrange(1, 9)))
        top = max(row)
        assert F.tied(row) == (sum(1 for v in row if v >= top - 1) > 1), row
