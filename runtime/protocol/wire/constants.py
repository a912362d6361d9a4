"""The protocol's constants: id offsets, fixed-point scales, error codes and status bits.

Everything here is a number the controller's firmware also hard-codes (``PROTOCOL.md``
tables them), independent of any schema. The message table that places them in frames is
:mod:`graspaff.runtime.protocol.wire.table`.
"""

from __future__ import annotations

import enum

# ErrorCode's home is the error tree (runtime/errors.py: ProtocolError carries one); re-exported here
# with the other numbers the firmware hard-codes.
from graspaff.runtime.errors import ErrorCode

__all__ = ["ANNOUNCE", "BEST", "CHOSEN_BY_NEXT", "DEFAULT_BASE_ID", "ERROR", "ErrorCode",
    "FRAME_LEN", "GAIN_SCALE", "INFO", "INFO_FRAMES", "INTERVAL", "InfoFlag", "MISFIT", "NEXT",
    "NEXT_MODES", "NEXT_REASONS", "NEXT_SET", "NEXT_SET_BITS", "NONE_U8", "PDA", "PEA",
    "PROB_MAX", "RESPONSE_OFFSET", "STABILITY", "Status", "UNKNOWN"]

DEFAULT_BASE_ID = 0x600
FRAME_LEN = 8            # every message is a full classic CAN frame (DLC 8)
UNKNOWN = 0xF            # a code nibble of 0xF means "unknown": the runtime marginalises it
NONE_U8 = 0xFF           # network 0xFF = the table's default; object 0xFF = "by features"
PROB_MAX = 0xFFFF        # probabilities are u16 fixed point, value / 65535
RESPONSE_OFFSET = 0x10   # response offset = request offset + 0x10

# Request offsets (controller -> graspaff); the response to request k is k + 0x10.
STABILITY, PDA, PEA, BEST, INFO, ANNOUNCE, INTERVAL = 0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
# What to try next (tables that store the next-trial choice only): one object, or a set of
# catalog objects as a bit mask.
NEXT, NEXT_SET = 0x07, 0x08
ERROR = 0x1F
NEXT_MODES = ("exploit", "explore", "mix")     # the mode nibble of NEXT / NEXT_SET
NEXT_REASONS = ((1, "never_tried"), (2, "best_known"), (3, "uncertain"), (4, "learned"))
NEXT_SET_BITS = 32                             # candidates per NEXT_SET frame
GAIN_SCALE = 10000                             # NEXT_RESP gain: raw / 10000 bits
CHOSEN_BY_NEXT = 0x80                          # ANNOUNCE byte 1: the trial came from NEXT


class Status(enum.IntFlag):
    """Flags in the low nibble of a response's status byte; the high nibble of the full status
    byte is the table generation (+1 on every successful reload, modulo 16)."""

    NOVEL = 0x01             # no trial was recorded at this point: the answer is extrapolated
    MARGINAL = 0x02          # some object feature or action variable was unknown
    TIE = 0x04               # PDA/PEA/best: several actions within 1/65535 of the maximum
    DEFAULT_NETWORK = 0x08   # the request asked for the table's default network


# INTERVAL_RESP only: bit 2 (TIE, meaningless for an interval) is MISFIT — this object's own
# trials with this action contradict the network's answer (FORMAT.md, "Misfit").
# A plain constant, not a Status member: an alias of TIE would print as TIE.
MISFIT = 0x04

INFO_FRAMES = 2          # an INFO answer is two frames, multiplexed by frame_index


class InfoFlag(enum.IntFlag):
    """Flags of INFO_RESP frame 1 (byte 1, bits 0-3)."""

    INTERVALS = 0x01         # the table stores credible intervals (the INTERVAL message)
    IN_PROCESS_ONLY = 0x02   # the table is marked for in-process use only, not the protocol
    NEXT_TRIAL = 0x04        # the table stores the next-trial choice (NEXT, NEXT_SET)
