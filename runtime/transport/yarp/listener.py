"""Listen for the robot's announcements on a YARP input port (the TUI's ``--follow-yarp``).

The port is registered with the YARP name server (found as YARP finds it); the controller
writes ``OBJECT ACTION`` (or ``announce OBJECT ACTION``, the RPC port's form) to it —
``yarp write /robot/announce:o PORT``, or its own output port connected to it. It has the
UDP :class:`~graspaff.runtime.transport.announce.AnnounceListener`'s face: ``receive``,
``address``, ``close``, ``describe``; Bottles that are not an announcement are answered
with an error Bottle (when the writer wants a reply) and noted in :attr:`rejections`.
"""

from __future__ import annotations

import logging
import queue

from graspaff.runtime.protocol.codec import Announce, Layout
from graspaff.runtime.protocol.jsonlines import request_from_json
from graspaff.runtime.transport.announce import describe_announce
from graspaff.runtime.transport.server import ServerConfig, ServerThread
from graspaff.runtime.transport.yarp.bottle import Vocab, to_text
from graspaff.runtime.transport.yarp.commands import error_bottle, request_object
from graspaff.runtime.transport.yarp.nameserver import NameServer, find_name_server
from graspaff.runtime.transport.yarp.ports import YarpPort, yarp_config
from graspaff.runtime.transport.yarp.service import YarpNameTaken, alive, check_port_name

__all__ = ["YarpAnnounceListener"]


class YarpAnnounceListener:
    """A registered YARP input port ``name`` that queues decoded announcements."""

    def __init__(self, name: str, *, layout: Layout | None = None, server: str | None = None,
                 logger: logging.Logger | None = None):
        self.name = check_port_name(name)
        self.layout = layout or Layout.default()
        self.log = logger or logging.getLogger("graspaff.yarp.listen")
        self.received = self.invalid = 0
        self.rejections: list[str] = []
        self._queue: queue.Queue = queue.Queue(maxsize=1024)
        host, port, _ = find_name_server(server)
        self.ns = NameServer(host, port)
        reg = self.ns.query(name)
        if reg is not None and alive(reg.address):
            raise YarpNameTaken(f"{name} is already registered with the YARP name server "
                                f"({reg.host}:{reg.port}, still answering); choose another name")
        cfg = yarp_config(ServerConfig(max_connections=16, max_per_peer=16), self.ns.local_address_for())
        self.port = YarpPort(name, cfg, on_data=self._on_data, logger=self.log)
        self._thread = ServerThread(self.port).start()
        try:
            self.ns.register(name, *self.port.tcp_address)
        except BaseException:
            self._thread.stop()
            raise

    @property
    def address(self) -> tuple[str, int]:
        return self.port.tcp_address

    def _on_data(self, items, error, wants_reply):
        try:
            if error is not None:
                raise ValueError(str(error))
            if not (items and isinstance(items[0], str) and str(items[0]).casefold() == "announce"):
                items = ["announce", *items]
            obj = request_object(items, self.layout)
            ann = request_from_json(obj, self.layout, ())
        except Exception as exc:  # noqa: BLE001 — every refusal is noted, none is raised
            self.invalid += 1
            text = f"bottle {to_text(items or [])[:80]}: {exc}"
            if len(self.rejections) < 100:
                self.rejections.append(text)
            return error_bottle(getattr(exc, "error", "value_out_of_range"), str(exc))
        if not isinstance(ann, Announce):
            return error_bottle("unknown_message", "this port takes announcements")
        self.received += 1
        try:
            self._queue.put_nowait(ann)
        except queue.Full:
            self.log.warning("%s: announcements are not being read; dropped one", self.name)
        return [Vocab("ok"), ["q", "announce"]]

    def receive(self, timeout: float | None = None) -> Announce | None:
        """The next announcement, or ``None`` after ``timeout`` seconds."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def describe(self, ann: Announce) -> str:
        return describe_announce(ann, self.layout)

    def close(self) -> None:
        try:
            reg = self.ns.query(self.name)
            if reg is not None and reg.address == self.port.tcp_address:
                self.ns.unregister(self.name)
        except OSError as exc:
            self.log.warning("cannot unregister %s (%s)", self.name, exc)
        self._thread.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
