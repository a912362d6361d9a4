"""The socket server's UDP side: one frame per datagram, read with a budget, every source
held to a fair share by a token bucket.

``[u8 id offset][payload]`` per datagram (no length byte); a PDA answer is several
datagrams, and a datagram starting with ``{`` (or a UTF-8 byte order mark, refused as
``bad_encoding``) is one JSON request.

Why not asyncio's datagram transport: it reads one datagram per loop iteration, so next
to busy TCP connections a UDP client's question waits behind thousands of queued
datagrams, and the kernel drops it when the queue is full. Here the socket is read directly
(``loop.add_reader``), up to ``udp_budget`` datagrams or ``udp_turn_time`` seconds per
iteration, into one reused buffer.

**Fair share.** Every datagram, valid or not, is paid for from its source's token bucket;
a source is an (address, port) pair, not an address, so a forged datagram can only spend
the bucket of the exact pair it forges. A bucket holds ``udp_burst`` tokens and refills at
``udp_rate`` per second; a question answered costs 1 (a JSON one ``_JSON_COST``), a refusal
``_REFUSED_COST`` times that. A datagram its source cannot pay for is dropped unread — one
``recvfrom_into`` and a dict lookup, so a flood is drained faster than one process can send
it and the kernel's queue never fills up with it. Nothing is ever muted by address: there
is no state a datagram from one source can put another source into.

**Good standing.** A source in good standing (it asked a valid question and has not
overdrawn its bucket) pays only its own bucket. Any other source of the same address — new
ports, sources that were refused — also pays from one bucket per address (``udp_ip_rate``),
so an attacker who forges the victim's address on many ports shares one budget instead of
multiplying it. At most ``udp_good_per_ip`` sources of one address are in good standing at
once, first come first served, and standing is lost only by the source's own doing (its
bucket in debt) or by ``udp_forget`` seconds of silence: a victim that was asking before
the attack keeps its share whatever arrives from its address's other ports. State is kept
for at most ``udp_sources`` sources; beyond that new sources share one bucket. While the
address's shared bucket is empty, a new source still has ``udp_trial`` datagrams that are
answered if they are valid questions (refusals are not sent): a client that starts during a
spoofing attack on its address asks its first question and is in good standing.

Answers are sent with a non-blocking ``sendto``; when the kernel will not take one, it is
dropped (counted), never queued.
"""

from __future__ import annotations

import socket
import time

from graspaff.runtime.protocol.jsonlines import MAX_LINE, handle_json_line
from graspaff.runtime.protocol.codec import ERROR

__all__ = ["UdpEndpoint"]

_JSON_REFUSED = b'"ok":false'
_RECV_BUFFER = 1 << 20   # absorb short bursts instead of dropping the next client's datagram
_JSON_COST = 4           # a JSON request costs the server several binary ones (parse + dump)
_REFUSED_COST = 4        # refusals cost more: a client that is refused should slow down
_BOM = b"\xef\xbb\xbf"
_OVERFLOW = ("", -1)     # the shared source of everyone past udp_sources


class _Bucket:
    """Tokens, refilled at ``rate``/s up to ``burst``; may go into debt (a cost is paid in
    full once the datagram was afforded)."""

    __slots__ = ("tokens", "at", "good", "trials")

    def __init__(self, burst: float, now: float):
        self.tokens, self.at, self.good, self.trials = burst, now, False, 0

    def refill(self, now: float, rate: float, burst: float) -> float:
        t = self.tokens + (now - self.at) * rate
        self.tokens = t if t < burst else burst
        self.at = now
        return self.tokens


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
        self._buf = bytearray(2048)
        self._view = memoryview(self._buf)
        self._sources: dict[tuple, _Bucket] = {}   # (address, port) -> its bucket
        self._ips: dict[str, _Bucket] = {}          # address -> the bucket of its other sources
        self._good: dict[str, int] = {}             # address -> sources in good standing
        self._pruned = time.monotonic()
        server.loop.add_reader(self.sock, self._ready)

    def close(self) -> None:
        self.server.loop.remove_reader(self.sock)
        self.sock.close()

    # --- the buckets ------------------------------------------------------------------------
    def _source(self, addr, now: float) -> _Bucket:
        b = self._sources.get(addr)
        if b is None:
            cfg = self.server.config
            if len(self._sources) >= cfg.udp_sources:
                self._prune(now)
                if len(self._sources) >= cfg.udp_sources:
                    addr = _OVERFLOW
                    b = self._sources.get(addr)
            if b is None:
                b = self._sources[addr] = _Bucket(cfg.udp_burst, now)
        return b

    def _prune(self, now: float) -> None:
        """Forget sources silent for ``udp_forget`` seconds (their bucket is full again by
        then, so forgetting them changes nothing but memory)."""
        cfg = self.server.config
        self._pruned = now
        old = now - cfg.udp_forget
        for addr in [a for a, b in self._sources.items() if b.at < old]:
            self._drop_standing(addr, self._sources.pop(addr))
        for ip in [i for i, b in self._ips.items() if b.at < old and not self._good.get(i)]:
            del self._ips[ip]

    def _drop_standing(self, addr, b: _Bucket) -> None:
        if b.good:
            b.good = False
            n = self._good.get(addr[0], 1) - 1
            if n > 0:
                self._good[addr[0]] = n
            else:
                self._good.pop(addr[0], None)

    # --- reading ----------------------------------------------------------------------------
    def _ready(self) -> None:
        cfg, st = self.server.config, self.server.stats
        now = time.monotonic()
        if now - self._pruned >= cfg.udp_forget:
            self._prune(now)
        rate, burst = cfg.udp_rate, cfg.udp_burst
        ip_rate, ip_burst = cfg.udp_ip_rate, cfg.udp_ip_burst
        until = time.perf_counter() + cfg.udp_turn_time
        recv, view = self.sock.recvfrom_into, self._view
        dropped: dict[str, int] = {}
        for k in range(cfg.udp_budget):
            if k & 15 == 15 and time.perf_counter() >= until:
                break
            try:
                n, addr = recv(self._buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:   # an ICMP error for an earlier answer: nothing to do
                continue
            st.datagrams += 1
            if rate is None:   # no limits (tests that count every answer)
                self._answer(bytes(view[:n]), addr)
                continue
            src = self._source(addr, now)
            if src.refill(now, rate, burst) < 1.0:
                st.udp_dropped += 1
                dropped[addr[0]] = dropped.get(addr[0], 0) + 1
                continue
            ipb = None
            trial = False
            if not src.good:
                ipb = self._ips.get(addr[0])
                if ipb is None:
                    ipb = self._ips[addr[0]] = _Bucket(ip_burst, now)
                if ipb.refill(now, ip_rate, ip_burst) < 1.0:
                    # The address's shared bucket is empty (a spoofer on its other ports?):
                    # a new source still gets udp_trial datagrams, answered only if they
                    # are valid questions, so a client that starts during the attack gets
                    # into good standing; refusals are not sent.
                    if src.trials >= cfg.udp_trial:
                        st.udp_dropped += 1
                        dropped[addr[0]] = dropped.get(addr[0], 0) + 1
                        continue
                    src.trials += 1
                    trial = True
            data = bytes(view[:n])
            refused, is_json = self._answer(data, addr, quiet=trial)
            cost = (_JSON_COST if is_json else 1) * (_REFUSED_COST if refused else 1)
            src.tokens -= cost
            if ipb is not None:
                ipb.tokens -= cost
                if not refused and addr is not _OVERFLOW and self._sources.get(addr) is src:
                    good = self._good.get(addr[0], 0)
                    if good < cfg.udp_good_per_ip:
                        src.good = True
                        self._good[addr[0]] = good + 1
            elif src.tokens < 0:   # in debt: back to paying the address's bucket too
                self._drop_standing(addr, src)
        for ip, k in dropped.items():
            self.server.client_log.note(ip, "datagrams dropped (over the per-source rate)", k)

    def _answer(self, data: bytes, addr, quiet: bool = False) -> tuple[bool, bool]:
        """Answer one datagram (unless ``quiet`` and it is refused); whether it was refused,
        and whether it was JSON."""
        srv = self.server
        if (data[:1] == b"{" or data[:3] == _BOM) and srv.config.json_lines and len(data) <= MAX_LINE:
            answer = handle_json_line(data, srv.responder)
            refused = _JSON_REFUSED in answer
            if not (quiet and refused):
                self._send(answer, addr)
            if refused:
                srv.client_log.note(str(addr[0]), "refused JSON datagrams")
            return refused, True
        offset = data[0] if data else None
        answers = srv.responder.handle(offset, data[1:])
        refused = answers[0][0] == ERROR
        if not (quiet and refused):
            for off, payload in answers:
                self._send(bytes((off,)) + payload, addr)
        if refused:
            srv.client_log.note(str(addr[0]), "refused datagrams")
        return refused, False

    def _send(self, payload: bytes, addr) -> None:
        try:
            self.sock.sendto(payload, addr)
        except (BlockingIOError, InterruptedError):
            self.server.stats.udp_dropped += 1   # the kernel is not taking answers: shed load
        except OSError:
            pass
