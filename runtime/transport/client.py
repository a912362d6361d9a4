"""Client side of the protocol: match answers to questions, and the TCP / UDP clients.

:class:`Correlator` is pure (no I/O, after h11): it hands out sequence numbers, remembers
what is outstanding, and turns response frames into :class:`Answer` objects once complete
(one frame, or every frame of a PDA answer, or an ERROR). :class:`TcpClient` and
:class:`UdpClient` only move bytes between a socket and a correlator; the CAN client lives in
``can_bridge.py`` (python-can is imported there only). Every client checks, before its first
question, that the server's table is for the schema it encodes with (:class:`SchemaCheck`).
"""

from __future__ import annotations

import dataclasses
import json
import socket
import time
from typing import Iterable, Sequence

from graspaff.runtime.protocol.answer import Answer   # re-exported: a client's answers
from graspaff.runtime.protocol.identity import check_schema
from graspaff.runtime.protocol.codec import (
    INFO_FRAMES, ErrorResponse, InfoIdentity, InfoRequest, Layout, PdaRequest, ProtocolError,
    Request, Response, StreamDecoder, decode_response, encode_request, stream_frame)

__all__ = ["Answer", "Correlator", "SchemaCheck", "TcpClient", "UdpClient", "frames_expected",
           "parse_hostport"]


def frames_expected(req: Request, layout: Layout) -> int:
    """How many response frames answer ``req`` when it is not refused."""
    if isinstance(req, PdaRequest):
        return layout.pda_frames
    return INFO_FRAMES if isinstance(req, InfoRequest) else 1


class Correlator:
    """Sequence numbers out, answers in. At most 255 requests may be outstanding (u8 seq)."""

    def __init__(self, layout: Layout, *, first_seq: int = 0):
        self.layout = layout
        self._seq = first_seq % 256
        self._pending: dict[int, tuple[Request, float, list[Response]]] = {}
        self.stray = 0  # frames that matched nothing outstanding

    def outstanding(self) -> int:
        return len(self._pending)

    def prepare(self, req: Request) -> tuple[Request, int, bytes]:
        """Give ``req`` the next free sequence number; ``(request, offset, payload)`` to send."""
        if len(self._pending) >= 255:
            raise RuntimeError("255 requests outstanding: wait for answers first")
        while self._seq in self._pending:
            self._seq = (self._seq + 1) % 256
        req = dataclasses.replace(req, seq=self._seq)
        self._seq = (self._seq + 1) % 256
        offset, payload = encode_request(req, self.layout)
        self._pending[req.seq] = (req, time.perf_counter(), [])
        return req, offset, payload

    def feed(self, offset: int, payload: bytes) -> Answer | None:
        """One response frame; the :class:`Answer` it completes, if any. Malformed frames raise
        :class:`ProtocolError`; frames for nothing outstanding are counted in ``stray``."""
        resp = decode_response(offset, payload, self.layout)
        entry = self._pending.get(resp.seq)
        if entry is None:
            self.stray += 1
            return None
        req, t0, got = entry
        if any(type(g) is type(resp) and getattr(g, "index", 0) == getattr(resp, "index", 0)
               for g in got):
            self.stray += 1  # duplicate frame
            return None
        got.append(resp)
        if isinstance(resp, ErrorResponse) or len(got) >= frames_expected(req, self.layout):
            del self._pending[resp.seq]
            return Answer(req, tuple(got), time.perf_counter() - t0)
        return None

    def forget(self) -> list[Request]:
        """Drop everything outstanding (after a timeout); the requests dropped."""
        out = [e[0] for e in self._pending.values()]
        self._pending.clear()
        return out


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` -> (host, port)."""
    host, _, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"bad address {text!r}; expected HOST:PORT") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port {p} outside 0..65535 (allowed HOST:PORT, PORT 0..65535; 0 picks a free one)")
    return (host.strip("[]") or default_host), p


class SchemaCheck:
    """The schema check every client runs once, before its first question (the TCP, UDP
    and CAN clients mix it in): one INFO, its identity frame compared with ``layout``'s
    schema digest; :class:`~graspaff.runtime.errors.SchemaMismatch` if they differ. A server
    with no table yet cannot be checked and is asked again before the next question.
    ``check_schema=False`` (the CLI's ``--no-check``) skips it."""

    layout: Layout
    check_schema: bool = True
    known_schemas: dict[str, str] | None = None   # hex digest -> name, for the message
    _checked: bool = False

    def verify_schema(self) -> InfoIdentity | None:
        """Ask INFO and check the schema now; the identity frame (None: no table)."""
        a = self._ask_one(InfoRequest(seq=0))
        ident = a.identity
        if ident is not None:
            self._checked = True
            ours, theirs = self.layout.schema_sha256, ident.schema_hex
            name = None
            if ours and theirs != "00000000" and ours[:8] != theirs:   # a mismatch: name it
                name = next((n for d, n in (self.known_schemas or {}).items() if d[:8] == theirs),
                            None) or self._server_schema_name()
            check_schema(ident, self.layout, server_name=name, known=self.known_schemas)
        return ident

    def _server_schema_name(self) -> str | None:
        """The server's schema name, which the binary INFO answer does not carry (only a
        digest prefix): asked once over JSON lines, for the mismatch message only. None if
        the server does not answer JSON (``--no-json``) or the transport has none (CAN)."""
        data = self._json_info_bytes()
        return None if data is None else self._schema_of_json_info(data)

    def server_json_info(self) -> dict | None:
        """The server's JSON-lines INFO answer (schema name, table sha256, the measured
        features' cut points: PROTOCOL.md), asked on a connection of its own; None if the
        server does not answer JSON (``--no-json``) or the transport has none (CAN)."""
        data = self._json_info_bytes()
        try:
            out = json.loads(data.decode("utf-8")) if data is not None else None
        except (ValueError, UnicodeDecodeError):
            return None
        return out if isinstance(out, dict) else None

    def _json_info_bytes(self) -> bytes | None:
        return None

    @staticmethod
    def _schema_of_json_info(data: bytes) -> str | None:
        try:
            name = json.loads(data.decode("utf-8")).get("schema")
        except (ValueError, AttributeError):
            return None
        return name if isinstance(name, str) and name else None

    def _ensure_checked(self) -> None:
        if self.check_schema and not self._checked:
            self.verify_schema()

    def _ask_one(self, req: Request) -> Answer:  # pragma: no cover - each client has its own
        raise NotImplementedError


class _SocketClient(SchemaCheck):
    """What the TCP and UDP clients share: a socket, a :class:`Correlator` for ``layout``,
    the schema check, :meth:`close`, and use as a context manager (closes the socket)."""

    def __init__(self, sock: socket.socket, layout: Layout, check_schema: bool = True):
        self.sock, self.layout = sock, layout
        self.corr = Correlator(layout)
        self.check_schema = check_schema

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class TcpClient(_SocketClient):
    """Blocking TCP client: length-prefixed frames, pipelining with :meth:`ask_many`."""

    def __init__(self, host: str, port: int, layout: Layout, *, timeout: float = 5.0,
                 check_schema: bool = True):
        super().__init__(socket.create_connection((host, port), timeout=timeout), layout,
                         check_schema)
        self.timeout = timeout
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._dec = StreamDecoder()

    def _json_info_bytes(self) -> bytes | None:
        try:
            with socket.create_connection(self.sock.getpeername()[:2],
                                          timeout=min(self.timeout, 1.0)) as s:
                s.sendall(b'{"q":"info"}\n')
                buf = b""
                while not buf.endswith(b"\n") and len(buf) < 1 << 16:
                    chunk = s.recv(65536)
                    if not chunk:
                        break
                    buf += chunk
        except OSError:
            return None
        return buf

    def _recv_answers(self) -> list[Answer]:
        data = self.sock.recv(65536)
        if not data:
            raise ConnectionError("server closed the connection")
        out = []
        for offset, payload in self._dec.feed(data):
            if offset is None:
                raise ProtocolError(2, "empty frame from server")
            a = self.corr.feed(offset, payload)
            if a is not None:
                out.append(a)
        return out

    def ask(self, req: Request) -> Answer:
        """Send one request and wait for its answer."""
        return self.ask_many([req], window=1)[0]

    def _ask_one(self, req: Request) -> Answer:
        return self._pipeline([req], 1)[0]

    def ask_many(self, reqs: Iterable[Request], *, window: int = 64) -> list[Answer]:
        """Pipeline ``reqs`` with at most ``window`` outstanding; answers in request order."""
        self._ensure_checked()
        return self._pipeline(reqs, window)

    def _pipeline(self, reqs: Iterable[Request], window: int) -> list[Answer]:
        window = max(1, min(window, 255))
        todo = list(reqs)
        answers: dict[int, Answer] = {}
        index_of_seq: dict[int, int] = {}
        sent = 0
        while len(answers) < len(todo):
            batch = []
            while sent < len(todo) and self.corr.outstanding() < window:
                req, off, payload = self.corr.prepare(todo[sent])
                index_of_seq[req.seq] = sent
                batch.append(stream_frame(off, payload))
                sent += 1
            if batch:
                self.sock.sendall(b"".join(batch))
            for a in self._recv_answers():  # the socket's timeout bounds the wait
                answers[index_of_seq.pop(a.request.seq)] = a
        return [answers[i] for i in range(len(todo))]


class UdpClient(_SocketClient):
    """Blocking UDP client: one frame per datagram (``[offset][payload]``), retries on loss."""

    def __init__(self, host: str, port: int, layout: Layout, *, timeout: float = 1.0, retries: int = 2,
                 check_schema: bool = True):
        super().__init__(socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET,
                                       socket.SOCK_DGRAM), layout, check_schema)
        self.timeout, self.retries = timeout, retries
        self.addr = (host, port)
        self.sock.settimeout(timeout)

    def ask(self, req: Request) -> Answer:
        """Send ``req``; resend up to ``retries`` times if no complete answer arrives in time."""
        self._ensure_checked()
        return self._ask_one(req)

    def _json_info_bytes(self) -> bytes | None:
        try:
            with socket.socket(self.sock.family, socket.SOCK_DGRAM) as s:
                s.settimeout(min(self.timeout, 1.0))
                s.sendto(b'{"q":"info"}', self.addr)
                data, _ = s.recvfrom(65536)
        except OSError:
            return None
        return data

    def _ask_one(self, req: Request) -> Answer:
        req, off, payload = self.corr.prepare(req)
        for _attempt in range(self.retries + 1):
            self.sock.sendto(bytes((off,)) + payload, self.addr)
            deadline = time.monotonic() + self.timeout
            while time.monotonic() < deadline:
                try:
                    data, _ = self.sock.recvfrom(512)
                except socket.timeout:
                    break
                if len(data) < 1:
                    continue
                a = self.corr.feed(data[0], data[1:])
                if a is not None and a.request.seq == req.seq:
                    return a
        self.corr.forget()
        raise TimeoutError(f"no answer from {self.addr[0]}:{self.addr[1]} after {self.retries + 1} tries")

    def ask_many(self, reqs: Sequence[Request]) -> list[Answer]:
        return [self.ask(r) for r in reqs]
