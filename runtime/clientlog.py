"""Rate-limited logging of what clients do wrong, so that an attacker cannot flood the log.

A hostile client can cause an error per byte it sends (a refused frame, a dropped
connection, a refused connection); logging each one lets a few MiB of garbage write
thousands of lines and hide everything else. :class:`ClientLog` keeps, per peer (an IP
address), a count per kind of event: the first event of a quiet peer is logged at once (an
operator sees trouble start), every later one is only counted, and :meth:`flush` — called by
the server's housekeeping timer — writes one line per peer per ``interval`` with the counts
("client 10.0.0.7: in the last 10 s: 3 814 refused frames, 20 connections refused (per-peer
limit)"). At most ``max_peers`` peers are tracked; the rest share one entry ("other peers"),
so spoofed UDP source addresses cannot grow memory either. No I/O besides the logger; the
clock is injectable for tests.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from typing import Callable

__all__ = ["ClientLog"]

_OTHERS = "other peers"


class ClientLog:
    """Counts client errors per peer and logs them at most once per peer per ``interval``.

    Args:
        logger: where the lines go (INFO level).
        interval: seconds a peer's counts are gathered before they are written.
        max_peers: peers tracked individually; further ones are counted under "other peers".
        clock: monotonic seconds (``time.monotonic`` unless a test needs another).
    """

    def __init__(self, logger: logging.Logger, *, interval: float = 10.0, max_peers: int = 256,
                 clock: Callable[[], float] = time.monotonic):
        self.log, self.interval, self.max_peers, self.clock = logger, interval, max_peers, clock
        # peer -> (start of its current interval, counts by event kind)
        self._peers: dict[str, tuple[float, Counter]] = {}
        self.lines = 0   # lines written so far (the load test reports lines per MiB)

    def note(self, peer: str, what: str, n: int = 1) -> None:
        """Record ``n`` events of kind ``what`` (a plural noun phrase) from ``peer``."""
        entry = self._peers.get(peer)
        if entry is None:
            if len(self._peers) >= self.max_peers:
                peer = _OTHERS
                entry = self._peers.get(peer)
            if entry is None:
                # a quiet peer's first trouble is shown at once; the rest waits for flush()
                self._peers[peer] = (self.clock(), Counter())
                self._write(peer, f"{n} {what}")
                return
        entry[1][what] += n

    def flush(self, *, force: bool = False) -> None:
        """Write one line for every peer whose interval is over (all of them if ``force``);
        forget peers that stayed quiet for a whole interval."""
        now = self.clock()
        for peer, (start, counts) in list(self._peers.items()):
            if not force and now - start < self.interval:
                continue
            if counts:
                parts = ", ".join(f"{n} {what}" for what, n in counts.most_common())
                self._write(peer, f"in the last {now - start:.0f} s: {parts}")
                self._peers[peer] = (now, Counter())
            else:
                del self._peers[peer]

    def _write(self, peer: str, text: str) -> None:
        self.lines += 1
        self.log.info("client %s: %s", peer, text)
