"""Listen for ANNOUNCE messages: the controller says which object and action it is executing.

The operator UI follows the robot with this: it listens on the CAN bus (next to the bridge,
or alone) or on a UDP port the controller sends its announcements to, and gets decoded
:class:`~graspaff.runtime.protocol.codec.Announce` messages. Passive: a listener never answers
(the bridge or the socket server sends the ANNOUNCE_ACK); frames that are not a valid
ANNOUNCE are skipped and counted. Usage::

    with AnnounceListener.udp(port=7601) as listen:        # or AnnounceListener.can(bus)
        for ann in listen.iter(timeout=0.5, stop_event=stop):
            print(listen.describe(ann))                    # "dvd: large-power/rotate"

:meth:`AnnounceListener.receive` returns one announcement or ``None`` after ``timeout``, for
polling from a UI timer or worker. UDP datagrams are ``[0x05][8-byte payload]``, exactly the
socket server's format, so a controller can send the same datagram to both.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Iterator

from graspaff.runtime.protocol.dbc import check_base_id
from graspaff.runtime.protocol.codec import ANNOUNCE, DEFAULT_BASE_ID, Announce, Layout, ProtocolError, decode_request

__all__ = ["AnnounceListener", "describe_announce", "object_of"]


def object_of(ann: Announce, layout: Layout) -> tuple[str | None, tuple[int | None, ...]]:
    """``(catalog name or None, feature codes)`` of an announcement. Announced features that
    match exactly one catalog object give that object's name."""
    if ann.object_id is not None:
        name, feats = layout.catalog[ann.object_id]
        return name, feats
    matches = [n for n, f in layout.catalog if tuple(f) == tuple(ann.features)]
    return (matches[0] if len(matches) == 1 else None), ann.features


def describe_announce(ann: Announce, layout: Layout) -> str:
    """One line: ``dvd: large-power/rotate`` (features spelled out when not a catalog object)."""
    name, feats = object_of(ann, layout)
    if name is None:
        name = ",".join("?" if c is None else st[c] for c, st in zip(feats, layout.object_states))
    return f"{name}: {layout.action_name(layout.action_index(ann.action))}"


class AnnounceListener:
    """Decoded announcements from a CAN bus or a UDP socket. Build with :meth:`can` or
    :meth:`udp`; close with :meth:`close` (or use as a context manager)."""

    def __init__(self, *, layout: Layout | None = None, bus=None, sock: socket.socket | None = None,
                 base_id: int = DEFAULT_BASE_ID, own_socket: bool = False):
        if (bus is None) == (sock is None):
            raise ValueError("give exactly one of bus and sock")
        self.layout = layout or Layout.default()
        self.bus, self.sock, self._own = bus, sock, own_socket
        self.can_id = check_base_id(base_id) + ANNOUNCE
        self.received = 0
        self.invalid = 0

    @classmethod
    def can(cls, bus, *, base_id: int = DEFAULT_BASE_ID, layout: Layout | None = None) -> "AnnounceListener":
        """Listen on an existing ``can.BusABC`` (not shut down by :meth:`close`). With python-can's
        virtual bus, open a second bus on the controller's channel: buses see each other."""
        return cls(layout=layout, bus=bus, base_id=base_id)

    @classmethod
    def udp(cls, port: int, host: str = "127.0.0.1", *, layout: Layout | None = None) -> "AnnounceListener":
        """Bind a UDP socket on ``host:port`` (port 0 picks one: see :attr:`address`)."""
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            raise
        return cls(layout=layout, sock=sock, own_socket=True)

    @property
    def address(self) -> tuple[str, int] | None:
        return self.sock.getsockname()[:2] if self.sock is not None else None

    def _decode(self, payload: bytes) -> Announce | None:
        try:
            ann = decode_request(ANNOUNCE, payload, self.layout)
        except ProtocolError:
            self.invalid += 1
            return None
        self.received += 1
        return ann

    def receive(self, timeout: float | None = None) -> Announce | None:
        """The next valid announcement, or ``None`` once ``timeout`` seconds pass without one."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if self.bus is not None:
                msg = self.bus.recv(timeout=left)
                if msg is None:
                    return None
                if (msg.arbitration_id == self.can_id and not msg.is_extended_id
                        and not msg.is_remote_frame and not msg.is_error_frame):
                    ann = self._decode(bytes(msg.data))
                    if ann is not None:
                        return ann
            else:
                self.sock.settimeout(left)
                try:
                    data, _ = self.sock.recvfrom(64)
                except (socket.timeout, BlockingIOError):
                    return None
                if data[:1] == bytes((ANNOUNCE,)):
                    ann = self._decode(data[1:])
                    if ann is not None:
                        return ann
                else:
                    self.invalid += 1
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def iter(self, *, timeout: float = 0.5, stop_event: threading.Event | None = None) -> Iterator[Announce]:
        """Yield announcements until ``stop_event`` is set (checked every ``timeout`` s)."""
        while stop_event is None or not stop_event.is_set():
            ann = self.receive(timeout)
            if ann is not None:
                yield ann

    def describe(self, ann: Announce) -> str:
        return describe_announce(ann, self.layout)

    def close(self) -> None:
        if self.sock is not None and self._own:
            self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
