"""The requests (controller → graspaff): one frozen class per request message.

An object is a catalog id or feature codes (``None`` = unknown); an action is its codes per
action variable. :data:`Request` is the union the codec decodes to.
"""

from __future__ import annotations

from dataclasses import dataclass

from graspaff.runtime.protocol.messages.base import Message, _codes, _uint
from graspaff.runtime.protocol.wire import CHOSEN_BY_NEXT, NEXT_MODES, NEXT_REASONS, NEXT_SET_BITS

__all__ = ["Announce", "BestActionRequest", "InfoRequest", "IntervalRequest", "NextRequest",
    "NextSetRequest", "ObjectQuery", "PdaRequest", "PeaRequest", "Request", "StabilityRequest"]


@dataclass(frozen=True, kw_only=True)
class ObjectQuery(Message):
    """A question about one object: a catalog id, or feature codes (``None`` = unknown).

    ``network`` ``None`` asks for the table's default network. With ``object_id`` set the
    features are empty (normalised: all-``None`` features become ``()``).
    """

    network: int | None = None
    object_id: int | None = None
    features: tuple[int | None, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        _uint("network", self.network, 8, allow_none=True, top=254)
        _uint("object_id", self.object_id, 8, allow_none=True, top=254)
        feats = _codes("features", self.features)
        if self.object_id is not None:
            if any(c is not None for c in feats):
                raise ValueError("give either object_id or features, not both")
            feats = ()
        elif not feats:
            raise ValueError("an object query needs object_id or features")
        object.__setattr__(self, "features", feats)


@dataclass(frozen=True, kw_only=True)
class StabilityRequest(ObjectQuery):
    """P(goal | object, action); action codes per action variable, ``None`` = unknown."""

    action: tuple[int | None, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "action", _codes("action", self.action))
        if not self.action:
            raise ValueError("a stability request needs the action's codes")


@dataclass(frozen=True, kw_only=True)
class IntervalRequest(StabilityRequest):
    """The credible interval of P(goal = desired state | object, action) and its support;
    the same fields as :class:`StabilityRequest`."""


@dataclass(frozen=True, kw_only=True)
class PdaRequest(ObjectQuery):
    """The PDA distribution over every action (thesis eq. 4)."""


@dataclass(frozen=True, kw_only=True)
class PeaRequest(ObjectQuery):
    """PEA: the action most likely to reach the goal state (thesis eq. 5)."""


@dataclass(frozen=True, kw_only=True)
class BestActionRequest(ObjectQuery):
    """The action with the highest PDA probability."""


@dataclass(frozen=True, kw_only=True)
class NextRequest(ObjectQuery):
    """What to try next with this object: ``mode`` 0 exploit, 1 explore, 2 mix
    (:data:`~graspaff.runtime.protocol.wire.NEXT_MODES`)."""

    mode: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("mode", self.mode, 4, top=len(NEXT_MODES) - 1)


@dataclass(frozen=True, kw_only=True)
class NextSetRequest(Message):
    """What to try next among catalog objects: bit ``k`` of ``mask`` is catalog id
    ``first + k`` (at least one bit set)."""

    network: int | None = None
    mode: int = 0
    first: int = 0
    mask: int = 0

    def __post_init__(self):
        super().__post_init__()
        _uint("network", self.network, 8, allow_none=True, top=254)
        _uint("mode", self.mode, 4, top=len(NEXT_MODES) - 1)
        _uint("first", self.first, 8)
        _uint("mask", self.mask, NEXT_SET_BITS)
        if not self.mask:
            raise ValueError("a NEXT_SET request needs at least one candidate (mask 0)")

    @property
    def candidates(self) -> tuple[int, ...]:
        """The catalog ids the mask names, ascending."""
        return tuple(self.first + k for k in range(NEXT_SET_BITS) if self.mask >> k & 1)


@dataclass(frozen=True, kw_only=True)
class InfoRequest(Message):
    """Which table is being served."""


@dataclass(frozen=True, kw_only=True)
class Announce(Message):
    """The controller is executing ``action`` (all codes known) on this object. ``chosen``
    (byte 1) says why: 0 its own choice; ``CHOSEN_BY_NEXT | mode << 4 | reason`` when it
    runs what a NEXT answer proposed (:attr:`next_choice`)."""

    object_id: int | None = None
    features: tuple[int | None, ...] = ()
    action: tuple[int, ...] = ()
    chosen: int = 0

    @property
    def next_choice(self) -> tuple[str, str] | None:
        """``(mode, reason)`` names when the trial came from NEXT, else ``None``."""
        mode, reason = (self.chosen >> 4) & 0x7, self.chosen & 0x0F
        reasons = dict(NEXT_REASONS)
        if not self.chosen & CHOSEN_BY_NEXT or mode >= len(NEXT_MODES) or reason not in reasons:
            return None
        return NEXT_MODES[mode], reasons[reason]

    def __post_init__(self):
        super().__post_init__()
        _uint("chosen", self.chosen, 8)
        _uint("object_id", self.object_id, 8, allow_none=True, top=254)
        feats = _codes("features", self.features)
        if self.object_id is not None:
            if any(c is not None for c in feats):
                raise ValueError("give either object_id or features, not both")
            feats = ()
        elif not feats:
            raise ValueError("an announcement needs object_id or features")
        object.__setattr__(self, "features", feats)
        object.__setattr__(self, "action", _codes("action", self.action, allow_unknown=False))
        if not self.action:
            raise ValueError("an announcement needs the action's codes")


Request = (StabilityRequest | IntervalRequest | PdaRequest | PeaRequest | BestActionRequest
           | InfoRequest | Announce | NextRequest | NextSetRequest)
