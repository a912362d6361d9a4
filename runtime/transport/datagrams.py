"""The socket server's UDP side: one frame per datagram, read with a budget, floods muted.

``[u8 id offset][payload]`` per datagram (no length byte); a PDA answer is several
datagrams, and a datagram starting with ``{`` is one JSON request.

Why not asyncio's datagram transport: it reads one datagram per loop iteration, so next
to busy TCP connections a UDP client's question waits behind thousands of queued
datagrams, and the kernel drops it when the queue is full. Here the socket is read directly
(``loop.add_reader``), up to ``udp_budget`` datagrams per iteration, and a peer whose
datagrams are refused more than ``udp_refusals_per_second`` times in a second is ignored for
the rest of that second — an ignored datagram costs one ``recvfrom`` and a dict lookup, so
a garbage flood is drained faster than it arrives and a well-behaved client's datagram is
found. Answers are sent with a non-blocking ``sendto``; when the kernel will not take one,
it is dropped (counted), never queued.
"""

from __future__ import annotations

import socket
import time

from graspaff.runtime.protocol.jsonlines import MAX_LINE, handle_json_line
from graspaff.runtime.protocol.codec import ERROR

__all__ = ["UdpEndpoint"]

_JSON_REFUSED = b'"ok":false'
_RECV_BUFFER = 1 << 20   # absorb short bursts instead of dropping the next client's datagram


class UdpEndpoint:
    """Serve ``server.responder`` on a bound UDP socket through ``server.loop``."""

    def __init__(self, server, host: str, port: int):
        self.server = server
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM,
                                                          flags=socket.AI_PASSIVE)[0]
        self.sock = socket.socket(family, kind, proto)
        try:
            self.sock.bind(addr)
            self.sock.setblocking(False)
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RECV_BUFFER)
            except OSError:
                pass
        except OSError:
            self.sock.close()
            raise
        self.address = self.sock.getsockname()[:2]
        self._window = 0.0                       # start of the current one-second window
        self._refused: dict[str, int] = {}       # peer -> refusals in this window
        self._muted: set[str] = set()            # peers ignored until the window ends
        server.loop.add_reader(self.sock, self._ready)

    def close(self) -> None:
        self.server.loop.remove_reader(self.sock)
        self.sock.close()

    def _ready(self) -> None:
        cfg, st = self.server.config, self.server.stats
        now = time.monotonic()
        if now - self._window >= 1.0:
            self._window = now
            self._refused.clear()
            self._muted.clear()
        for _ in range(cfg.udp_budget):
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:   # an ICMP error for an earlier answer: nothing to do
                continue
            st.datagrams += 1
            peer = str(addr[0])
            if peer in self._muted:
                st.udp_dropped += 1
                continue
            if self._answer(data, addr):
                n = self._refused[peer] = self._refused.get(peer, 0) + 1
                if n >= cfg.udp_refusals_per_second:
                    self._muted.add(peer)
                    self.server.client_log.note(
                        peer, f"seconds muted (over {cfg.udp_refusals_per_second} refused datagrams/s)")
                elif len(self._refused) > 4096:  # spoofed sources: bound the bookkeeping
                    self._refused.clear()

    def _answer(self, data: bytes, addr) -> bool:
        """Answer one datagram; whether it was refused."""
        srv = self.server
        if data[:1] == b"{" and srv.config.json_lines and len(data) <= MAX_LINE:
            answer = handle_json_line(data, srv.responder)
            self._send(answer, addr)
            refused = _JSON_REFUSED in answer
            if refused:
                srv.client_log.note(str(addr[0]), "refused JSON datagrams")
            return refused
        offset = data[0] if data else None
        answers = srv.responder.handle(offset, data[1:])
        for off, payload in answers:
            self._send(bytes((off,)) + payload, addr)
        refused = answers[0][0] == ERROR
        if refused:
            srv.client_log.note(str(addr[0]), "refused datagrams")
        return refused

    def _send(self, payload: bytes, addr) -> None:
        try:
            self.sock.sendto(payload, addr)
        except (BlockingIOError, InterruptedError):
            self.server.stats.udp_dropped += 1   # the kernel is not taking answers: shed load
        except OSError:
            pass
