"""The wire layer of the graspaff query protocol: constants, the schema's layout, the message
table. No I/O. (:mod:`~graspaff.runtime.protocol.codec` is the public face: messages + codec.)

Why it is built this way (after h11): the CAN bridge, the socket server, the clients and the
DBC file all speak one protocol, so it lives in one codec that never touches a socket or a
bus. The message table (:func:`message_specs`) is data — id offset, name, sender and the bit
fields of every message — and both the codec and the DBC renderer (``dbc.py``) read it, so
the specification cannot drift from the code. Messages are frozen keyword-only dataclasses
that check their layout-independent invariants when built; the codec checks the
layout-dependent ones (a code beyond a variable's cardinality, a catalog id beyond the
catalog) and reports every malformed request as a :class:`ProtocolError` carrying the
:class:`ErrorCode` the responder answers with.

Frames are classic CAN frames: an id *offset* (0x00..0x1F, added to a configurable base id)
and an 8-byte payload, little-endian fields. Requests use offsets 0x00..0x0F, responses
0x10..0x1F. ``PROTOCOL.md`` is the prose specification with worked examples.

One import path (``from graspaff.runtime.protocol.wire import Layout, message_specs``), four
modules, each importing only those before it:

* :mod:`.constants` — id offsets, fixed-point scales, the error codes and status bits;
* :mod:`.layout` — :class:`Layout`, how one schema's variables sit in frames;
* :mod:`.fields` — :class:`Field`, :class:`MessageSpec` and the bit packing
  (:func:`pack`, :func:`unpack`, :func:`signal_values`), generic over messages;
* :mod:`.table` — :func:`message_specs`, the protocol's message table for a layout.
"""

from graspaff.runtime.errors import ProtocolError  # re-exported: its home is errors.py
from graspaff.runtime.protocol.wire.constants import (
    ANNOUNCE, BEST, CHOSEN_BY_NEXT, DEFAULT_BASE_ID, ERROR, FRAME_LEN, GAIN_SCALE, INFO,
    INFO_FRAMES, INTERVAL, MISFIT, NEXT, NEXT_MODES, NEXT_REASONS, NEXT_SET, NEXT_SET_BITS,
    NONE_U8, PDA, PEA, PROB_MAX, RESPONSE_OFFSET, STABILITY, UNKNOWN, ErrorCode, InfoFlag,
    Status)
from graspaff.runtime.protocol.wire.fields import Field, MessageSpec, pack, signal_values, unpack
from graspaff.runtime.protocol.wire.layout import Layout
# the status/flag parts are not in __all__ but stayed reachable as wire.STATUS_PARTS & co.
from graspaff.runtime.protocol.wire.table import (INFO_FLAG_PARTS, INTERVAL_STATUS_PARTS, STATUS_PARTS,
                                                  message_specs)

__all__ = ["ANNOUNCE", "BEST", "CHOSEN_BY_NEXT", "DEFAULT_BASE_ID", "ERROR", "ErrorCode",
    "FRAME_LEN", "Field", "GAIN_SCALE", "INFO", "INFO_FRAMES", "INTERVAL", "InfoFlag",
    "Layout", "MISFIT", "MessageSpec", "NEXT", "NEXT_MODES", "NEXT_REASONS", "NEXT_SET",
    "NEXT_SET_BITS", "NONE_U8", "PDA", "PEA", "PROB_MAX", "ProtocolError", "RESPONSE_OFFSET",
    "STABILITY", "Status", "UNKNOWN", "message_specs", "pack", "signal_values", "unpack"]
