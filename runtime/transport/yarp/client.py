"""A small YARP RPC client over the tcp carrier (what a C++ ``RpcClient`` does): for
scripts, the tests and the benchmark. ``YarpRpcClient.by_name("/graspaff/rpc")`` asks the
name server where the port is; :meth:`ask` sends one Bottle and returns the reply Bottle.
Standard library only; blocking, with a timeout."""

from __future__ import annotations

import socket
import struct

from graspaff.runtime.transport.yarp import bottle as _bottle
from graspaff.runtime.transport.yarp.carriers import tcp_header, yarp_number
from graspaff.runtime.transport.yarp.nameserver import NameServer, find_name_server

__all__ = ["YarpRpcClient"]

_I32 = struct.Struct("<i")
_CMD_DATA = _I32.pack(0) + b"~d\x00\x01"   # port command "d": data, a reply is wanted


class YarpRpcClient:
    """One tcp-carrier connection to a YARP port at ``(host, port)``, named ``sender``."""

    def __init__(self, host: str, port: int, *, sender: str = "/graspaff/client",
                 timeout: float = 5.0, ack: bool = True):
        self.ack = ack
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        name = sender.encode() + b"\0"
        self.sock.sendall(tcp_header(ack) + _I32.pack(len(name)) + name)
        head = self._exactly(8)
        if head[:2] != b"YA" or head[6:] != b"RP":
            self.close()
            raise OSError(f"{host}:{port} is not a YARP port (header reply {head!r})")
        self._buf = bytearray()

    @classmethod
    def by_name(cls, port_name: str, *, server: str | None = None, **kw) -> "YarpRpcClient":
        """Connect to a registered port, finding the name server as YARP does."""
        host, port, _ = find_name_server(server)
        reg = NameServer(host, port).query(port_name)
        if reg is None:
            raise OSError(f"{port_name} is not registered with the YARP name server {host}:{port}")
        return cls(reg.host, reg.port, **kw)

    def _exactly(self, n: int) -> bytes:
        out = bytearray()
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError("the port closed the connection")
            out += chunk
        return bytes(out)

    def send(self, items, *, reply: bool = True) -> None:
        """Send one Bottle (``reply=False``: port command ``D``, nothing comes back but the
        acknowledgement)."""
        payload = (_CMD_DATA if reply else _I32.pack(0) + b"~D\x00\x01") + _bottle.encode(items)
        self.sock.sendall(yarp_number(10) + bytes((1, 1)) + b"\xff" * 8
                          + _I32.pack(len(payload)) + _I32.pack(0) + payload)

    def read_reply(self) -> list:
        """One reply Bottle (and its acknowledgement)."""
        head = self._exactly(8)
        tag, count = struct.unpack("<ii", head)
        data = bytearray(head)
        data += self._rest(count, tag & 0xFF)
        if self.ack:
            self._exactly(8)
        return _bottle.decode(bytes(data), _bottle.Limits(max_bytes=1 << 24))

    def _rest(self, count: int, sub: int) -> bytes:
        # read the bottle's items as they come: their sizes are in their tags
        out = bytearray()
        for _ in range(count):
            code = sub or _I32.unpack(self._grab(out, 4))[0]
            self._item(out, code)
        return bytes(out)

    def _grab(self, out: bytearray, n: int) -> bytes:
        chunk = self._exactly(n)
        out += chunk
        return chunk

    def _item(self, out: bytearray, code: int) -> None:
        sizes = {_bottle.INT8: 1, _bottle.INT16: 2, _bottle.INT32: 4, _bottle.VOCAB: 4,
                 _bottle.FLOAT32: 4, _bottle.INT64: 8, _bottle.FLOAT64: 8}
        if code in sizes:
            self._grab(out, sizes[code])
        elif code in (_bottle.STRING, _bottle.BLOB):
            n = _I32.unpack(self._grab(out, 4))[0]
            self._grab(out, n)
        elif code & _bottle.LIST:
            count = _I32.unpack(self._grab(out, 4))[0]
            sub = code & 0xFF
            for _ in range(count):
                self._item(out, sub or _I32.unpack(self._grab(out, 4))[0])
        else:
            raise _bottle.BottleError(f"reply with unknown tag {code}")

    def ask(self, items) -> list:
        """Send a Bottle and return the reply Bottle."""
        self.send(items)
        return self.read_reply()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
