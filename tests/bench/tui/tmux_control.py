"""A tmux control-mode client for benchmarks: keys in, the pane's output back, time-stamped.

``tmux -C attach`` reads commands on its stdin, one a line, and writes to its stdout the
blocks ``%begin … %end`` (or ``%error``) that answer them and asynchronous notifications;
what a pane writes arrives as ``%output %<pane-id> <data>``, where every byte below 0x20 and
the backslash are escaped as ``\\ooo`` (three octal digits) and every other byte — UTF-8
included — is sent as itself, so a line ends at the first real 0x0a (tmux(1), CONTROL MODE;
github.com/tmux/tmux/wiki/Control-Mode). An empty command line detaches the client: never
send one. Every command this client sends is answered by one block whose ``%begin``, ``%end``
and ``%error`` lines carry flags ``1`` (the attach itself answers with flags ``0``), in the
order sent; the client counts them, so :meth:`Control.command` knows which answer is its own.

The client is attached only once ``%session-changed`` has arrived: output a pane writes
before that never reaches it (a word echoed too early is lost — the cause of the old
harness's "not in the output" under load), and a command sent before it may be refused with
"no current client". :class:`Control` waits for it before anything else.

The output is read in large chunks (``os.read``, not a line at a time: a Textual frame is
kilobytes, and a reader that fetches one byte per system call falls behind under load and
delays its own time stamps), decoded, and appended to one byte stream per client, so a word
that tmux delivered in several ``%output`` lines is still found whole. Each chunk is stamped
(``perf_counter``) when it was read.
"""

from __future__ import annotations

import os
import re
import subprocess
import threading
import time

__all__ = ["Control", "decode"]

_ESCAPE = re.compile(rb"\\([0-7]{3})")


def decode(data: bytes) -> bytes:
    """An ``%output`` payload back to the bytes the pane wrote."""
    return _ESCAPE.sub(lambda m: bytes((int(m.group(1), 8),)), data)


class Control:
    """One control-mode client attached to session ``session`` of the server at ``sock``."""

    def __init__(self, sock: str, session: str = "b", size: str = "80x24"):
        self.proc = subprocess.Popen(["tmux", "-S", sock, "-C", "attach", "-t", session],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=0)
        self.stream = bytearray()       # everything the panes wrote, decoded
        self.stamps: list[tuple[float, int]] = []  # (when read, stream length after it)
        self.notes: list[bytes] = []    # every line that was not %output
        self.answers: list[tuple[bool, bytes]] = []  # (ok, text) per command of this client
        self.sent = 0                   # commands written so far
        self.closed = False
        self.cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._wait_note(b"%session-changed", 0, 120.0, "attach")
        self.command(f"refresh-client -C {size}")

    def _read(self) -> None:
        fd = self.proc.stdout.fileno()
        rest = b""
        block: list[bytes] = []
        while True:
            chunk = os.read(fd, 1 << 16)
            t = time.perf_counter()
            if not chunk:
                break
            lines = (rest + chunk).split(b"\n")
            rest = lines.pop()
            out, notes, answers = bytearray(), [], []
            for line in lines:
                if line.startswith(b"%output "):
                    parts = line.split(b" ", 2)
                    out += decode(parts[2]) if len(parts) == 3 else b""
                    continue
                notes.append(line)
                word = line.split(b" ")
                if word[0] == b"%begin":
                    block = []
                elif word[0] in (b"%end", b"%error"):
                    if word[-1:] == [b"1"]:  # an answer to this client's command
                        answers.append((word[0] == b"%end", b" ".join(block)))
                elif not line.startswith(b"%"):
                    block.append(line)
            with self.cond:
                if out:
                    self.stream += out
                    self.stamps.append((t, len(self.stream)))
                self.notes += notes
                self.answers += answers
                self.cond.notify_all()
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def send(self, command: str) -> float:
        """Write one command line; the time just before it was written."""
        assert command.strip() and "\n" not in command
        t = time.perf_counter()
        self.proc.stdin.write(command.encode() + b"\n")
        self.sent += 1
        return t

    def command(self, command: str, timeout: float = 60.0) -> bytes:
        """Run ``command`` and wait for its answer (its output; ``%error`` raises)."""
        self.send(command)
        mine = self.sent - 1
        end = time.perf_counter() + timeout
        with self.cond:
            while len(self.answers) <= mine:
                if self.closed or not self.cond.wait(max(0.0, end - time.perf_counter())):
                    raise SystemExit(f"tmux did not answer {command!r}: {self._why()}")
            ok, text = self.answers[mine]
        if not ok:
            raise SystemExit(f"tmux refused {command!r}: {text.decode(errors='replace')}")
        return text

    def _wait_note(self, prefix: bytes, since: int, timeout: float, what: str) -> None:
        end = time.perf_counter() + timeout
        with self.cond:
            while not any(n.startswith(prefix) for n in self.notes[since:]):
                if self.closed or not self.cond.wait(max(0.0, end - time.perf_counter())):
                    raise SystemExit(f"tmux control client: no {prefix!r} ({what}) after "
                                     f"{timeout:g} s: {self._why()}")

    def refused(self) -> list[bytes]:
        """What tmux answered with ``%error`` so far (a send-keys it could not run)."""
        with self.cond:
            return [text for ok, text in self.answers if not ok]

    @property
    def offset(self) -> int:
        with self.cond:
            return len(self.stream)

    def wait(self, needles: tuple[bytes, ...], since: int,
             timeout: float = 60.0) -> tuple[float, int, bytes]:
        """The first of ``needles`` to appear whole after offset ``since``: (when it had,
        offset after it, which one)."""
        end = time.perf_counter() + timeout
        with self.cond:
            while True:
                hits = [(p, n) for n in needles if (p := self.stream.find(n, since)) >= 0]
                if hits:
                    p, n = min(hits)
                    stop = p + len(n)
                    t = next(t for t, upto in self.stamps if upto >= stop)
                    return t, stop, n
                bad = [text for ok, text in self.answers if not ok]
                if bad:
                    raise SystemExit(f"tmux refused a command: {bad[-1].decode(errors='replace')}")
                if self.closed or not self.cond.wait(max(0.0, end - time.perf_counter())):
                    raise SystemExit(f"none of {needles!r} in the output after "
                                     f"{timeout:g} s: {self._why(since)}")

    def _why(self, since: int | None = None) -> str:
        tail = bytes(self.stream[since if since is not None else -400:][-400:])
        err = self.proc.stderr.read(4000) if self.proc.poll() is not None else b""
        return (f"client {'exited ' + str(self.proc.returncode) if self.proc.poll() is not None else 'running'}"
                f"; last notices {[n.decode(errors='replace') for n in self.notes[-4:]]}; "
                f"output tail {tail!r}; stderr {err!r}")

    def close(self) -> None:
        """Detach (closing stdin ends the client) and reap it."""
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._reader.join(timeout=10)
