"""The protocol's message table: :func:`message_specs` for a :class:`Layout`.

Data, not code paths: id offset, name, sender, bit fields and comment of every request and
response, built once per layout. The codec, the fast path and the DBC renderer all read
this one table, so the specification cannot drift from the code.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

from graspaff.runtime.protocol.wire.constants import (
    ANNOUNCE, BEST, ERROR, GAIN_SCALE, INFO, INTERVAL, NEXT, NEXT_MODES, NEXT_REASONS, NEXT_SET,
    NONE_U8, PDA, PEA, PROB_MAX, RESPONSE_OFFSET, STABILITY, UNKNOWN, ErrorCode)
from graspaff.runtime.protocol.wire.fields import Field, MessageSpec
from graspaff.runtime.protocol.wire.layout import Layout

__all__ = ["INFO_FLAG_PARTS", "INTERVAL_STATUS_PARTS", "STATUS_PARTS", "message_specs"]


def _ident(text: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in text)


def _code_fields(names, states, start: int, what: str) -> list[Field]:
    out = []
    for k, (name, st) in enumerate(zip(names, states)):
        choices = tuple(enumerate(st)) + ((UNKNOWN, "unknown"),)
        out.append(Field(name, start + 4 * k, 4, "code", choices=choices,
                         comment=f"{what} {name}: 0-based code, 15 = unknown"))
    return out


_FLAG_PARTS = (("NOVEL", 0, 1), ("MARGINAL", 1, 1), ("TIE", 2, 1), ("DEFAULT_NETWORK", 3, 1))
STATUS_PARTS = _FLAG_PARTS + (("generation", 4, 4),)
# INTERVAL_RESP's status byte: bit 2 is MISFIT there (see MISFIT)
INTERVAL_STATUS_PARTS = tuple(("MISFIT", lo, n) if name == "TIE" else (name, lo, n)
                              for name, lo, n in STATUS_PARTS)
INFO_FLAG_PARTS = (("INTERVALS", 0, 1), ("IN_PROCESS_ONLY", 1, 1), ("NEXT_TRIAL", 2, 1))


def _status(start: int, *, interval: bool = False) -> Field:
    """The status byte; ``interval``: INTERVAL_RESP's, whose bit 2 is MISFIT, not TIE."""
    if interval:
        return Field("status", start, 8, comment="bit0 novel, bit1 marginal, bit2 misfit (the "
                     "entry's own trials contradict the interval), bit3 default network; "
                     "bits 4-7 table generation", parts=INTERVAL_STATUS_PARTS)
    return Field("status", start, 8, comment="bit0 novel, bit1 marginal, bit2 tie, "
                 "bit3 default network; bits 4-7 table generation", parts=STATUS_PARTS)


def message_specs(layout: Layout) -> Mapping[int, MessageSpec]:
    """The message table for ``layout``: offset -> :class:`MessageSpec` (built once per layout
    object and kept on it: the codec looks it up for every frame)."""
    specs = layout.__dict__.get("_specs")
    if specs is None:
        specs = _build_specs(layout)
        object.__setattr__(layout, "_specs", specs)
    return specs


def _build_specs(layout: Layout) -> Mapping[int, MessageSpec]:
    seq = Field("seq", 0, 8, comment="sequence number, echoed in every answer frame")
    net = Field("network", 8, 8, choices=((NONE_U8, "default"),),
                comment="network id (index into the table's networks); 255 = default")
    cat = tuple((i, n) for i, (n, _) in enumerate(layout.catalog)) + ((NONE_U8, "by_features"),)
    obj = Field("object", 16, 8, choices=cat,
                comment="catalog object id; 255 = use the feature fields (then they may be unknown)")
    feats = _code_fields(layout.object_names, layout.object_states, 24, "object feature")
    acts = _code_fields(layout.action_names, layout.action_states, 24 + 4 * len(feats), "action")
    action_choices = tuple((i, _ident(layout.action_name(i))) for i in range(layout.n_actions))
    err_req = tuple((o, n) for o, n in (
        (STABILITY, "STABILITY_REQ"), (PDA, "PDA_REQ"), (PEA, "PEA_REQ"), (BEST, "BEST_REQ"),
        (INFO, "INFO_REQ"), (ANNOUNCE, "ANNOUNCE"), (INTERVAL, "INTERVAL_REQ"),
        (NEXT, "NEXT_REQ"), (NEXT_SET, "NEXT_SET_REQ"), (NONE_U8, "none")))
    mode_choices = tuple(enumerate(NEXT_MODES))
    next_mode = Field("mode", 60, 4, "enum", choices=mode_choices,
                      comment="0 exploit (best PDA), 1 explore (largest gain), 2 mix")
    next_out = [seq, _status(8), Field("action", 16, 8, "enum", choices=action_choices,
                                       comment="the action to try (mixed radix index)"),
                Field("object", 24, 8, choices=cat,
                      comment="the object to try: a catalog id; 255 = the one asked by features"),
                Field("reason", 32, 4, "enum", choices=NEXT_REASONS,
                      comment="why: 1 never tried, 2 best known, 3 uncertain, 4 learned"),
                Field("mode", 36, 4, "enum", choices=mode_choices, comment="the mode asked"),
                Field("gain", 40, 16, scale=GAIN_SCALE,
                      comment="expected information gain of the trial, raw / 10000 bits"),
                Field("score", 56, 8, comment="the mode's score of the choice, high 8 bits "
                      "of u16 (compares NEXT_SET answers of several windows)")]
    rb = layout.prob_bits
    rscale = (1 << rb) - 1
    pda_fields = [seq, Field("flags", 8, 4, comment="bit0 novel, bit1 marginal, bit2 tie, bit3 default network",
                             parts=_FLAG_PARTS),
                  Field("frame_index", 12, 4, "mux", comment=f"frame {{0..{layout.pda_frames - 1}}}")]
    for a in range(layout.n_actions):
        frame, slot = divmod(a, layout.pda_per_frame)
        pda_fields.append(Field("P_" + _ident(layout.action_name(a)), 16 + 16 * slot, 16, "prob",
                                scale=PROB_MAX, mux=frame, comment=f"PDA probability of action {a}"))
    action_out = [seq, _status(8), Field("action", 16, 8, "enum", choices=action_choices,
                                         comment="action index (mixed radix, last variable fastest)"),
                  Field("probability", 24, 16, "prob", scale=PROB_MAX)]
    action_out += _code_fields(layout.action_names, layout.action_states, 40, "action")
    specs = [
        MessageSpec(STABILITY, "STABILITY_REQ", "CONTROLLER", (seq, net, obj, *feats, *acts),
                    "P(goal | object, action): one STABILITY_RESP frame", STABILITY + RESPONSE_OFFSET),
        MessageSpec(PDA, "PDA_REQ", "CONTROLLER", (seq, net, obj, *feats),
                    f"PDA over all actions: {layout.pda_frames} PDA_RESP frames", PDA + RESPONSE_OFFSET),
        MessageSpec(PEA, "PEA_REQ", "CONTROLLER", (seq, net, obj, *feats),
                    "PEA: argmax_a P(a | o, goal state): one PEA_RESP frame", PEA + RESPONSE_OFFSET),
        MessageSpec(BEST, "BEST_REQ", "CONTROLLER", (seq, net, obj, *feats),
                    "best action by PDA: one BEST_RESP frame", BEST + RESPONSE_OFFSET),
        MessageSpec(INFO, "INFO_REQ", "CONTROLLER", (seq,),
                    "table information and identity: two INFO_RESP frames", INFO + RESPONSE_OFFSET),
        MessageSpec(ANNOUNCE, "ANNOUNCE", "CONTROLLER", (
            seq, obj, *feats, *acts,
            Field("chosen", 8, 8, comment="0: the controller's own choice; bit 7 set: chosen "
                  "by NEXT, bits 4-5 its mode, bits 0-3 its reason code")),
                    "the controller is executing this object and action (listeners follow it); "
                    "the bridge acknowledges with ANNOUNCE_ACK", ANNOUNCE + RESPONSE_OFFSET),
        MessageSpec(INTERVAL, "INTERVAL_REQ", "CONTROLLER", (seq, net, obj, *feats, *acts),
                    f"credible interval of P({layout.goal_name} = the desired state | object, "
                    f"action) and its support: one INTERVAL_RESP frame (tables that store "
                    f"intervals only)", INTERVAL + RESPONSE_OFFSET),
        MessageSpec(NEXT, "NEXT_REQ", "CONTROLLER", (seq, net, obj, *feats, next_mode),
                    "what to try next with this object: one NEXT_RESP frame (tables that store "
                    "the next-trial choice only)", NEXT + RESPONSE_OFFSET),
        MessageSpec(NEXT_SET, "NEXT_SET_REQ", "CONTROLLER", (
            seq, net, Field("mode", 16, 4, "enum", choices=mode_choices,
                            comment="0 exploit (best PDA), 1 explore (largest gain), 2 mix"),
            Field("first", 24, 8, comment="catalog id of mask bit 0"),
            Field("mask", 32, 32, comment="candidate objects: bit k = catalog id first + k")),
            "which of these catalog objects, with which action, to try next: one "
            "NEXT_SET_RESP frame", NEXT_SET + RESPONSE_OFFSET),
        MessageSpec(NEXT + RESPONSE_OFFSET, "NEXT_RESP", "GRASPAFF", tuple(next_out),
                    "the trial to run next: action, object, reason, expected information gain"),
        MessageSpec(NEXT_SET + RESPONSE_OFFSET, "NEXT_SET_RESP", "GRASPAFF", tuple(next_out),
                    "the trial to run next among the candidates (as NEXT_RESP)"),
        MessageSpec(INTERVAL + RESPONSE_OFFSET, "INTERVAL_RESP", "GRASPAFF", (
            seq, _status(8, interval=True),
            Field("lo", 16, 16, "prob", scale=PROB_MAX, comment="lower end of the credible interval"),
            Field("hi", 32, 16, "prob", scale=PROB_MAX, comment="upper end of the credible interval"),
            Field("support", 48, 16, comment="trials behind the answer (65535 = 65535 or more)")),
            "credible interval (the table's level, 90 % by default) and support"),
        MessageSpec(STABILITY + RESPONSE_OFFSET, "STABILITY_RESP", "GRASPAFF", (seq, _status(8), *[
            Field(f"P_{_ident(s)}", 16 + rb * k, rb, "prob", scale=rscale,
                  comment=f"P({layout.goal_name} = {s})") for k, s in enumerate(layout.goal_states)]),
            f"P({layout.goal_name}) in fixed point, value / {rscale}"),
        MessageSpec(PDA + RESPONSE_OFFSET, "PDA_RESP", "GRASPAFF", tuple(pda_fields),
                    f"PDA distribution, {layout.pda_per_frame} actions per frame, frame index multiplexes"),
        MessageSpec(PEA + RESPONSE_OFFSET, "PEA_RESP", "GRASPAFF", tuple(action_out),
                    "PEA action and P(action | object, goal state)"),
        MessageSpec(BEST + RESPONSE_OFFSET, "BEST_RESP", "GRASPAFF", tuple(action_out),
                    "best action by PDA and its PDA probability"),
        MessageSpec(INFO + RESPONSE_OFFSET, "INFO_RESP", "GRASPAFF", (
            seq,
            Field("format_version", 8, 4, mux=0, comment="table format version (15 = 15 or more)"),
            Field("info_flags", 8, 4, mux=1, parts=INFO_FLAG_PARTS,
                  comment="bit0 the table stores intervals, bit1 in-process only, "
                  "bit2 the table answers NEXT"),
            Field("frame_index", 12, 4, "mux", comment="frame 0: the table; frame 1: its identity"),
            Field("n_networks", 16, 8, mux=0, comment="networks in the table (255 = 255 or more)"),
            Field("default_network", 24, 8, mux=0, comment="index of the default network"),
            Field("built_at", 32, 32, mux=0, comment="build time, unix seconds UTC"),
            Field("schema_digest", 16, 32, mux=1,
                  comment="first 4 bytes of the schema's sha256, in digest order (bytes 2-5)"),
            Field("table_digest", 48, 16, mux=1,
                  comment="first 2 bytes of the table payload's sha256, in digest order (bytes 6-7)")),
            "INFO answer, frame 0: format version, networks, default network, build time; "
            "frame 1: flags, schema digest prefix, table digest prefix"),
        MessageSpec(ANNOUNCE + RESPONSE_OFFSET, "ANNOUNCE_ACK", "GRASPAFF", (seq, _status(8)),
                    "acknowledges an ANNOUNCE"),
        MessageSpec(ERROR, "ERROR", "GRASPAFF", (
            seq, Field("code", 8, 8, "enum", choices=tuple((int(c), c.name) for c in ErrorCode)),
            Field("request", 16, 8, "enum", choices=err_req, comment="id offset of the refused request"),
            Field("field", 24, 8, comment="index of the offending field in the request; 255 = none"),
            Field("value", 32, 8, comment="the offending value (low 8 bits)")),
            "a refused request: why, which field, which value"),
    ]
    return MappingProxyType({s.offset: s for s in specs})
