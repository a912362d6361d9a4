"""The socket server: the protocol's frames over TCP and UDP, JSON lines for scripts.

It only moves bytes; answers come from the :class:`Responder`. asyncio protocols (no task
per connection): every connection is a small state machine driven by the event loop.

* **TCP**: frames are ``[u8 n][u8 id offset][n - 1 payload bytes]`` each way; a client may
  pipeline any number of requests and gets the answers in order. A connection whose first
  byte is ``{`` speaks JSON lines instead (``jsonlines.py``); a binary frame can never start
  with 0x7B because ``n`` <= 9 for any well-formed request.
* **UDP** (``datagrams.py``): one frame per datagram, ``[u8 id offset][payload]`` (no length
  byte); a PDA answer is several datagrams. A datagram starting with ``{`` is one JSON
  request. At most ``udp_budget`` datagrams per loop iteration; a peer refused more than
  ``udp_refusals_per_second`` times in a second is ignored for the rest of it.

Why it is built this way: no client may stall another, hold a slot it does not use, or
flood the log (PROTOCOL.md promises the first).

* **Fairness.** A connection answers at most ``frame_budget`` frames (``line_budget`` JSON
  lines) and for at most ``turn_time`` seconds per event-loop iteration, then yields
  (``call_soon``) so every other connection, UDP and the timers get their turn; while more
  than one read (``read_size``) of its input is unanswered it does not read more (back
  pressure on the client, not a queue in the server). It stops answering the moment its
  transport is closing (the peer reset it) or its write buffer passes ``write_buffer``
  bytes; a client that does not drain its answers within ``write_timeout`` seconds is
  dropped. So unanswered input is bounded by two reads per connection, and pending output
  by the write buffer plus one turn of answers.
* **Slots.** At most ``max_connections`` connections and ``max_per_peer`` per peer address.
  A frame (or JSON line) must be complete within ``frame_timeout`` seconds of its first
  byte, and a connection with no complete frame for ``idle_timeout`` seconds is closed —
  dripping a byte at a time resets neither clock. When a limit is reached, a new connection
  evicts the stalest one in that scope rather than being turned away: first one that has not
  completed a frame ``evict_grace`` seconds after it was accepted (the oldest such: a real
  client sends its question at once, so it is never the oldest for long), else one that has
  not read its answers for ``evict_stalled`` seconds, else one idle for ``evict_idle``
  seconds; only if there is none is the newcomer refused.
* **Logs.** Client misbehaviour (refused frames, dropped and refused connections) goes to
  a :class:`ClientLog`: one line per peer per ``log_interval`` with counts. Nothing is ever
  written into a closing transport, so asyncio's "socket.send() raised exception." cannot
  repeat either.

Binds 127.0.0.1 by default.
"""

from __future__ import annotations

import asyncio
import logging
import random
import socket
import struct
import threading
import time
from dataclasses import dataclass

from graspaff.runtime.transport.clientlog import ClientLog
from graspaff.runtime.transport.connection import TcpConnection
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
    connect_rate: float | None = 100.0  # new connections per second per client address ...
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


def _reset(sock: socket.socket) -> None:
    """Close with an RST (SO_LINGER 0): a refused client learns at once, and no TIME_WAIT."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    except OSError:
        pass
    sock.close()


class SocketServer:
    """TCP and/or UDP server on one event loop. ``await start()`` / ``await stop()``."""

    def __init__(self, source=None, config: ServerConfig | None = None, *,
                 responder: Responder | None = None, logger: logging.Logger | None = None,
                 on_announce=None):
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

    # --- accepting ----------------------------------------------------------------------------
    # The server accepts by itself rather than through loop.create_server, which accepts up
    # to its whole backlog per wake-up and builds a transport before the protocol may refuse
    # it: under a connection flood that is hundreds of transports in one loop iteration.
    # Here at most accept_budget connections are taken per iteration, and a refused one is
    # reset on the bare socket, before any transport exists.
    def _listen(self, host: str, port: int) -> socket.socket:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                          flags=socket.AI_PASSIVE)[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(addr)
            sock.listen(self.config.listen_backlog)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        return sock

    def _accept_ready(self) -> None:
        # Drain the accept queue (up to accept_budget, for at most accept_time): a queue
        # left full makes the kernel drop the next SYN, and that client waits a whole
        # SYN retransmission (1 s). Refusals are cheap (an RST on the bare socket), so a
        # flood is taken off the queue faster than one process can connect.
        cfg = self.config
        until = time.perf_counter() + cfg.accept_time
        accept = self._listener.accept
        for k in range(cfg.accept_budget):
            if k & 7 == 7 and time.perf_counter() >= until:
                return
            try:
                sock, addr = accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # out of file descriptors, ...: try again next iteration
                self.client_log.note("(server)", f"accept() failures ({exc.strerror or exc})")
                return
            peer = str(addr[0])
            pressure = self._under_pressure()       # counts every connection
            if not self._may_connect(peer) and pressure:
                self.stats.rejected += 1
                self.client_log.note(peer, f"connections refused (over {cfg.connect_rate:g}/s)")
                _reset(sock)
                continue
            conn = TcpConnection(self, peer)
            if not self._admit(conn):
                _reset(sock)
                continue
            try:
                sock.setblocking(False)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if cfg.kernel_send_buffer:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, cfg.kernel_send_buffer)
            except OSError:
                pass
            make = getattr(self.loop, "_make_socket_transport", None)
            if make is not None:
                # What the selector loop's own server does for each accepted socket: no
                # task, coroutine and future per connection (connect_accepted_socket's
                # wrapping), which under a connection flood is most of an admission's cost.
                try:
                    make(sock, conn)
                except OSError:
                    conn.close()
                    sock.close()
                continue
            task = self.loop.create_task(self._attach(conn, sock))
            self._attaching.add(task)   # a strong reference until it is done
            task.add_done_callback(self._attaching.discard)

    def _under_pressure(self) -> bool:
        """Whether new connections arrive faster than ``connect_pressure`` a second (over
        the current and the last half second). Only then is the per-address rate enforced:
        below it every connection is cheap enough to admit, and a client that shares its
        address with a busy neighbour (or an attacker) is not refused for the neighbour's
        connections; above it the addresses over their rate are reset before any work."""
        now = time.monotonic()
        if now - self._accept_window[0] >= 0.5:
            self._accept_window = [now, 0, self._accept_window[1] if now - self._accept_window[0] < 1.0 else 0]
        start, count, last = self._accept_window
        self._accept_window[1] = count + 1
        limit = self.config.connect_pressure * 0.5
        return count + 1 > limit or last > limit

    def _may_connect(self, peer: str) -> bool:
        """The per-address token bucket of new connections (``connect_rate``/s)."""
        rate = self.config.connect_rate
        if rate is None:
            return True
        now = time.monotonic()
        b = self._connects.get(peer)
        if b is None:
            if len(self._connects) >= 4096:   # bounded bookkeeping: forget the full buckets
                full = now - self.config.connect_burst / rate
                self._connects = {p: v for p, v in self._connects.items() if v[1] > full}
            b = self._connects[peer] = [self.config.connect_burst, now]
        tokens = min(self.config.connect_burst, b[0] + (now - b[1]) * rate)
        b[1] = now
        if tokens < 1.0:
            b[0] = tokens
            return False
        b[0] = tokens - 1.0
        return True

    async def _attach(self, conn: TcpConnection, sock: socket.socket) -> None:
        try:
            await self.loop.connect_accepted_socket(lambda: conn, sock)
        except OSError:
            conn.close()
            sock.close()

    # --- slots ------------------------------------------------------------------------------
    def _admit(self, conn: TcpConnection) -> bool:
        """Take a slot for ``conn``, evicting the least useful connection if a limit is reached."""
        cfg, st = self.config, self.stats
        mine = self._by_peer.get(conn.peer, set())
        scope, why = None, None
        if len(mine) >= cfg.max_per_peer:
            scope, why = mine, "per-peer limit"
        elif len(self._conns) >= cfg.max_connections:
            scope, why = self._conns, "connection limit"
        if scope is not None:
            victim = self._least_useful(scope)
            if victim is None:
                st.rejected += 1
                self.client_log.note(conn.peer, f"connections refused ({why})")
                return False
            victim.close("evicted", f"connections evicted, least useful first ({why})")
        st.connections += 1
        st.accepted += 1
        self._conns.add(conn)
        self._by_peer.setdefault(conn.peer, set()).add(conn)
        return True

    def _least_useful(self, conns) -> TcpConnection | None:
        """The connection to evict: the lowest :meth:`TcpConnection.usefulness` (answers per
        second over about ``evict_window`` seconds, per byte it holds), the oldest first
        among equals; never one younger than ``evict_grace``; None if all are. Among more
        than ``evict_sample`` connections a random sample is compared (the cost of an
        admission stays bounded under a connection flood)."""
        now, cfg = time.monotonic(), self.config
        pool = list(conns)
        if len(pool) > cfg.evict_sample:
            pool = random.sample(pool, cfg.evict_sample)
        best, best_key = None, None
        for c in pool:
            if now - c.opened < cfg.evict_grace:
                continue
            key = (c.usefulness(now), c.opened)
            if best_key is None or key < best_key:
                best, best_key = c, key
        return best

    def _release(self, conn: TcpConnection) -> None:
        if conn in self._conns:
            self._conns.discard(conn)
            self.stats.connections -= 1
            mine = self._by_peer.get(conn.peer)
            if mine is not None:
                mine.discard(conn)
                if not mine:
                    del self._by_peer[conn.peer]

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
        if cfg.tcp_port is not None:
            self._listener = self._listen(cfg.host, cfg.tcp_port)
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
