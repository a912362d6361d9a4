"""``graspaff serve --yarp NAME``: the ports, their registration, and keeping it.

:class:`YarpService` opens three ports on one event loop (its own thread), on this host's
address on the route to the name server — where the YARP peers that reach the name server
reach us, and the address YARP's own ports advertise — and registers them:

* ``NAME/rpc`` — questions as Bottles (``commands.py``), over the tcp and text carriers;
* ``NAME/announce:i`` — the robot writes "trial about to run" here (``announce OBJECT
  ACTION``, or just ``OBJECT ACTION``), as the socket's ANNOUNCE; acknowledged when the
  writer asks for a reply;
* ``NAME/tables:o`` — streams ``table (sha256 ...) (schema ...) ...`` each time the served
  table changes (``--follow``'s swaps); a new reader gets the current one first.

Before registering, a name that is registered to a port that still accepts connections is
refused (:class:`YarpNameTaken`): two servers never answer under one name. A watchdog
thread checks the registrations every ``watch_interval`` seconds and registers again what
the name server lost (it restarted, or forgot); a registration another live port took
over is left to it, with one warning. On stop, the names that still point to us are
unregistered.
"""

from __future__ import annotations

import logging
import socket
import threading

from graspaff.runtime.protocol.jsonlines import answer_object
from graspaff.runtime.protocol.responder import Responder
from graspaff.runtime.transport.server import ServerConfig, ServerThread
from graspaff.runtime.transport.yarp.bottle import Vocab
from graspaff.runtime.transport.yarp.commands import answer_bottle, to_bottle
from graspaff.runtime.transport.yarp.nameserver import (
    NameServer, NameServerError, Registration, find_name_server)
from graspaff.runtime.transport.yarp.ports import OutputPort, YarpPort, yarp_config

__all__ = ["YarpNameTaken", "YarpService", "alive", "check_port_name"]

_LOG = logging.getLogger("graspaff.runtime.transport.yarp")


class YarpNameTaken(NameServerError):
    """The name is registered to a port that is still there."""


def check_port_name(name: str) -> str:
    """A YARP port name prefix: ``/graspaff``, ``/robot/grasp`` (ValueError otherwise)."""
    if not name.startswith("/") or len(name) < 2 or any(c.isspace() for c in name) \
            or name.endswith("/") or any(c in name for c in "\"'()[]{}@"):
        raise ValueError(f"--yarp {name!r}: a YARP port name starts with '/', has no spaces, "
                         "quotes, brackets or '@' and does not end with '/' (e.g. /graspaff)")
    return name


def alive(address: tuple[str, int], timeout: float = 0.5) -> bool:
    """Whether something accepts TCP connections at ``address``."""
    try:
        with socket.create_connection(address, timeout=timeout):
            return True
    except OSError:
        return False


class _Ports:
    """The service's ports as one object with ``start``/``stop`` for a :class:`ServerThread`."""

    def __init__(self, ports):
        self.ports = ports

    async def start(self):
        started = []
        try:
            for p in self.ports:
                await p.start()
                started.append(p)
        except BaseException:
            for p in started:
                await p.stop()
            raise
        return self

    async def stop(self):
        for p in self.ports:
            await p.stop()


class YarpService:
    """The YARP side of ``graspaff serve`` (module docstring). ``source`` is the table
    holder; ``server`` an explicit ``HOST:PORT`` of the name server (else found as YARP
    finds it); ``config`` the socket server's bounds, applied per port."""

    def __init__(self, name: str, source, *, server: str | None = None,
                 config: ServerConfig | None = None, logger: logging.Logger | None = None,
                 on_announce=None, watch_interval: float = 1.0, timeout: float = 2.0):
        self.prefix = check_port_name(name)
        self.source, self.server, self.log = source, server, logger or _LOG
        self.config = config or ServerConfig()
        self.watch_interval, self.timeout = watch_interval, timeout
        self.responder = Responder(source, on_announce=on_announce, logger=self.log)
        self.names = {"rpc": f"{name}/rpc", "announce": f"{name}/announce:i",
                      "tables": f"{name}/tables:o"}
        self.ns: NameServer | None = None
        self.ports: dict[str, YarpPort] = {}
        self.registered: dict[str, Registration] = {}
        self.where = ""
        self._thread: ServerThread | None = None
        self._stop = threading.Event()
        self._watch: threading.Thread | None = None
        self._warned: set[str] = set()
        self.reregistrations = 0

    # --- start -----------------------------------------------------------------------
    def start(self) -> "YarpService":
        locate = (lambda: find_name_server(self.server))
        host, port, self.where = locate()
        self.ns = NameServer(host, port, timeout=self.timeout, locate=locate)
        local = self.ns.local_address_for()
        for name in self.names.values():
            reg = self.ns.query(name)
            if reg is not None and alive(reg.address):
                raise YarpNameTaken(f"--yarp {self.prefix}: {name} is already registered with the "
                                    f"YARP name server ({reg.host}:{reg.port}, still answering: "
                                    "another graspaff serve?); stop it or choose another NAME")
        cfg = yarp_config(self.config, local)
        rpc = YarpPort(self.names["rpc"], cfg, on_data=self._rpc, logger=self.log,
                       responder=self.responder)
        ann = YarpPort(self.names["announce"], cfg, on_data=self._announce, logger=self.log,
                       responder=self.responder)
        tables = OutputPort(self.names["tables"], cfg, resolve=self._resolve,
                            greeting=self.table_identity, logger=self.log)
        self.ports = {"rpc": rpc, "announce": ann, "tables": tables}
        self._thread = ServerThread(_Ports(list(self.ports.values()))).start()
        try:
            for key, name in self.names.items():
                h, p = self.ports[key].tcp_address
                self.registered[key] = self.ns.register(name, h, p)
        except BaseException:
            self.stop()
            raise
        self._watch = threading.Thread(target=self._watchdog, name="graspaff-yarp-names",
                                       daemon=True)
        self._watch.start()
        if hasattr(self.source, "on_swap"):   # a TableHolder: stream every swap
            previous = self.source.on_swap

            def swapped(new):
                if previous is not None:
                    previous(new)
                self.publish_table(new)
            self.source.on_swap = swapped
        return self

    def addresses(self) -> dict[str, tuple[str, int]]:
        return {self.names[k]: p.tcp_address for k, p in self.ports.items()}

    # --- the ports' handlers -----------------------------------------------------------
    def _rpc(self, items, error, wants_reply):
        return answer_bottle(items, self.responder, error)

    def _announce(self, items, error, wants_reply):
        if error is None and items and not (isinstance(items[0], str)
                                            and str(items[0]).casefold() == "announce"):
            items = ["announce", *items]
        reply = answer_bottle(items, self.responder, error)
        return reply if wants_reply else None

    def table_identity(self) -> list | None:
        """``table (q info) (sha256 ...) (schema ...) ...``: what the stream port sends."""
        out = answer_object({"q": "info"}, self.responder)
        if not out.get("ok"):
            return None
        bottle = to_bottle(out)
        return ["table", *bottle[1:]]

    def publish_table(self, table=None) -> None:
        """Stream the served table's identity (thread-safe: the reload loop calls it)."""
        thread, port = self._thread, self.ports.get("tables")
        if thread is None or port is None:
            return

        def send():
            identity = self.table_identity()
            if identity is not None:
                port.publish(identity)
        thread.call(send)

    def _resolve(self, name: str) -> tuple[str, int]:
        reg = self.ns.query(name) if self.ns is not None else None
        if reg is None:
            raise OSError(f"{name} is not registered with the YARP name server")
        return reg.address

    # --- keeping the registrations ---------------------------------------------------------
    def _watchdog(self) -> None:
        down = False
        while not self._stop.wait(self.watch_interval):
            try:
                for key, name in self.names.items():
                    mine = self.registered.get(key)
                    if mine is None:
                        continue
                    reg = self.ns.query(name)
                    if reg is not None and reg.address == mine.address:
                        continue
                    if reg is not None and alive(reg.address):
                        if name not in self._warned:
                            self._warned.add(name)
                            self.log.warning("YARP: %s is now registered to %s:%d, a live port; "
                                             "not taking it back", name, reg.host, reg.port)
                        continue
                    self.ns.register(name, *mine.address)
                    self.reregistrations += 1
                    self.log.info("YARP: registered %s again at %s:%d (the name server had %s)",
                                  name, mine.host, mine.port,
                                  "forgotten it" if reg is None else f"{reg.host}:{reg.port}")
                if down:
                    self.log.info("YARP: name server %s:%d answers again", self.ns.host, self.ns.port)
                down = False
            except NameServerError as exc:
                if not down:
                    self.log.warning("YARP: %s; the ports keep serving, registrations are "
                                     "renewed when it is back", exc)
                down = True

    # --- stop --------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()
        if self._watch is not None and self._watch is not threading.current_thread():
            self._watch.join(self.timeout * 4)
        for key, mine in list(self.registered.items()):
            name = self.names[key]
            try:
                reg = self.ns.query(name)
                if reg is not None and reg.address == mine.address:
                    self.ns.unregister(name)
            except NameServerError as exc:
                self.log.warning("YARP: cannot unregister %s (%s)", name, exc)
        self.registered.clear()
        if self._thread is not None:
            self._thread.stop()
            self._thread = None
