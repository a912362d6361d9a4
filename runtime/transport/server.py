"""The socket server: the protocol's frames over TCP and UDP, JSON lines for scripts.

It only moves bytes; answers come from the :class:`Responder`. asyncio protocols (no task
per connection): every connection is a small state machine driven by the event loop.

* **TCP**: frames are ``[u8 n][u8 id offset][n - 1 payload bytes]`` each way; a client may
  pipeline any number of requests and gets the answers in order. A connection whose first
  byte is ``{`` (or 0xEF, a UTF-8 byte order mark's, refused as ``bad_encoding``) speaks JSON
  lines instead (``jsonlines.py``); a well-formed binary request never starts with either,
  because ``n`` <= 9.
* **UDP** (``datagrams.py``): one frame per datagram, ``[u8 id offset][payload]`` (no length
  byte); a PDA answer is several datagrams. A datagram starting with ``{`` is one JSON
  request. Every datagram, valid or not, is paid for from its (address, port) source's token
  bucket; nothing is muted by address (the reasoning is in ``datagrams.py``).

Why it is built this way: no client may stall another, hold a slot it does not use, or
flood the log (PROTOCOL.md promises the first).

* **Fairness.** A connection answers at most ``frame_budget`` frames (``line_budget`` JSON
  lines, a run of blank lines counting one and at most ``blank_budget`` blank lines) and for
  at most ``turn_time`` seconds per event-loop iteration — every unit of input counts, and
  the clock is read whatever was answered — then yields (``call_soon``) so every other
  connection, UDP and the timers get their turn; while more than one read (``read_size``)
  of its input is unanswered it does not read more (back pressure on the client, not a
  queue in the server). Blank lines are no one's work: beyond ``blank_rate`` a second a
  connection's reading pauses until it may send more. It stops answering the moment its
  transport is closing (the peer reset it) or its write buffer passes ``write_buffer``
  bytes; a client that does not drain its answers within ``write_timeout`` seconds is
  dropped. So unanswered input is bounded by two reads per connection, and pending output
  by the write buffer plus one turn of answers.
* **Accepting.** Each wake-up of the listener drains the accept queue (``accept_budget``
  connections or ``accept_time`` seconds): a full queue makes the kernel drop SYNs and a
  client waits a whole retransmission (1 s). When all addresses together connect faster
  than ``connect_pressure`` a second, an address past its own ``connect_rate`` (a token
  bucket, ``connect_burst``) is reset before any transport exists — the cheapest answer;
  below that pressure nobody is refused for a neighbour's rate.
* **Slots.** At most ``max_connections`` connections and ``max_per_peer`` per peer address.
  A frame (or JSON line) must be complete within ``frame_timeout`` seconds of its first
  byte, and a connection with no complete frame for ``idle_timeout`` seconds is closed —
  dripping a byte at a time resets neither clock. When a limit is reached, a newcomer
  evicts the *least useful* connection in that scope (:meth:`TcpConnection.usefulness`:
  answers per second over about ``evict_window`` seconds, per byte it holds), never one
  younger than ``evict_grace``; so a slot costs an attacker real questions at the rate of
  the busiest clients, not 5 bytes a second. Only if every candidate is that young is the
  newcomer refused. Among more than ``evict_sample`` connections a random sample is
  compared, to bound an admission's cost.
* **Logs.** Client misbehaviour (refused frames, dropped and refused connections) goes to
  a :class:`ClientLog`: at most 8 lines in any ``log_interval`` (10 s), with counts.
  Nothing is ever written into a closing transport, so asyncio's "socket.send() raised
  exception." cannot repeat either.

Binds 127.0.0.1 by default.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
import time
from dataclasses import dataclass

from graspaff.runtime.transport.clientlog import ClientLog
from graspaff.runtime.transport.connection import TcpConnection
from graspaff.runtime.transport.slots import SlotKeeper
from graspaff.runtime.transport.datagrams import UdpEndpoint
from graspaff.runtime.protocol.responder import Responder

__all__ = ["ServerConfig", "ServerStats", "ServerThread", "SocketServer"]

_LOG = logging.getLogger("graspaff.runtime.transport.server")


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Where to listen and the bounds. A port of 0 picks a free one; ``None`` disables.
    Times are seconds; see the module docstring for what each bound does."""

    host: str = "127.0.0.1"
    tcp_port: int | None = 7600
    udp_port: int | None = None
    json_lines: bool = True
    # slots
    max_connections: int = 256
    max_per_peer: int = 64
    listen_backlog: int = 4096
    accept_budget: int = 4096       # at most this many accepts per loop iteration ...
    accept_time: float = 0.002      # ... or for this long: the queue is drained, not sipped
    connect_rate: float | None = 50.0   # new connections per second per client address ...
    connect_burst: float = 64.0     # ... (a token bucket); beyond it reset before any transport,
    connect_pressure: float = 400.0  # when all addresses together connect faster than this
    evict_grace: float = 0.01       # a connection younger than this is never evicted
    evict_window: float = 10.0      # answers are counted over about this many seconds
    evict_sample: int = 16          # eviction compares at most this many connections
    # deadlines
    idle_timeout: float = 60.0      # no complete frame for this long: closed
    frame_timeout: float = 2.0      # first byte to last byte of one frame or JSON line
    write_timeout: float = 5.0      # answers not drained for this long: dropped
    # one connection's turn of the event loop
    frame_budget: int = 128
    line_budget: int = 16           # JSON lines per turn (a run of blank lines counts one) ...
    blank_budget: int = 4096        # ... and at most this many blank lines per turn;
    blank_rate: float = 1000.0      # beyond this many a second (this many at once) reading
    blank_burst: int = 4096         # pauses until the connection may send more
    turn_time: float = 0.00025
    read_size: int = 16 * 1024      # bytes per read; more unanswered input pauses reading
    write_buffer: int = 64 * 1024   # answers waiting for the client beyond this: stop answering
    # UDP (datagrams.py): a token bucket per (address, port) source
    udp_budget: int = 256           # datagrams per loop iteration ...
    udp_turn_time: float = 0.002    # ... or for this long
    udp_rate: float | None = 1000.0  # tokens per second per source (None: no limit)
    udp_burst: float = 100.0
    udp_ip_rate: float = 2000.0     # one bucket per address for its sources not in good standing
    udp_ip_burst: float = 200.0
    udp_good_per_ip: int = 64       # sources of one address in good standing at once
    udp_trial: int = 2              # valid datagrams a new source may send past an empty address bucket
    udp_forget: float = 10.0        # a source silent this long is forgotten
    udp_sources: int = 8192         # sources with a bucket of their own
    log_interval: float = 10.0      # the client log's interval
    kernel_send_buffer: int | None = None  # SO_SNDBUF per connection (None: the OS default)
    kernel_recv_buffer: int | None = 256 * 1024  # SO_RCVBUF per connection (None: autotuned)


@dataclass
class ServerStats:
    """Counters (they only grow) and the current number of connections."""

    connections: int = 0
    accepted: int = 0
    rejected: int = 0
    evicted: int = 0
    idle_closed: int = 0
    deadline_closed: int = 0   # a frame not completed within frame_timeout
    slow_dropped: int = 0
    frames: int = 0            # request frames answered over TCP
    refused_frames: int = 0    # ... of which answered with ERROR
    json_lines: int = 0
    datagrams: int = 0
    udp_dropped: int = 0


class SocketServer(SlotKeeper):
    """TCP and/or UDP server on one event loop. ``await start()`` / ``await stop()``."""

    def __init__(self, source=None, config: ServerConfig | None = None, *,
                 responder: Responder | None = None, logger: logging.Logger | None = None,
                 on_announce=None, listener: socket.socket | None = None):
        # ``listener``: a TCP socket already listening, accepted on instead of binding one
        # (serve --follow binds before its follower starts, which inherits it; cmd_follow)
        self._adopted = listener
        self.config = config or ServerConfig()
        self.log = logger or _LOG
        self.responder = responder or Responder(source, on_announce=on_announce, logger=self.log)
        self.client_log = ClientLog(self.log, interval=self.config.log_interval)
        self.stats = ServerStats()
        self.loop: asyncio.AbstractEventLoop | None = None
        self._listener: socket.socket | None = None
        self._attaching: set[asyncio.Task] = set()
        self._udp: UdpEndpoint | None = None
        self._conns: set[TcpConnection] = set()
        self._by_peer: dict[str, set[TcpConnection]] = {}
        self._connects: dict[str, list[float]] = {}   # address -> [tokens, when] of new connections
        self._accept_window = [0.0, 0, 0]   # [start, connections in this half second, in the last]
        self._sweeper: asyncio.TimerHandle | None = None
        self.tcp_address: tuple[str, int] | None = None
        self.udp_address: tuple[str, int] | None = None

    def _sweep(self) -> None:
        """Housekeeping, a few times a second: the deadlines of every connection, and the
        client log's periodic lines. One timer for all connections, not one each."""
        now, cfg = time.monotonic(), self.config
        for c in list(self._conns):
            if c.write_paused and c.stall_since is not None and now - c.stall_since >= cfg.write_timeout:
                c.close("slow_dropped", "connections dropped (not reading their answers)")
            elif c.partial_since is not None and now - c.partial_since >= cfg.frame_timeout:
                c.close("deadline_closed",
                        f"connections dropped (a frame not complete within {cfg.frame_timeout:g} s)")
            elif not c.write_paused and now - c.progress >= cfg.idle_timeout:
                c.close("idle_closed")
        self.client_log.flush()
        self._sweeper = self.loop.call_later(self._sweep_every(), self._sweep)

    def _sweep_every(self) -> float:
        cfg = self.config
        return max(0.01, min(0.25, cfg.frame_timeout / 4, cfg.idle_timeout / 4, cfg.write_timeout / 4))

    # --- start and stop ---------------------------------------------------------------------
    async def start(self) -> "SocketServer":
        self.loop = asyncio.get_running_loop()
        cfg = self.config
        if self._adopted is not None or cfg.tcp_port is not None:
            if self._adopted is not None:
                self._adopted.setblocking(False)
            self._listener = self._adopted or self._listen(cfg.host, cfg.tcp_port)
            self.tcp_address = self._listener.getsockname()[:2]
            self.loop.add_reader(self._listener, self._accept_ready)
            self.log.info("TCP server on %s:%d", *self.tcp_address)
        if cfg.udp_port is not None:
            self._udp = UdpEndpoint(self, cfg.host, cfg.udp_port)
            self.udp_address = self._udp.address
            self.log.info("UDP server on %s:%d", *self.udp_address)
        self._sweeper = self.loop.call_later(self._sweep_every(), self._sweep)
        return self

    async def stop(self) -> None:
        if self._sweeper is not None:
            self._sweeper.cancel()
            self._sweeper = None
        if self._listener is not None:
            self.loop.remove_reader(self._listener)
            self._listener.close()
            self._listener = None
        for c in list(self._conns):
            c.close()
        for task in list(self._attaching):
            task.cancel()
        if self._attaching:
            await asyncio.gather(*self._attaching, return_exceptions=True)
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        await asyncio.sleep(0)  # let the aborted transports run their connection_lost
        self.client_log.flush(force=True)


class ServerThread:
    """Runs a :class:`SocketServer` on its own event loop in a thread (for synchronous code:
    the demo, tests, ``graspaff serve`` next to the CAN bridge)."""

    def __init__(self, server: SocketServer):
        self.server = server
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="graspaff-socket-server", daemon=True)
        self._started = threading.Event()
        self._error: BaseException | None = None

    def _run(self):
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self.server.start())
        except BaseException as exc:  # bind failure: report to start()
            self._error = exc
            self._started.set()
            return
        self._started.set()
        self._loop.run_forever()
        self._loop.run_until_complete(self.server.stop())
        # nothing may be left pending when the loop closes ("Task was destroyed ...")
        pending = [t for t in asyncio.all_tasks(self._loop) if not t.done()]
        for t in pending:
            t.cancel()
        if pending:
            self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        self._loop.close()

    def start(self, timeout: float = 5.0) -> "ServerThread":
        self._thread.start()
        self._started.wait(timeout)
        if self._error is not None:
            raise self._error
        return self

    def call(self, fn, *args):
        """Run ``fn(*args)`` on the server's loop (thread-safe)."""
        self._loop.call_soon_threadsafe(fn, *args)

    def stop(self, timeout: float = 5.0) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
