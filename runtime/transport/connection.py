"""One TCP connection of the socket server: a small state machine driven by the event loop.

A connection whose first byte is ``{`` speaks JSON lines (``jsonlines.py``), any other
binary frames ``[u8 n][u8 id offset][n - 1 payload bytes]`` (a well-formed request has
``n`` <= 9, so it never starts with 0x7B). Why it is built this way — the budgets, the back
pressure, the deadlines' clocks — is in ``server.py``'s docstring; this module keeps, per
connection, what those need: the unanswered input, whether reading and writing are paused,
when the current partial frame started, when the last complete frame was answered. It never
writes into a closing transport. The server owns the slots (``_admit``, ``_release``) and
the clocks' sweep.
"""

from __future__ import annotations

import asyncio
import math
import time

from graspaff.runtime.protocol.jsonlines import MAX_LINE, handle_json_line
from graspaff.runtime.protocol.codec import ERROR, StreamDecoder

__all__ = ["TcpConnection"]

_BRACE = 0x7B
_BOM0 = 0xEF   # a UTF-8 byte order mark's first byte: JSON text, refused as bad_encoding
_JSON_REFUSED = b'"ok":false'
_BLANK = (b"\n", b" ", b"\t", b"\r")


class TcpConnection(asyncio.Protocol):
    """One TCP connection of a :class:`~graspaff.runtime.transport.server.SocketServer`: binary frames
    or JSON lines, answered a budget at a time (module docstring)."""

    def __init__(self, server: "SocketServer", peer: str):
        self.server = server
        self.config = server.config
        self.transport: asyncio.Transport | None = None
        self.closed = False                   # its slot is released (or it never got one)
        self.peer = peer
        self.mode: str | None = None          # "binary" | "json"
        self.decoder = StreamDecoder()
        self.lines = bytearray()
        self.skipping = False                 # discarding an over-long JSON line
        self.write_paused = False
        self.read_paused = False
        self.scheduled = False                # a _run() is queued on the loop
        now = time.monotonic()
        self.opened = self.progress = now     # progress: the last complete frame
        self.completed = 0                    # frames (lines) answered
        self.score = 0.0                      # answers, decayed with time constant evict_window
        self.blank_tokens = float(self.config.blank_burst)   # blank lines it may still send
        self.blank_at = now
        self.throttled: asyncio.TimerHandle | None = None  # reading paused: too many blank lines
        self.score_at = now
        self.partial_since: float | None = None
        self.stall_since: float | None = None

    # --- lifecycle ---------------------------------------------------------------------
    def connection_made(self, transport):
        if self.closed:  # evicted between accept() and now
            transport.abort()
            return
        self.transport = transport
        if hasattr(transport, "max_size"):
            # asyncio reads up to 256 KiB per call: a burst would be copied in only to be
            # answered over hundreds of loop iterations. Smaller reads leave the rest in the
            # kernel (dropped there if the peer resets) and bound what a connection holds.
            transport.max_size = self.config.read_size
        transport.set_write_buffer_limits(high=self.config.write_buffer,
                                          low=self.config.write_buffer // 4)

    def connection_lost(self, exc):
        self.transport = None
        if self.throttled is not None:
            self.throttled.cancel()
            self.throttled = None
        if not self.closed:
            self.closed = True
            self.server._release(self)

    def close(self, counter: str | None = None, why: str | None = None) -> None:
        """Abort the connection now (its slot is free at once), counting why."""
        if self.closed:
            return
        self.closed = True
        self.server._release(self)
        if counter:
            setattr(self.server.stats, counter, getattr(self.server.stats, counter) + 1)
        if why:
            self.server.client_log.note(self.peer, why)
        if self.throttled is not None:
            self.throttled.cancel()
            self.throttled = None
        t, self.transport = self.transport, None
        if t is not None:
            t.abort()

    def held(self) -> int:
        """Bytes this connection holds in the server: unanswered input and unsent answers."""
        t = self.transport
        queued = self.decoder.pending() if self.mode != "json" else len(self.lines)
        return queued + (t.get_write_buffer_size() if t is not None else 0)

    def usefulness(self, now: float) -> float:
        """What keeping this connection is worth, for eviction: its answers per second over
        about the last ``evict_window`` seconds (an exponentially decayed count, divided by
        the window it has actually had, so a young connection is not penalised for its
        age), per byte held (a fixed 4 KiB for the socket and its buffers, plus
        :meth:`held`). A connection that asked nothing is worth 0; one not reading its
        answers is worth its rate over a large write buffer."""
        if not self.score:
            return 0.0
        tau = self.config.evict_window
        count = self.score * math.exp((self.score_at - now) / tau)
        window = tau * -math.expm1((self.opened - now) / tau)
        rate = count / max(window, 1e-3)
        return rate / (4096 + self.held())

    # --- flow control -------------------------------------------------------------------
    def pause_writing(self):
        self.write_paused = True
        self.stall_since = time.monotonic()

    def resume_writing(self):
        self.write_paused = False
        self.stall_since = None
        self._schedule()

    def _schedule(self):
        if not self.scheduled and self.transport is not None:
            self.scheduled = True
            self.server.loop.call_soon(self._run)

    def _run(self):
        self.scheduled = False
        self._process()

    # --- input --------------------------------------------------------------------------
    def data_received(self, data: bytes):
        if self.transport is None:
            return
        if self.mode is None:
            # neither byte starts a well-formed binary frame (n <= 9): JSON lines
            self.mode = "json" if data[0] in (_BRACE, _BOM0) and self.config.json_lines else "binary"
        if self.mode == "binary":
            self.decoder.push(data)
        else:
            self.lines += data
        if not self.scheduled:  # else its turn is already queued: one turn per iteration
            self._process()

    def _process(self):
        t = self.transport
        if t is None or t.is_closing():
            return  # never write into a dead connection
        if self.write_paused:
            done, more = 0, True
        elif self.mode == "binary":
            done, more = self._answer_frames(t)
        else:
            done, more = self._answer_lines(t)
        now = time.monotonic()
        # an over-long JSON line being skipped is still a partial frame: its deadline runs
        partial = (self.decoder.pending() if self.mode == "binary"
                   else len(self.lines) or self.skipping) > 0
        if done:
            self.completed += done
            self.progress = now
            self.score = self.score * math.exp((self.score_at - now) / self.config.evict_window) + done
            self.score_at = now
        if more or not partial:
            self.partial_since = None  # complete frames wait for us, not for the client
        elif done or self.partial_since is None:
            self.partial_since = now   # a frame started: it must be complete by the deadline
        if self.transport is None or t.is_closing():
            return
        if more and not self.write_paused and self.throttled is None:
            self._schedule()  # yield: the others get their turn before the next budget
        # Back pressure: stop reading while the answers are not draining or more than one
        # read of input waits unanswered (bounded memory, and a burst waits in the kernel,
        # where a reset drops it); below that, keep reading, so that a pipelining client is
        # not paused and resumed — two system calls — every budget.
        backlog = (self.decoder.pending() if self.mode == "binary" else len(self.lines))
        if self.write_paused or self.throttled is not None or (more and backlog > self.config.read_size):
            if not self.read_paused:
                t.pause_reading()
                self.read_paused = True
        elif self.read_paused:
            t.resume_reading()
            self.read_paused = False

    def _answer_frames(self, t) -> tuple[int, bool]:
        # A turn ends after frame_budget frames or turn_time seconds, whichever comes first
        # (the clock is read every 16 frames): cheap frames (cached refusals) get more per
        # turn than expensive ones, and no turn holds the loop for long.
        handle, nxt = self.server.responder.handle, self.decoder.next
        budget, until = self.config.frame_budget, time.perf_counter() + self.config.turn_time
        out: list[bytes] = []
        done = refused = 0
        while done < budget:
            frame = nxt()
            if frame is None:
                break
            answers = handle(*frame)
            if answers[0][0] == ERROR:
                refused += 1
            for off, payload in answers:
                out += (bytes((len(payload) + 1, off)), payload)  # joined below: one write
            done += 1
            if not done & 7 and time.perf_counter() >= until:
                break
        stats = self.server.stats
        stats.frames += done
        if refused:
            stats.refused_frames += refused
            self.server.client_log.note(self.peer, "refused frames", refused)
        if out:
            t.write(b"".join(out))
        return done, self.decoder.ready()

    def _blank_allowance(self) -> float:
        """Blank lines are no work for anyone: beyond ``blank_rate`` a second (``blank_burst``
        at once) a connection's reading is paused until it may send more, so a newline flood
        costs the server almost nothing instead of a busy core."""
        now = time.monotonic()
        cfg = self.config
        self.blank_tokens = min(float(cfg.blank_burst), self.blank_tokens + (now - self.blank_at) * cfg.blank_rate)
        self.blank_at = now
        return self.blank_tokens

    def _throttle(self) -> None:
        if self.throttled is None and self.transport is not None:
            delay = max(0.01, min(1.0, self.config.blank_burst / 4 / self.config.blank_rate))
            self.throttled = self.server.loop.call_later(delay, self._unthrottle)

    def _unthrottle(self) -> None:
        self.throttled = None
        self._process()

    def _skip_blank(self, most: int) -> int:
        """Drop the complete blank lines at the start of the input, at most ``most`` (each is
        at least one byte, so they are all within the first ``most`` bytes); how many. 0 if
        the whitespace is the start of a line that is not blank."""
        head = self.lines[:most]
        ws = len(head) - len(head.lstrip(b" \t\r\n"))
        end = head.rfind(b"\n", 0, ws)       # the last newline in the leading whitespace
        if end < 0:
            return 0
        n = head.count(b"\n", 0, end + 1)
        del self.lines[:end + 1]
        return n

    def _answer_lines(self, t) -> tuple[int, bool]:
        # Every line is a unit of the turn's budget — answered, blank, or the tail of an
        # over-long line — and the clock is read after each one (after each run of blank
        # lines): a stream of newlines costs a turn per blank_budget of them, and ends
        # the turn like any other input, instead of escaping the budget.
        done = units = refused = 0
        responder = self.server.responder
        budget = self.config.line_budget
        until = time.perf_counter() + self.config.turn_time
        blank_left = self.config.blank_budget
        while units < budget and not self.write_paused and not t.is_closing():
            if self.lines[:1] in _BLANK and not self.skipping:
                # A run of blank lines, dropped in one step (at C speed) but each one a unit
                # of input: at most blank_budget of them per turn, the run itself one unit of
                # line_budget (so blank runs between lines still end the turn), and the clock
                # is read after it.
                if self._blank_allowance() < 1:
                    self._throttle()
                    break
                n = self._skip_blank(min(blank_left, int(self.blank_tokens)))
                if n:
                    self.blank_tokens -= n
                    blank_left -= n
                    units += 1
                    if not blank_left or time.perf_counter() >= until:
                        break
                    continue
            nl = self.lines.find(b"\n")
            if nl < 0:
                if len(self.lines) > MAX_LINE:  # refuse the line, skip to its end
                    if not self.skipping:
                        t.write(b'{"ok":false,"error":"bad_length","message":"line longer than '
                                + str(MAX_LINE).encode() + b' bytes"}\n')
                        refused += 1
                    self.skipping = True
                    self.lines.clear()
                break
            line = bytes(self.lines[:nl])
            del self.lines[:nl + 1]
            units += 1
            if self.skipping:
                self.skipping = False
            elif line.strip():
                done += 1
                if len(line) > MAX_LINE:
                    answer = b'{"ok":false,"error":"bad_length","message":"line too long"}\n'
                else:
                    answer = handle_json_line(line, responder)
                if _JSON_REFUSED in answer:
                    refused += 1
                t.write(answer)
            if time.perf_counter() >= until:
                break
        self.server.stats.json_lines += done
        if refused:
            self.server.client_log.note(self.peer, "refused JSON lines", refused)
        return done, b"\n" in self.lines
