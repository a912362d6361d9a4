"""Rate-limited logging of what clients do wrong, so that an attacker cannot flood the log.

A hostile client can cause an error per byte it sends (a refused frame, a dropped
connection, a refused connection); logging each one lets a few MiB of garbage write
thousands of lines and hide everything else. :class:`ClientLog` keeps, per peer (an IP
address), a count per kind of event: the first event of a quiet peer is logged at once (an
operator sees trouble start), every later one is only counted, and :meth:`flush` — called by
the server's housekeeping timer — writes one line per peer per ``interval`` with the counts
("client 10.0.0.7: in the last 10 s: 3814 refused frames, 20 connections refused (per-peer
limit)"). Many peers at once (a distributed attack) cannot multiply the lines either: the
busiest few get a line each and the rest share one. The cap is on *any* ``interval`` of
time, not on each interval between flushes: at most ``max_lines`` lines in any window of
``interval`` seconds, first-event lines and flushed lines together (a flush right after
first-event lines, or first-event lines right after a flush, share the one budget). Counts
that do not fit are kept for the next flush, never dropped. At most ``max_peers`` peers are tracked; the rest share one entry
("other peers"), so spoofed UDP source addresses cannot grow memory. No I/O besides the logger; the
clock is injectable for tests.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from typing import Callable

__all__ = ["ClientLog"]

_OTHERS = "other peers"


class ClientLog:
    """Counts client errors per peer; writes at most ``max_lines`` lines per ``interval``.

    Args:
        logger: where the lines go (INFO level).
        interval: seconds over which counts are gathered before they are written.
        max_peers: peers tracked individually; further ones are counted under "other peers".
        max_lines: lines in any ``interval`` seconds at most: the first events of quiet
            peers at once while fewer than ``max_lines // 2`` lines are in the window, then
            at the interval's end, in what the window has left, one line per peer for the
            busiest peers and one line for all the others together.
        clock: monotonic seconds (``time.monotonic`` unless a test needs another).
    """

    def __init__(self, logger: logging.Logger, *, interval: float = 10.0, max_peers: int = 256,
                 max_lines: int = 8, clock: Callable[[], float] = time.monotonic):
        self.log, self.interval, self.max_peers, self.clock = logger, interval, max_peers, clock
        self.max_lines = max(2, max_lines)
        self._counts: dict[str, Counter] = {}   # peer -> counts by event kind, this interval
        self._start = clock()
        self._stamps: deque[float] = deque()     # when the lines of the last interval were written
        self.lines = 0   # lines written so far (the load test reports lines per MiB)

    def _room(self, now: float) -> int:
        """Lines that may still be written now without passing ``max_lines`` in the window."""
        while self._stamps and self._stamps[0] <= now - self.interval:
            self._stamps.popleft()
        return self.max_lines - len(self._stamps)

    def note(self, peer: str, what: str, n: int = 1) -> None:
        """Record ``n`` events of kind ``what`` (a plural noun phrase) from ``peer``."""
        counts = self._counts.get(peer)
        if counts is None:
            if len(self._counts) >= self.max_peers:
                peer = _OTHERS
                counts = self._counts.get(peer)
            if counts is None:
                counts = self._counts[peer] = Counter()
                # a quiet peer's first trouble is shown at once while the window is not half
                # full (the other half stays for the flush); the rest waits for flush()
                if self._room(self.clock()) > self.max_lines - self.max_lines // 2:
                    self._write(peer, f"{n} {what}")
                    return
        counts[what] += n

    def flush(self, *, force: bool = False) -> None:
        """At the end of an interval (or now, if ``force``): one line per peer with counts for
        the busiest peers, one line for the rest, as many as the window has room for; then
        start afresh. With no room at all (``force`` right after a busy flush) the counts
        wait for the next flush."""
        now = self.clock()
        if not force and now - self._start < self.interval:
            return
        busy = sorted(((sum(c.values()), p, c) for p, c in self._counts.items() if c),
                      key=lambda x: (-x[0], x[1]))
        if not busy:
            self._counts.clear()
            self._start = now
            return
        room = self._room(now)
        if room <= 0:
            return
        span = f"in the last {now - self._start:.0f} s"
        alone = busy if len(busy) <= room else busy[:room - 1]
        for _, peer, counts in alone:
            self._write(peer, f"{span}: {_parts(counts)}")
        rest = busy[len(alone):]
        if rest:
            total: Counter = Counter()
            for _, _, counts in rest:
                total.update(counts)
            self._stamp()
            self.log.info("%d more clients %s: %s", len(rest), span, _parts(total))
        self._counts.clear()
        self._start = now

    def _stamp(self) -> None:
        self.lines += 1
        self._stamps.append(self.clock())

    def _write(self, peer: str, text: str) -> None:
        self._stamp()
        self.log.info("client %s: %s", peer, text)


def _parts(counts: Counter) -> str:
    return ", ".join(f"{n} {what}" for what, n in counts.most_common())
