"""The responder's hot path: per table, the decode checks and the encode of every table query
compiled once from the message table, so a valid request costs a few integer operations and
one table lookup.

Why it exists: the reference path (:func:`~graspaff.runtime.protocol.codec.decode_request` into
frozen, self-validating dataclasses, then :func:`~graspaff.runtime.protocol.codec.encode_response`
through per-field dictionaries) costs ~16 µs per STABILITY frame in CPython, twice what
python-can's virtual bus spends moving the request and its answer (~7 µs), and it made the
bridge's round trip 2-3x a bare echo's. An :class:`AnswerPlan` answers the same frames in ~2-3 µs
and gives byte-identical answers (``tests/runtime/wire/test_fastpath.py`` compares the two
paths on every valid frame of a table and on random frames).

What it keeps from the design:

* The message table stays the one source of truth: every bit position and width used here is
  read from :func:`~graspaff.runtime.protocol.wire.message_specs` (fields looked up by name), every
  constant answer part (the action codes of PEA/BEST) is encoded once with the
  reference :func:`~graspaff.runtime.protocol.wire.pack`. No I/O, no state besides the compiled plan.
* Validation still happens, and errors still come from the codec that documents them: the
  plan answers only frames that are *valid and answerable* (8 bytes, known network, catalog
  id within the catalog with every feature nibble 15, codes within their variables). For any
  other frame :meth:`AnswerPlan.answer` returns ``None`` and the responder takes the reference
  path, which produces the documented ERROR frame. INFO and ANNOUNCE always take the
  reference path: INFO is asked once per session, and ANNOUNCE's listener is handed a decoded
  :class:`~graspaff.runtime.protocol.messages.Announce`. So do INTERVAL (a question about one
  answer's certainty, not the control loop's; the responder sets its MISFIT bit there) and
  NEXT_SET.

How a frame is decoded without building codes: the table's object (and action) index is the
extended mixed-radix index ``base + Σ_k contribution_k(code_k)`` (``spec.py``; unknown is
one more code per variable). Per code field the plan holds a 16-entry list, nibble ->
contribution, built from the table's public :meth:`object_index` / :meth:`action_index`.
Entries are tagged: an unknown nibble adds :data:`_UNK` (so the sum says "some feature was
unknown" in its high bits), a code beyond the variable is :data:`_INVALID` (so the sum is
negative). :func:`compile_plan` checks the decomposition against the table on corner points
and on every catalog object and refuses to build a plan for a table that does not follow it.
"""

from __future__ import annotations

from typing import Callable

from graspaff.runtime.protocol.wire import (
    BEST, FRAME_LEN, NEXT, NEXT_MODES, NONE_U8, PDA, PEA, PROB_MAX, RESPONSE_OFFSET, STABILITY,
    UNKNOWN, Layout, Status, message_specs, pack)

__all__ = ["AnswerPlan", "compile_plan", "rescale", "tied"]

_NOVEL, _MARGINAL, _TIE, _DEFAULT_NETWORK = (int(Status.NOVEL), int(Status.MARGINAL),
                                             int(Status.TIE), int(Status.DEFAULT_NETWORK))
_TAG_SHIFT = 32
_EXT = (1 << _TAG_SHIFT) - 1     # an extended index is far below 2**32 (table limits)
_UNK = 1 << _TAG_SHIFT           # added per unknown nibble: at most 10 of them, no overflow
_INVALID = -(1 << 60)            # any sum containing one is negative


def tied(row) -> bool:
    """Several actions within one fixed-point unit of the maximum (rounding to integers that
    sum to the scale splits exact ties by one unit, as the runtime's ``best_actions`` knows).
    Every value is <= the maximum, so "two or more values >= max - 1" is "the maximum twice,
    or max - 1 present"; both tests run in C."""
    top = max(row)
    return row.count(top) > 1 or (top - 1) in row


def rescale(values, scale: int, target: int) -> tuple[int, ...]:
    """Fixed point from the table's ``scale`` to the wire's ``target``.

    A distribution row (its values sum to ``scale``) keeps summing exactly to ``target``:
    largest-remainder rounding, as the compiler's writer does (lower index first on ties),
    so a u8 goal row on the wire is as exact a distribution as the u16 row it came from.
    Any other sequence (one probability) is rounded entry by entry and clamped.
    """
    if scale == target:
        return tuple(int(v) for v in values)
    vals = [int(v) for v in values]
    if len(vals) > 1 and sum(vals) == scale:
        floors, rems = [], []
        for v in vals:
            q, r = divmod(v * target, scale)
            floors.append(q)
            rems.append(r)
        short = target - sum(floors)            # 0 .. len(vals) - 1
        order = sorted(range(len(vals)), key=lambda k: (-rems[k], k))
        for k in order[:short]:
            floors[k] += 1
        return tuple(floors)
    return tuple(min(target, max(0, round(v * target / scale))) for v in vals)


def _shift(spec, name: str) -> int:
    return spec.fields[spec.field_index(name)].start


def _code_tables(spec, names, cards, index_of: Callable, what: str):
    """``(base, ((shift, mask, 16 tagged contributions), ...), mask of the fields, the value of
    all-unknown)`` for the code fields ``names`` of ``spec``; ``index_of`` is the table's
    object_index or action_index (codes tuple, None = unknown -> extended index)."""
    n = len(names)
    zero = (0,) * n
    base = index_of(zero)
    tables, field_mask, all_unknown = [], 0, 0
    for k, (name, card) in enumerate(zip(names, cards)):
        f = spec.fields[spec.field_index(name)]
        mask = (1 << f.bits) - 1
        entries = [_INVALID] * (mask + 1)
        for c in range(card):
            entries[c] = index_of(zero[:k] + (c,) + zero[k + 1:]) - base
        entries[UNKNOWN] = _UNK + index_of(zero[:k] + (None,) + zero[k + 1:]) - base
        tables.append((f.start, mask, tuple(entries)))
        field_mask |= mask << f.start
        all_unknown |= UNKNOWN << f.start
    # The decomposition must reproduce the table's own index (checked, not assumed).
    probes = [(None,) * n, tuple(c - 1 for c in cards),
              tuple(None if k % 2 else c - 1 for k, c in enumerate(cards))]
    for codes in probes:
        tagged = base + sum(t[UNKNOWN if c is None else c] for (_, _, t), c in zip(tables, codes))
        if tagged & _EXT != index_of(codes):
            raise ValueError(f"the table's {what} index is not mixed radix over the codes")
    return base, tuple(tables), field_mask, all_unknown


class AnswerPlan:
    """The compiled answers of one table at one generation (status high nibble).

    Build with :func:`compile_plan`. :meth:`answer` is the only per-frame entry point.
    """

    def __init__(self, table, layout: Layout, generation: int):
        specs = message_specs(layout)
        self.table, self.layout, self.generation = table, layout, generation
        gen = (generation & 0x0F) << 4
        n_networks, default_net = len(table.networks), table.default_network
        scale = table.scale
        obj_names, obj_cards = layout.object_names, layout.object_cards
        o_base, o_tabs, o_mask, o_unknown = _code_tables(
            specs[STABILITY], obj_names, obj_cards, table.object_index, "object")
        a_base, a_tabs, _, _ = _code_tables(
            specs[STABILITY], layout.action_names, layout.action_cards, table.action_index, "action")
        # catalog id -> extended object index; ids past the catalog are invalid
        cat = [table.object_index(codes) for _, codes in layout.catalog]
        for (_, codes), ext in zip(layout.catalog, cat):
            if o_base + sum(t[c] for (_, _, t), c in zip(o_tabs, codes)) != ext:
                raise ValueError("the table's object index is not mixed radix over the codes")
        cat += [_INVALID] * (NONE_U8 + 1 - len(cat))
        a_any = table.action_index((None,) * len(layout.action_names))

        for off in (PDA, PEA, BEST):   # the object fields sit where STABILITY has them
            for name in ("network", "object", *obj_names):
                if _shift(specs[off], name) != _shift(specs[STABILITY], name):
                    raise ValueError(f"{specs[off].name}.{name} moved: the plan assumes one object layout")
        net_shift, obj_shift = _shift(specs[STABILITY], "network"), _shift(specs[STABILITY], "object")
        support_raw = table.support_raw

        def decode(w: int, a: int):
            """``(network, object index, flags)`` of a request word asked with action index
            ``a`` (a_any for the object-only queries), or None for a frame the plan does not
            answer. ``flags`` has DEFAULT_NETWORK, MARGINAL (a feature unknown) and NOVEL (no
            trial of this object and action) set as they apply."""
            n = (w >> net_shift) & 0xFF
            if n == NONE_U8:
                net, flags = default_net, _DEFAULT_NETWORK
            elif n < n_networks:
                net, flags = n, 0
            else:
                return None                      # UNKNOWN_NETWORK: the reference path says so
            oid = (w >> obj_shift) & 0xFF
            if oid != NONE_U8:
                if w & o_mask != o_unknown:
                    return None                  # features given with a catalog id
                o = cat[oid]                     # negative past the catalog
                if o < 0:
                    return None
            else:
                o = o_base
                for sh, m, t in o_tabs:
                    o += t[(w >> sh) & m]
                if o < 0:
                    return None                  # a code beyond its variable
                if o >= _UNK:
                    flags |= _MARGINAL
                    o &= _EXT
            if support_raw(o, a, net) == 0:
                flags |= _NOVEL
            return net, o, flags

        # --- STABILITY ---------------------------------------------------------------------
        s_resp = specs[STABILITY + RESPONSE_OFFSET]
        s_status = _shift(s_resp, "status")
        s_probs = tuple(f.start for f in s_resp.fields if f.kind == "prob")
        s_target = (1 << layout.prob_bits) - 1
        s_same = scale == s_target
        stab_raw = table.stability_raw
        s_off = s_resp.offset

        def stability(payload, w):
            a = a_base
            for sh, m, t in a_tabs:
                a += t[(w >> sh) & m]
            if a < 0:
                return None
            d = decode(w, a & _EXT)
            if d is None:
                return None
            net, o, flags = d
            if a >= _UNK:
                flags |= _MARGINAL
            raw = stab_raw(o, a & _EXT, net)
            if not s_same:
                raw = rescale(raw, scale, s_target)
            word = payload[0] | (gen | flags) << s_status
            for sh, p in zip(s_probs, raw):
                word |= p << sh
            return [(s_off, word.to_bytes(FRAME_LEN, "little"))]

        # --- PDA ---------------------------------------------------------------------------
        p_resp = specs[PDA + RESPONSE_OFFSET]
        p_flags = _shift(p_resp, "flags")
        p_index = _shift(p_resp, "frame_index")
        p_frames = tuple((i << p_index, tuple(f.start for f in p_resp.fields if f.mux == i))
                         for i in range(layout.pda_frames))
        p_same = scale == PROB_MAX
        pda_raw = table.pda_raw
        p_off = p_resp.offset

        def pda(payload, w):
            d = decode(w, a_any)
            if d is None:
                return None
            net, o, flags = d
            raw = pda_raw(o, net)
            if tied(raw):
                flags |= _TIE
            vals = raw if p_same else rescale(raw, scale, PROB_MAX)
            head = payload[0] | flags << p_flags
            out, k = [], 0
            for const, shifts in p_frames:
                word = head | const
                for sh in shifts:
                    word |= vals[k] << sh
                    k += 1
                out.append((p_off, word.to_bytes(FRAME_LEN, "little")))
            return out

        # --- PEA and BEST: one action and its probability ------------------------------------
        def action_answer(off: int, row_of, best_of):
            resp = specs[off + RESPONSE_OFFSET]
            st, act, prob = (_shift(resp, n) for n in ("status", "action", "probability"))
            # the action's codes, encoded once per action by the reference packer
            codes = tuple(int.from_bytes(pack(resp, dict(zip(layout.action_names, layout.action_codes(i)))),
                                         "little") for i in range(layout.n_actions))
            r_off = resp.offset

            def answer(payload, w):
                d = decode(w, a_any)
                if d is None:
                    return None
                net, o, flags = d
                if tied(row_of(o, net)):
                    flags |= _TIE
                action, p = best_of(o, net)
                if not p_same:
                    p = rescale((p,), scale, PROB_MAX)[0]
                word = (payload[0] | (gen | flags) << st | action << act | p << prob
                        | codes[action])
                return [(r_off, word.to_bytes(FRAME_LEN, "little"))]
            return answer

        self._by_offset = {
            STABILITY: stability, PDA: pda,
            PEA: action_answer(PEA, table.pea_raw, table.pea_best_raw),
            BEST: action_answer(BEST, table.pda_raw, table.best_raw)}
        if layout.next_trial:
            self._by_offset[NEXT] = self._next_answer(specs, table, decode, a_any, gen)
        self.handles = frozenset(self._by_offset)

    @staticmethod
    def _next_answer(specs, table, decode, a_any: int, gen: int):
        """NEXT for one object (NEXT_SET takes the reference path: its cost is the loop over
        its candidates, not the decode)."""
        req, resp = specs[NEXT], specs[NEXT + RESPONSE_OFFSET]
        for name in ("network", "object"):
            if _shift(req, name) != _shift(specs[STABILITY], name):
                raise ValueError(f"NEXT_REQ.{name} moved: the plan assumes one object layout")
        m_shift = _shift(req, "mode")
        n_modes = len(NEXT_MODES)
        st, act, obj, rea, mod, gai, sco = (_shift(resp, n) for n in (
            "status", "action", "object", "reason", "mode", "gain", "score"))
        obj_shift = _shift(req, "object")
        next_raw = table.next_raw
        r_off = resp.offset

        def answer(payload, w):
            mode = (w >> m_shift) & 0xF
            if mode >= n_modes:
                return None
            d = decode(w, a_any)
            if d is None:
                return None
            net, o, flags = d
            k = 4 * mode
            row = next_raw(o, net)
            reason = row[k + 3]
            flags &= ~_NOVEL                     # NEXT's NOVEL: the chosen trial never ran
            if reason & 0xFF == 1:
                flags |= _NOVEL
            if reason & 0x100:
                flags |= _TIE
            word = (payload[0] | (gen | flags) << st | row[k] << act
                    | ((w >> obj_shift) & 0xFF) << obj | (reason & 0xF) << rea | mode << mod
                    | row[k + 2] << gai | (row[k + 1] >> 8) << sco)
            return [(r_off, word.to_bytes(FRAME_LEN, "little"))]
        return answer

    def answer(self, offset, payload) -> list[tuple[int, bytes]] | None:
        """Response frames for a valid, answerable request; ``None`` for anything else (the
        caller then takes the reference path, which answers it or names the error)."""
        fn = self._by_offset.get(offset)
        if fn is None or len(payload) != FRAME_LEN:
            return None
        return fn(payload, int.from_bytes(payload, "little"))


def compile_plan(table, layout: Layout, generation: int) -> AnswerPlan:
    """The plan for ``table`` (whose wire layout is ``layout``) at ``generation``. ValueError
    if the table's indices do not follow the mixed-radix decomposition (the caller then
    serves through the reference path only)."""
    return AnswerPlan(table, layout, generation)


