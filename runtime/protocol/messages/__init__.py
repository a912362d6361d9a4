"""The protocol's messages: frozen, keyword-only dataclasses that check themselves once.

Each class checks what holds whatever the schema (a u8 is 0..255, a code is 0..14 or
``None`` for unknown, a catalog id excludes features); the codec
(:mod:`~graspaff.runtime.protocol.codec`) checks what depends on the schema's layout (a code
below its variable's cardinality, the number of features). Codes are 0-based; ``None`` is
"unknown" and travels as the nibble 0xF.

One import path (``from graspaff.runtime.protocol.messages import StabilityRequest``), three
modules: :mod:`.base` (:class:`Message` and the range checks every message uses),
:mod:`.requests` (controller → graspaff, and the :data:`Request` union) and
:mod:`.responses` (graspaff → controller, and the :data:`Response` union).
"""

from graspaff.runtime.protocol.messages.base import Message
from graspaff.runtime.protocol.messages.requests import (
    Announce, BestActionRequest, InfoRequest, IntervalRequest, NextRequest, NextSetRequest,
    ObjectQuery, PdaRequest, PeaRequest, Request, StabilityRequest)
from graspaff.runtime.protocol.messages.responses import (
    AnnounceAck, BestActionResponse, ErrorResponse, InfoIdentity, InfoResponse, IntervalResponse,
    NextResponse, NextSetResponse, PdaFrame, PeaResponse, Response, StabilityResponse)

__all__ = ["Announce", "AnnounceAck", "BestActionRequest", "BestActionResponse",
    "ErrorResponse", "InfoIdentity", "InfoRequest", "InfoResponse", "IntervalRequest",
    "IntervalResponse", "Message", "NextRequest", "NextResponse", "NextSetRequest",
    "NextSetResponse", "ObjectQuery", "PdaFrame", "PdaRequest", "PeaRequest", "PeaResponse",
    "Request", "Response", "StabilityRequest", "StabilityResponse"]
