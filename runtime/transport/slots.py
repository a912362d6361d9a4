"""The socket server's TCP slots: accepting connections and deciding who keeps a slot.

:class:`SlotKeeper` is mixed into :class:`~graspaff.runtime.transport.server.SocketServer`
(which owns ``config``, ``stats``, ``loop``, ``client_log`` and the connection sets); the why
of each rule — the drained accept queue, the connect rate under pressure, eviction of the
least useful connection — is in ``server.py``'s docstring.
"""

from __future__ import annotations

import random
import socket
import struct
import time

from graspaff.runtime.transport.connection import TcpConnection

__all__ = ["SlotKeeper", "listen_socket"]


def listen_socket(host: str, port: int, *, backlog: int = 4096, recv_buffer: int | None = None,
                  reuse_port: bool = False) -> socket.socket:
    """A non-blocking TCP socket listening on ``host:port``. ``reuse_port`` (SO_REUSEPORT,
    where the OS has it): another socket of this user may listen on the same port while this
    one is open — how ``serve --follow`` restarted after a crash binds its port while the old
    server's follower still answers on the old socket (cmd_follow: the answers never stop)."""
    family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                      flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if reuse_port and hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        if recv_buffer:
            # inherited by every accepted socket: what the kernel may hold for one
            # connection whose reading is paused (otherwise autotuned up to MiBs each)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer)
        sock.bind(addr)
        sock.listen(backlog)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


def _reset(sock: socket.socket) -> None:
    """Close with an RST (SO_LINGER 0): a refused client learns at once, and no TIME_WAIT."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    except OSError:
        pass
    sock.close()


class SlotKeeper:
    """Accepting and slots for the socket server (a mixin; see the module docstring).
    ``connection_class`` is what an accepted socket becomes (the YARP ports use their own,
    with the same budgets)."""

    connection_class = TcpConnection

    # --- accepting ----------------------------------------------------------------------------
    # The server accepts by itself rather than through loop.create_server, which builds a
    # transport before the protocol may refuse it: under a connection flood that is
    # hundreds of transports in one loop iteration. Here a refused connection (over its
    # address's rate under pressure, or past a limit with nobody to evict) is reset on the
    # bare socket, before any transport exists.
    def _listen(self, host: str, port: int) -> socket.socket:
        cfg = self.config
        return listen_socket(host, port, backlog=cfg.listen_backlog,
                             recv_buffer=cfg.kernel_recv_buffer)

    def _accept_ready(self) -> None:
        # Drain the accept queue (up to accept_budget, for at most accept_time): a queue
        # left full makes the kernel drop the next SYN, and that client waits a whole
        # SYN retransmission (1 s). Refusals are cheap (an RST on the bare socket), so a
        # flood is taken off the queue faster than one process can connect.
        cfg = self.config
        until = time.perf_counter() + cfg.accept_time
        accept = self._listener.accept
        over_rate = f"connections refused (over {cfg.connect_rate or 0:g}/s)"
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
            peer = addr[0]
            pressure = self._under_pressure()       # counts every connection
            if not self._may_connect(peer) and pressure:
                self.stats.rejected += 1
                self.client_log.note(peer, over_rate)
                _reset(sock)
                continue
            conn = self.connection_class(self, peer)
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

