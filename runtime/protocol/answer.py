"""An answer: one request and every response frame it got, in frame order.

What a client's :class:`~graspaff.runtime.transport.client.Correlator` assembles and what
:mod:`~graspaff.runtime.protocol.jsonlines` writes as one JSON line, so it lives in the
protocol layer (no I/O), below the transports that produce it.
"""

from __future__ import annotations

from dataclasses import dataclass

from graspaff.runtime.protocol.messages import ErrorResponse, InfoIdentity, InfoResponse, Request, Response
from graspaff.runtime.protocol.wire import PROB_MAX

__all__ = ["Answer"]


@dataclass(frozen=True)
class Answer:
    """A request and every response frame it got, in frame order; ``rtt`` in seconds."""

    request: Request
    responses: tuple[Response, ...]
    rtt: float = 0.0

    @property
    def error(self) -> ErrorResponse | None:
        r = self.responses[0]
        return r if isinstance(r, ErrorResponse) else None

    @property
    def pda_values(self) -> tuple[int, ...]:
        """The assembled PDA distribution (u16 fixed point) of a PDA answer."""
        out: list[int] = []
        for f in sorted(self.responses, key=lambda f: f.index):
            out += f.values
        return tuple(out)

    @property
    def pda(self) -> tuple[float, ...]:
        return tuple(v / PROB_MAX for v in self.pda_values)

    @property
    def info(self) -> InfoResponse | None:
        """Frame 0 of an INFO answer (format version, networks, build time)."""
        return next((r for r in self.responses if isinstance(r, InfoResponse)), None)

    @property
    def identity(self) -> InfoIdentity | None:
        """Frame 1 of an INFO answer (flags, schema and table digest prefixes)."""
        return next((r for r in self.responses if isinstance(r, InfoIdentity)), None)
