"""The receiving side of a YARP connection: the tcp and text carriers as a state machine.

Pure (after h11): bytes are appended to a buffer, :meth:`Receiver.next_event` takes one
complete event off it (or ``None`` until more bytes arrive), and the ``*_reply`` functions
give the bytes to send back. As YARP 3.5's ``Protocol``, ``TcpCarrier``, ``TextCarrier`` and
``PortCoreInputUnit`` (doc/yarp_protocol.dox):

* **tcp**: the header ``Y A <int32 7777+spec> R P`` (spec 3 = tcp, +128 with
  acknowledgements), the sender's name (``int32 length``, the name, a NUL); we answer
  ``Y A <int32 port> R P``. Each message: ``Y A <int32 10> R P``, 10 bytes (block count,
  reply blocks, 8 × 0xFF), the block lengths (int32 each), then the payload: an 8-byte port
  command ``<int32 len> ~ <char> 0 1`` (``len`` bytes of command text follow when the char
  is NUL) and, for data (``d`` wants a reply, ``D`` does not) or an administrative
  message (``a``), one bottle. A reply is the bottle's bytes, then the acknowledgement
  ``Y A 0 0 0 0 R P`` when the header asked for acknowledgements.
* **text**: ``CONNECT `` (``CONNACK `` with acknowledgements) and the sender's name on one
  line; we answer ``Welcome NAME``. Then lines: ``d`` (or ``D``) and the bottle as text on
  the next line, answered with one line; ``q`` closes; ``?`` lists the port commands;
  ``CONNACK`` adds ``<ACK>`` after every answer.

Why a buffer and events: the connection (``ports.py``) answers a budget of events per turn
of the event loop, as the socket server's connections do, and a message cut mid-way is
simply an incomplete event whose deadline runs. Anything that is not this protocol — a
wrong header, a sender name past 1 000 bytes, a broken index, a message past the size
limit — is a :class:`Close` event: one line or one error bottle, then the connection ends.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from graspaff.runtime.transport.yarp import bottle as _bottle
from graspaff.runtime.transport.yarp.commands import error_bottle

__all__ = ["Admin", "Close", "Data", "Hello", "PortCommand", "Receiver", "ack_bytes",
           "reply_bytes", "tcp_header", "yarp_number"]

_I32 = struct.Struct("<i")
TCP_SPEC = 3
ACK_FLAG = 128
MAX_SENDER = 1000
MAX_LINE = 64 * 1024
NOT_YARP = (b"* Error. Protocol not found.\r\n* Hello. You appear to be trying to communicate "
            b"with a YARP Port.\r\n* The first 8 bytes sent to a YARP Port are critical for "
            b"identifying the\r\n* protocol you wish to speak.\r\n* If you are a human, try "
            b"typing \"CONNECT foo\" followed by a <RETURN>.\r\n* Goodbye.\r\n")
TEXT_HELP = ("This is a YARP port.  Here are the commands it responds to:\n"
             "*       Gives a description of this port\n"
             "d       Signals the beginning of input for the port's owner\n"
             "D       The same as \"d\" except replies should be suppressed\n"
             "q       Disconnects\n"
             "a       Signals the beginning of an administrative message\n"
             "?       Gives this help\n")


def yarp_number(n: int) -> bytes:
    """``Y A <int32 n> R P``: how YARP frames a number between protocol phases."""
    return b"YA" + _I32.pack(n) + b"RP"


def tcp_header(ack: bool = True) -> bytes:
    """The 8 bytes that open a tcp-carrier connection (with or without acknowledgements)."""
    return yarp_number(7777 + TCP_SPEC + (ACK_FLAG if ack else 0))


@dataclass(frozen=True)
class Hello:
    """The header is complete: ``carrier`` is ``tcp`` or ``text``; ``reply`` goes back now."""

    carrier: str
    sender: str
    ack: bool
    reply: bytes


@dataclass(frozen=True)
class Data:
    """A data message: the bottle's values, or the :class:`BottleError` decoding it raised;
    ``wants_reply`` is False for ``D`` (no reply is read by the sender)."""

    items: list | None
    error: _bottle.BottleError | None
    wants_reply: bool


@dataclass(frozen=True)
class Admin:
    """An administrative message (port command ``a``): a bottle that always gets a reply."""

    items: list | None
    error: _bottle.BottleError | None


@dataclass(frozen=True)
class PortCommand:
    """Another port command (``*``, ``?``, ``/port``, ``!port``, ...); ``reply`` (text
    carrier only) and the acknowledgement go back."""

    key: str
    text: str


@dataclass(frozen=True)
class Close:
    """Not this protocol, or a peer's ``q``: send ``reply`` (may be empty), then close."""

    why: str
    reply: bytes = b""
    clean: bool = False     # the peer's own "q": not a misbehaving client


@dataclass
class Receiver:
    """One connection's incoming side. ``local_port`` goes into the tcp header reply;
    ``limits`` bound each message's bottle (its payload must fit ``limits.max_bytes``)."""

    local_port: int = 0
    limits: _bottle.Limits = field(default_factory=_bottle.Limits)
    carrier: str | None = None
    ack: bool = False
    sender: str = ""
    closed: bool = False

    def next_event(self, buf: bytearray):
        """The next complete event at the start of ``buf`` (its bytes are removed), or
        ``None`` while it is incomplete."""
        if self.closed:
            return None
        if self.carrier is None:
            return self._header(buf)
        event = self._tcp(buf) if self.carrier == "tcp" else self._text(buf)
        if isinstance(event, Close):
            self.closed = True
        return event

    # --- header ----------------------------------------------------------------------
    def _header(self, buf: bytearray):
        if len(buf) < 8:
            if not (b"YA".startswith(bytes(buf[:2])) or b"CONNECT ".startswith(bytes(buf[:8]))
                    or b"CONNACK ".startswith(bytes(buf[:8]))):
                return self._refuse("not a YARP connection header", NOT_YARP)
            return None
        head = bytes(buf[:8])
        if head in (b"CONNECT ", b"CONNACK "):
            nl = buf.find(b"\n", 8)
            if nl < 0:
                return self._refuse("sender name line too long") if len(buf) > 8 + MAX_SENDER else None
            sender = buf[8:nl].decode("utf-8", "replace").strip()
            del buf[:nl + 1]
            self.carrier, self.ack, self.sender = "text", head == b"CONNACK ", sender
            return Hello("text", sender, self.ack, f"Welcome {sender}\r\n".encode())
        if head[:2] == b"YA" and head[6:] == b"RP":
            spec = _I32.unpack(head[2:6])[0] - 7777
            if spec % 16 != TCP_SPEC or spec & ~(ACK_FLAG | 0x7F):
                return self._refuse(f"YARP carrier specifier {spec} is not tcp (only the tcp and "
                                    "text carriers are served)")
            if len(buf) < 12:
                return None
            n = _I32.unpack(buf[8:12])[0]
            if not 0 <= n <= MAX_SENDER:
                return self._refuse(f"sender name of {n} bytes (at most {MAX_SENDER})")
            if len(buf) < 12 + n:
                return None
            sender = bytes(buf[12:12 + n]).split(b"\0", 1)[0].decode("utf-8", "replace")
            del buf[:12 + n]
            self.carrier, self.ack, self.sender = "tcp", bool(spec & ACK_FLAG), sender
            return Hello("tcp", sender, self.ack, yarp_number(self.local_port))
        return self._refuse("not a YARP connection header", NOT_YARP)

    def _refuse(self, why: str, reply: bytes = b"") -> Close:
        self.closed = True
        return Close(why, reply)

    # --- tcp carrier -----------------------------------------------------------------
    def _tcp(self, buf: bytearray):
        if len(buf) < 18:
            if len(buf) >= 8 and not (buf[:2] == b"YA" and buf[6:8] == b"RP"):
                return Close("broken message index")
            return None
        if bytes(buf[:8]) != yarp_number(10):
            return Close("broken message index (expected YA 10 RP)")
        n_in, n_out = buf[8], buf[9]
        head = 18 + 4 * (n_in + n_out)
        if len(buf) < head:
            return None
        lengths = struct.unpack_from(f"<{n_in + n_out}i", buf, 18)
        if any(x < 0 for x in lengths):
            return Close("negative block length in the message index")
        total = sum(lengths)
        limit = self.limits.max_bytes + 8 + MAX_SENDER
        if total > limit:
            return Close(f"message of {total} bytes; at most {limit}",
                         self._error_reply(f"message of {total} bytes; at most {limit}"))
        if len(buf) < head + total:
            return None
        payload = bytes(buf[head:head + total])
        del buf[:head + total]
        if len(payload) < 8 or payload[4:5] != b"~":
            return Close("message without a port command header")
        key = payload[5:6].decode("latin-1")
        body = payload[8:]
        text = ""
        if key == "\0":
            n = _I32.unpack(payload[:4])[0]
            if not 0 <= n <= len(body):
                return Close("port command text longer than the message")
            text = body[:n].split(b"\0", 1)[0].decode("utf-8", "replace")
            body = body[n:]
            key = text[:1]
        if key in ("d", "D"):
            items, error = self._decode(body)
            return Data(items, error, wants_reply=key == "d")
        if key == "a":
            items, error = self._decode(body)
            return Admin(items, error)
        if key == "q":
            return Close("the peer disconnected (q)", clean=True)
        return PortCommand(key, text)

    def _decode(self, body: bytes):
        try:
            return _bottle.decode(body, self.limits), None
        except _bottle.BottleError as exc:
            return None, exc

    def _error_reply(self, message: str) -> bytes:
        return reply_bytes(error_bottle("bad_bottle", message), self.carrier or "tcp", self.ack)

    # --- text carrier ----------------------------------------------------------------
    def _line(self, buf: bytearray, start: int = 0):
        nl = buf.find(b"\n", start)
        if nl < 0:
            return None, -1
        return bytes(buf[start:nl]).rstrip(b"\r").decode("utf-8", "replace"), nl + 1

    def _text(self, buf: bytearray):
        line, end = self._line(buf)
        if line is None:
            if len(buf) > MAX_LINE:
                return Close(f"line longer than {MAX_LINE} bytes",
                             self._error_reply(f"line longer than {MAX_LINE} bytes"))
            return None
        key = line[:1]
        if key in ("d", "D", "a"):
            body, end2 = self._line(buf, end)
            if body is None:
                if len(buf) - end > MAX_LINE:
                    return Close(f"line longer than {MAX_LINE} bytes",
                                 self._error_reply(f"line longer than {MAX_LINE} bytes"))
                return None
            del buf[:end2]
            try:
                items, error = _bottle.parse_text(body, self.limits), None
            except _bottle.BottleError as exc:
                items, error = None, exc
            if key == "a":
                return Admin(items, error)
            return Data(items, error, wants_reply=key == "d")
        del buf[:end]
        if key == "q":
            return Close("the peer disconnected (q)", clean=True)
        return PortCommand(key, line)


def reply_bytes(items, carrier: str, ack: bool) -> bytes:
    """A reply bottle as the carrier sends it, acknowledgement included."""
    if carrier == "text":
        return (_bottle.to_text(items) + "\n").encode("utf-8", "surrogateescape") + (
            b"<ACK>\r\n" if ack else b"")
    return _bottle.encode(items) + (yarp_number(0) if ack else b"")


def ack_bytes(carrier: str, ack: bool) -> bytes:
    """What ends a message that gets no reply bottle (nothing without acknowledgements)."""
    if not ack:
        return b""
    return b"<ACK>\r\n" if carrier == "text" else yarp_number(0)
