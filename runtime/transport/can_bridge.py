"""The CAN bridge: serves a table on any python-can bus. It only moves frames.

python-can is imported here only, and lazily (inside functions), so the runtime loads on a
controller without it. Three layers, each usable alone:

* :class:`BridgeCore` — pure: which frames are ours (standard 11-bit data frames with ids
  base..base+0x0F; extended-id, remote, error and CAN FD frames and every other id are
  ignored), and the response frames for one of them (via the :class:`Responder`).
* :func:`serve_bus` — the documented entry point: runs the core on an existing
  ``can.BusABC`` until ``stop_event`` is set. Tests and other programs run it on the
  in-process virtual bus; :class:`BridgeThread` runs it in a thread and stops it.
* :class:`CanBridge` — builds the bus from interface / channel / bitrate (or python-can's own
  config file and environment), and reconnects with backoff when the bus fails.

:class:`CanClient` is the reference client (used by ``graspaff client --can``). In one
process, on the virtual bus::

    import can
    from graspaff.runtime import load_table
    from graspaff.runtime.transport.can_bridge import BridgeThread, CanClient
    from graspaff.runtime.protocol.codec import Layout, StabilityRequest

    table = load_table("tables/grasp.msgpack")
    server_bus = can.Bus(interface="virtual", channel="robot")
    client = CanClient(can.Bus(interface="virtual", channel="robot"), Layout.from_schema(table.schema))
    with BridgeThread(server_bus, table):       # serve_bus(server_bus, table) in a thread
        answer = client.ask(StabilityRequest(seq=0, object_id=8, action=(0, 0)))   # dvd
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from graspaff.runtime.transport.client import Answer, Correlator, SchemaCheck
from graspaff.runtime.protocol.dbc import check_base_id
from graspaff.runtime.protocol.codec import DEFAULT_BASE_ID, RESPONSE_OFFSET, Layout, ProtocolError, Request
from graspaff.runtime.protocol.responder import Responder

__all__ = ["BridgeCore", "BridgeStats", "BridgeThread", "BusFailed", "CanBridge", "CanClient",
           "serve_bus"]

_LOG = logging.getLogger("graspaff.runtime.can")


class BusFailed(Exception):
    """The bus kept failing; :class:`CanBridge` reconnects when it sees this."""


@dataclass
class BridgeStats:
    """Counters of one bridge (read them from any thread; they only grow)."""

    received: int = 0        # frames read from the bus
    ignored: int = 0         # not ours: other ids, extended, remote, error, FD frames
    answered: int = 0        # requests answered (with any number of frames)
    sent: int = 0            # frames sent
    send_errors: int = 0
    bus_errors: int = 0
    reconnects: int = 0
    errors_by_code: dict = field(default_factory=dict)


class BridgeCore:
    """Frame filter + responder, no I/O: ``handle_frame`` returns ``(can_id, payload)`` pairs."""

    def __init__(self, responder: Responder, base_id: int = DEFAULT_BASE_ID):
        self.responder = responder
        self.base_id = check_base_id(base_id)
        self.stats = BridgeStats()

    def handle_frame(self, arbitration_id: int, data: bytes, *, is_extended_id: bool = False,
                     is_remote_frame: bool = False, is_error_frame: bool = False,
                     is_fd: bool = False) -> list[tuple[int, bytes]]:
        """Answer one received frame (an empty list for a frame that is not ours)."""
        st = self.stats
        st.received += 1
        offset = arbitration_id - self.base_id
        if (is_extended_id or is_remote_frame or is_error_frame or is_fd
                or not 0 <= offset < RESPONSE_OFFSET):
            st.ignored += 1
            return []
        out = self.responder.handle(offset, bytes(data))
        st.answered += 1
        if out and out[0][0] == 0x1F:
            code = out[0][1][1]
            st.errors_by_code[code] = st.errors_by_code.get(code, 0) + 1
        return [(self.base_id + off, payload) for off, payload in out]

    def handle_message(self, msg) -> list[tuple[int, bytes]]:
        """:meth:`handle_frame` for a ``can.Message``."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            st = self.stats
            st.received += 1
            st.ignored += 1
            return []
        return self.handle_frame(msg.arbitration_id, msg.data)


def serve_bus(bus, source=None, *, base_id: int = DEFAULT_BASE_ID,
              stop_event: threading.Event | None = None, logger: logging.Logger | None = None,
              poll_interval: float = 0.05, send_timeout: float = 0.05,
              max_consecutive_errors: int | None = None, core: BridgeCore | None = None,
              on_announce: Callable | None = None) -> BridgeStats:
    """Serve ``source`` (a TableHolder, a Table or None) on ``bus`` until ``stop_event`` is set.

    ``bus`` is any ``can.BusABC``; it is not shut down here (its owner does that). Receive and
    send errors are logged and counted, never raised — unless ``max_consecutive_errors``
    receive errors follow each other, then :class:`BusFailed` is raised so the caller can
    rebuild the bus. Pass ``core`` to serve a different frame handler (benchmarks use an echo).
    Returns the counters.
    """
    import can

    log = logger or _LOG
    stop = stop_event or threading.Event()
    if core is None:
        core = BridgeCore(Responder(source, on_announce=on_announce, logger=log), base_id)
    st = core.stats
    consecutive = 0
    log.info("CAN bridge serving on %s, request ids 0x%03X..0x%03X", bus.channel_info,
             core.base_id, core.base_id + 0x0F)
    # Bound once: the loop runs per frame. A fresh can.Message per answer frame (python-can
    # does not promise that an interface has copied a message when send() returns).
    recv, send, handle, message = bus.recv, bus.send, core.handle_message, can.Message
    while not stop.is_set():
        try:
            msg = recv(timeout=poll_interval)
        except (can.CanError, OSError) as exc:
            st.bus_errors += 1
            consecutive += 1
            if st.bus_errors == 1 or st.bus_errors % 100 == 0:
                log.warning("CAN receive error (%d so far): %s", st.bus_errors, exc)
            if max_consecutive_errors is not None and consecutive >= max_consecutive_errors:
                raise BusFailed(f"{consecutive} receive errors in a row: {exc}") from exc
            stop.wait(min(0.5, 0.01 * consecutive))  # do not spin on a dead bus
            continue
        consecutive = 0
        if msg is None:
            continue
        for can_id, payload in handle(msg):
            try:
                send(message(arbitration_id=can_id, data=payload, is_extended_id=False),
                     timeout=send_timeout)
                st.sent += 1
            except (can.CanError, OSError) as exc:
                st.send_errors += 1
                if st.send_errors == 1 or st.send_errors % 100 == 0:
                    log.warning("CAN send error (%d so far), answer 0x%03X dropped: %s",
                                st.send_errors, can_id, exc)
        if log.isEnabledFor(logging.DEBUG):
            log.debug("frame 0x%03X %s", msg.arbitration_id, bytes(msg.data).hex())
    log.info("CAN bridge stopped: %d received, %d answered, %d sent, %d bus errors",
             st.received, st.answered, st.sent, st.bus_errors)
    return st


class BridgeThread:
    """:func:`serve_bus` on an existing bus, in a daemon thread, stopped on exit::

        with BridgeThread(server_bus, table, base_id=0x600, poll_interval=0.02) as bridge:
            ...                          # ask over another bus on the same channel
        bridge.stats                     # serve_bus's counters once it has returned

    ``source`` and every keyword argument but ``join_timeout`` go to :func:`serve_bus`
    (``stop_event`` too; one is made when not given). :meth:`stop` (also on leaving the
    ``with`` block) sets the stop event and waits at most ``join_timeout`` seconds for the
    thread; serve_bus notices the event within ``poll_interval``. Like serve_bus, this does
    not shut the bus down: its owner does, after :meth:`stop`. What serve_bus raised (e.g.
    :class:`BusFailed`) is kept in ``error`` and also reaches ``threading.excepthook``.
    """

    def __init__(self, bus, source=None, *, join_timeout: float = 5.0, **serve_kwargs):
        self.bus, self.join_timeout = bus, join_timeout
        self.stop_event: threading.Event = serve_kwargs.pop("stop_event", None) or threading.Event()
        self.stats: BridgeStats | None = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(source, serve_kwargs),
                                       name="graspaff-can-serve", daemon=True)

    def _run(self, source, serve_kwargs: dict) -> None:
        try:
            self.stats = serve_bus(self.bus, source, stop_event=self.stop_event, **serve_kwargs)
        except BaseException as exc:
            self.error = exc
            raise

    def start(self) -> "BridgeThread":
        """Start serving (once); returns ``self``."""
        self.thread.start()
        return self

    def stop(self, timeout: float | None = None) -> bool:
        """Set the stop event and join the thread (``timeout`` defaults to ``join_timeout``);
        True when the thread has ended."""
        self.stop_event.set()
        if self.thread.ident is not None:
            self.thread.join(self.join_timeout if timeout is None else timeout)
        return not self.thread.is_alive()

    def __enter__(self) -> "BridgeThread":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class CanBridge:
    """A bridge that owns its bus: built from interface/channel/bitrate (``None`` = python-can's
    config), rebuilt with exponential backoff whenever it fails. ``run`` blocks; ``start`` /
    ``stop`` run it in a thread."""

    def __init__(self, source=None, *, interface: str | None = None, channel=None,
                 bitrate: int | None = None, base_id: int = DEFAULT_BASE_ID,
                 bus_kwargs: dict | None = None, logger: logging.Logger | None = None,
                 on_announce: Callable | None = None, bus_factory: Callable | None = None,
                 backoff: tuple[float, float] = (0.2, 5.0), max_consecutive_errors: int = 5):
        self.log = logger or _LOG
        self.core = BridgeCore(Responder(source, on_announce=on_announce, logger=self.log), base_id)
        self.kwargs = dict(bus_kwargs or {})
        for k, v in (("interface", interface), ("channel", channel), ("bitrate", bitrate)):
            if v is not None:
                self.kwargs[k] = v
        self.bus_factory = bus_factory
        self.backoff, self.max_errors = backoff, max_consecutive_errors
        self.stop_event = threading.Event()
        self.ready = threading.Event()   # set while a bus is up
        self.config_error: Exception | None = None  # set when the bus can never open as configured
        self._thread: threading.Thread | None = None

    @property
    def stats(self) -> BridgeStats:
        return self.core.stats

    def _open(self):
        if self.bus_factory is not None:
            return self.bus_factory()
        import can
        return can.Bus(**self.kwargs)

    def run(self) -> BridgeStats:
        """Serve until :meth:`stop`; reconnect on failure."""
        import can
        delay = self.backoff[0]
        while not self.stop_event.is_set():
            try:
                bus = self._open()
            except (can.CanInterfaceNotImplementedError, ValueError, TypeError, ImportError) as exc:
                # a wrong interface name or argument will not fix itself: stop, say why
                self.config_error = exc
                self.log.error("cannot open CAN bus %s: %s", self.kwargs, exc)
                self.stop_event.set()
                break
            except (can.CanError, OSError) as exc:  # device absent or busy: retry
                self.log.warning("cannot open CAN bus %s: %s; retrying in %.1f s", self.kwargs, exc, delay)
                self.stop_event.wait(delay)
                delay = min(delay * 2, self.backoff[1])
                continue
            delay = self.backoff[0]
            self.ready.set()
            try:
                serve_bus(bus, base_id=self.core.base_id, stop_event=self.stop_event, logger=self.log,
                          max_consecutive_errors=self.max_errors, core=self.core)
            except BusFailed as exc:
                self.core.stats.reconnects += 1
                self.log.warning("CAN bus failed (%s); reconnecting", exc)
            finally:
                self.ready.clear()
                try:
                    bus.shutdown()
                except Exception as exc:  # a broken bus may fail to close; keep going
                    self.log.debug("bus shutdown failed: %s", exc)
        return self.core.stats

    def start(self) -> "CanBridge":
        self._thread = threading.Thread(target=self.run, name="graspaff-can-bridge", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self.stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout)


class CanClient(SchemaCheck):
    """Reference CAN client on an existing bus: send a request, collect its answer frames.
    Checks the schema once before its first question (``check_schema=False`` skips it)."""

    def __init__(self, bus, layout: Layout, *, base_id: int = DEFAULT_BASE_ID, timeout: float = 1.0,
                 check_schema: bool = True):
        self.bus, self.layout, self.timeout = bus, layout, timeout
        self.base_id = check_base_id(base_id)
        self.corr = Correlator(layout)
        self.check_schema = check_schema

    def ask(self, req: Request) -> Answer:
        """Send ``req`` and wait (at most ``timeout``) for every frame of its answer."""
        self._ensure_checked()
        return self._ask_one(req)

    def _ask_one(self, req: Request) -> Answer:
        import can
        req, off, payload = self.corr.prepare(req)
        self.bus.send(can.Message(arbitration_id=self.base_id + off, data=payload, is_extended_id=False))
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is None:
                break
            off = msg.arbitration_id - self.base_id
            if msg.is_extended_id or msg.is_remote_frame or not RESPONSE_OFFSET <= off <= 0x1F:
                continue
            try:
                a = self.corr.feed(off, bytes(msg.data))
            except ProtocolError as exc:
                _LOG.warning("malformed answer frame 0x%03X: %s", msg.arbitration_id, exc)
                continue
            if a is not None and a.request.seq == req.seq:
                return a
        self.corr.forget()
        raise TimeoutError(f"no complete answer to {type(req).__name__} seq {req.seq} "
                           f"within {self.timeout} s")
