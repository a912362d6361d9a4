"""YARP ports on the socket server's machinery: one listener per port, the same budgets.

A :class:`YarpPort` is a :class:`~graspaff.runtime.transport.server.SocketServer` whose
connections are :class:`YarpConnection` s: the slots, the eviction of the least useful
connection, the connect rate, the per-turn budget, the back pressure and the deadlines
(a message must be complete within ``frame_timeout`` of its first byte) are the socket
server's own (``server.py`` says why). Only what a unit of input is differs: here one YARP
event (``carriers.py``) — a header, a data message, an administrative message.

What a port does with a message is its ``handler`` (``on_data(items, error, wants_reply)``
returns the reply Bottle or None); administrative messages (``yarp connect``'s ``[list]``,
``[add]``, ``[del]``) go to ``on_admin``. An output port (:class:`OutputPort`) keeps
:class:`Link` s to the input ports ``yarp connect`` named and writes each published Bottle
to them with port command ``D`` (no reply).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import struct
import time

from graspaff.runtime.transport.connection import TcpConnection
from graspaff.runtime.transport.server import ServerConfig, SocketServer
from graspaff.runtime.transport.yarp import bottle as _bottle
from graspaff.runtime.transport.yarp.carriers import (
    TEXT_HELP, Admin, Close, Data, Hello, PortCommand, Receiver, ack_bytes, reply_bytes,
    tcp_header, yarp_number)
from graspaff.runtime.transport.yarp.commands import error_bottle

__all__ = ["Link", "OutputPort", "YarpConnection", "YarpPort", "yarp_config"]

_I32 = struct.Struct("<i")


def yarp_config(base: ServerConfig, host: str) -> ServerConfig:
    """A port's bounds: the socket server's, on ``host``, a free port, and no idle timeout
    (a YARP client — ``yarp rpc``, a C++ RpcClient — holds one connection for its whole
    life; the least useful connection is still evicted when the slots run out)."""
    return dataclasses.replace(base, host=host, tcp_port=0, udp_port=None,
                               idle_timeout=float("inf"), json_lines=False)


class YarpConnection(TcpConnection):
    """One connection to a YARP port: its input is parsed by a :class:`Receiver`, a budget
    of events per turn (``line_budget``, ``turn_time``), as the JSON-lines connections."""

    def __init__(self, server: "YarpPort", peer: str):
        super().__init__(server, peer)
        self.mode = "yarp"   # not "binary": input accumulates in self.lines
        self.receiver = Receiver(limits=server.limits)

    def connection_made(self, transport):
        super().connection_made(transport)
        if self.transport is not None:
            sock = transport.get_extra_info("sockname")
            self.receiver.local_port = sock[1] if sock else 0

    def _answer_lines(self, t) -> tuple[int, bool]:
        done = refused = 0
        until = time.perf_counter() + self.config.turn_time
        port: YarpPort = self.server
        out: list[bytes] = []
        more = True     # until an event is found incomplete: complete ones may be waiting
        while done < self.config.line_budget and not t.is_closing():
            event = self.receiver.next_event(self.lines)
            if event is None:
                more = False
                break
            done += 1
            if isinstance(event, Close):
                if event.reply:
                    out.append(event.reply)
                if out:
                    t.write(b"".join(out))
                    out = []
                if not event.clean:
                    port.client_log.note(self.peer, f"YARP connections closed ({event.why[:60]})")
                self.lines.clear()
                self._finish(t)
                return done, False
            if isinstance(event, Hello):
                out.append(event.reply)
                continue
            carrier, ack = self.receiver.carrier, self.receiver.ack
            if isinstance(event, Data):
                reply = port.on_data(event.items, event.error, event.wants_reply)
                if event.error is not None:
                    refused += 1
                if event.wants_reply:
                    if reply is None:
                        reply = []
                    out.append(reply_bytes(reply, carrier, ack))
                else:
                    out.append(ack_bytes(carrier, ack))
            elif isinstance(event, Admin):
                out.append(reply_bytes(port.on_admin(event.items, event.error), carrier, ack))
            elif isinstance(event, PortCommand):
                if carrier == "text":
                    out.append(self._text_command(event).encode())
                out.append(ack_bytes(carrier, ack))
            if time.perf_counter() >= until:
                break
        self.server.stats.frames += done
        if refused:
            self.server.stats.refused_frames += refused
            self.server.client_log.note(self.peer, "refused YARP bottles", refused)
        if out:
            t.write(b"".join(out))
        return done, more and bool(self.lines) and not self.receiver.closed

    def _finish(self, t) -> None:
        """Close after what was written (the refusal) is sent: the slot is free at once,
        the transport flushes and closes (``abort`` would drop the refusal)."""
        if not self.closed:
            self.closed = True
            self.server._release(self)
        self.transport = None
        t.close()
        if t.get_write_buffer_size():   # a peer that does not read: dropped, as in server.py
            self.server.loop.call_later(self.config.write_timeout, t.abort)

    def _text_command(self, cmd: PortCommand) -> str:
        if cmd.key in ("?", "h"):
            return TEXT_HELP
        if cmd.key == "*":
            return f"This is {self.server.port_name}\n*** end of message\n"
        return ("Port command not understood.\nType d to send data to the port's owner.\n"
                "Type ? for help.\n")


class YarpPort(SocketServer):
    """One YARP port: ``port_name`` (registered by the service), a listener on ``host``
    (``config``), and what it does with messages (``on_data``)."""

    connection_class = YarpConnection

    def __init__(self, port_name: str, config: ServerConfig, *, on_data=None,
                 limits: _bottle.Limits | None = None, logger: logging.Logger | None = None,
                 responder=None):
        super().__init__(None, config, responder=responder, logger=logger)
        self.port_name = port_name
        self.limits = limits or _bottle.Limits()
        self._on_data = on_data

    def on_data(self, items, error, wants_reply: bool):
        if self._on_data is None:
            return error_bottle("unknown_message", f"{self.port_name} takes no data")
        try:
            return self._on_data(items, error, wants_reply)
        except Exception:  # a handler bug must not take the port down
            self.log.exception("%s: handler failed", self.port_name)
            return error_bottle("internal", "the port's handler failed (logged by the server)")

    def on_admin(self, items, error) -> list:
        """``yarp connect``/``yarp disconnect``'s administrative messages (only what those
        need); an input port has no outputs to list, add or remove."""
        if error is not None or not items:
            return [-1, f"bad administrative message: {error or 'empty'}"]
        head = str(items[0])
        if head == "list":
            return []
        if head == "ver":
            return [_bottle.Vocab("ver"), 1, 0, 0]
        if head in ("add", "del"):
            return [-1, f"{self.port_name} is an input port: it has no outputs"]
        return [-1, f"administrative command {head!r} not supported by {self.port_name}"]

    def address(self) -> tuple[str, int]:
        return self.tcp_address


class Link:
    """An output connection from an :class:`OutputPort` to one input port, over the tcp
    carrier with acknowledgements (which are read and dropped)."""

    def __init__(self, target: str, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self.target, self.reader, self.writer = target, reader, writer
        self.drain_task: asyncio.Task | None = None

    @classmethod
    async def open(cls, source: str, target: str, host: str, port: int, timeout: float = 2.0):
        reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout)
        name = source.encode() + b"\0"
        writer.write(tcp_header(ack=True) + _I32.pack(len(name)) + name)
        head = await asyncio.wait_for(reader.readexactly(8), timeout)
        if head[:2] != b"YA" or head[6:] != b"RP":
            writer.close()
            raise OSError(f"{target} did not answer the tcp carrier's header")
        link = cls(target, reader, writer)
        link.drain_task = asyncio.get_running_loop().create_task(link._drain())
        return link

    async def _drain(self):
        try:
            while await self.reader.read(4096):
                pass
        except (OSError, asyncio.CancelledError):
            pass
        finally:
            self.writer.close()

    @property
    def alive(self) -> bool:
        return not self.writer.is_closing()

    def send(self, items) -> None:
        payload = _I32.pack(0) + b"~D\x00\x01" + _bottle.encode(items)
        if self.writer.transport.get_write_buffer_size() > 256 * 1024:
            self.close()   # a reader that does not read is dropped, never buffered without end
            return
        self.writer.write(yarp_number(10) + bytes((1, 1)) + b"\xff" * 8
                          + _I32.pack(len(payload)) + _I32.pack(0) + payload)

    def close(self) -> None:
        if self.drain_task is not None:
            self.drain_task.cancel()
        self.writer.close()


class OutputPort(YarpPort):
    """A streaming output port: ``yarp connect NAME /reader`` (or ``yarp read /reader
    NAME``) adds a :class:`Link`; :meth:`publish` writes a Bottle to every link.
    ``resolve(name)`` -> ``(host, port)`` asks the name server (run off the event loop);
    ``greeting()`` is the Bottle a new link gets first (the current table's identity)."""

    def __init__(self, port_name: str, config: ServerConfig, *, resolve, greeting=None,
                 max_links: int = 64, logger: logging.Logger | None = None):
        super().__init__(port_name, config, logger=logger)
        self._resolve, self._greeting, self.max_links = resolve, greeting, max_links
        self.links: dict[str, Link] = {}
        self._pending: set[asyncio.Task] = set()

    def on_admin(self, items, error) -> list:
        if error is not None or not items:
            return super().on_admin(items, error)
        head = str(items[0])
        target = _port_of(items[2] if head == "list" and len(items) > 2 else
                          items[1] if len(items) > 1 else "")
        if head == "list":
            link = self.links.get(target)
            if target and link is not None and link.alive:
                return [["from", self.port_name], ["to", target], ["carrier", "tcp"]]
            return []
        if head == "add":
            if not target.startswith("/"):
                return [-1, f"not a port name: {target!r}"]
            if len(self.links) >= self.max_links:
                return [-1, f"{self.port_name} has {self.max_links} connections already"]
            task = self.loop.create_task(self._connect(target))
            self._pending.add(task)
            task.add_done_callback(self._pending.discard)
            return [0, f"Added connection from {self.port_name} to {target}"]
        if head == "del":
            link = self.links.pop(target, None)
            if link is None:
                return [-1, f"no connection from {self.port_name} to {target}"]
            link.close()
            return [0, f"Removed connection from {self.port_name} to {target}"]
        return super().on_admin(items, error)

    async def _connect(self, target: str) -> None:
        try:
            host, port = await self.loop.run_in_executor(None, self._resolve, target)
            link = await Link.open(self.port_name, target, host, port)
        except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError, ValueError) as exc:
            self.log.warning("%s: cannot connect to %s (%s)", self.port_name, target, exc)
            return
        old = self.links.pop(target, None)
        if old is not None:
            old.close()
        self.links[target] = link
        if self._greeting is not None:
            try:
                greeting = self._greeting()
            except Exception:
                self.log.exception("%s: no greeting", self.port_name)
                greeting = None
            if greeting is not None:
                link.send(greeting)
        self.log.info("%s: streaming to %s", self.port_name, target)

    def publish(self, items) -> None:
        """Write ``items`` to every live link (on the port's loop; thread-safe callers use
        ``loop.call_soon_threadsafe``)."""
        for target, link in list(self.links.items()):
            if not link.alive:
                del self.links[target]
                continue
            link.send(items)

    async def stop(self) -> None:
        for task in list(self._pending):
            task.cancel()
        for link in self.links.values():
            link.close()
        self.links.clear()
        await super().stop()


def _port_of(value) -> str:
    """``/reader`` from ``/reader``, ``tcp://reader`` or ``tcp:/reader``."""
    text = str(value)
    if ":/" in text:
        text = "/" + text.split(":/", 1)[1].lstrip("/")
    return text
