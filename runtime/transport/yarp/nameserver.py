"""Finding the YARP name server and talking to it: register, query, unregister.

Found as YARP finds it (``yarp::os::impl::NameConfig``): ``--yarp-server HOST:PORT`` if
given; else the file YARP's own tools read and ``yarpserver --write`` writes — in
``$YARP_CONFIG_HOME``, else ``$XDG_CONFIG_HOME/yarp``, else ``~/.config/yarp`` — named
``yarp.conf`` for the default namespace ``/root``, else after the namespace
(``$YARP_NAMESPACE``, else the first word of ``yarp_namespace.conf`` there; ``/my/ns`` ->
``_my_ns.conf``). The file holds ``HOST PORT [yarp]`` (or a ``[name]`` group with
``host`` and ``port``).

The name server speaks a line protocol on its socket: ``NAME_SERVER register NAME tcp
HOST PORT`` → ``registration name NAME ip HOST port PORT type tcp`` and ``*** end of
message``. One short connection per command, with a timeout, so a dead name server costs a
bounded wait (:class:`NameServerError`), never a hang. It listens on the host's address
(what it wrote in the file), not necessarily on 127.0.0.1: connect to what the file says.
"""

from __future__ import annotations

import os
import re
import socket
from dataclasses import dataclass
from pathlib import Path

__all__ = ["NameServer", "NameServerError", "Registration", "config_dir", "find_name_server"]

END = b"*** end of message"
_REG = re.compile(r"registration name (\S+) ip (\S+) port (\d+) type (\S*)")


class NameServerError(OSError):
    """The name server cannot be found or does not answer (one line, what to do)."""


@dataclass(frozen=True)
class Registration:
    """What the name server holds for a port name."""

    name: str
    host: str
    port: int
    carrier: str

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port


def config_dir(env=None) -> Path:
    """YARP's configuration folder (``yarp::conf::dirs::yarpconfighome``)."""
    env = os.environ if env is None else env
    if env.get("YARP_CONFIG_HOME"):
        return Path(env["YARP_CONFIG_HOME"])
    if env.get("XDG_CONFIG_HOME"):
        return Path(env["XDG_CONFIG_HOME"]) / "yarp"
    return Path(env.get("HOME") or Path.home()) / ".config" / "yarp"


def _namespace(folder: Path, env) -> str:
    space = env.get("YARP_NAMESPACE", "")
    if not space:
        try:
            space = (folder / "yarp_namespace.conf").read_text(errors="replace")
        except OSError:
            space = ""
    words = space.split()
    return words[0] if words else "/root"


def _parse_conf(text: str) -> tuple[str, int] | None:
    if text.lstrip().startswith("["):
        host = port = None
        in_name = False
        for line in text.splitlines():
            line = line.strip()
            if line.startswith("["):
                in_name = line == "[name]"
            elif in_name and line:
                key, _, value = line.partition(" ")
                if key == "host":
                    host = value.strip().strip('"')
                elif key == "port":
                    port = value.strip()
        words = [host, port] if host and port else []
    else:
        words = text.replace('"', " ").split()
    if len(words) < 2 or not str(words[1]).isdigit() or not 0 < int(words[1]) < 65536:
        return None
    return words[0], int(words[1])


def find_name_server(explicit: str | None = None, env=None) -> tuple[str, int, str]:
    """``(host, port, where it was found)``; :class:`NameServerError` if nowhere."""
    env = os.environ if env is None else env
    if explicit:
        host, _, port = explicit.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise NameServerError(f"--yarp-server {explicit!r}: allowed HOST:PORT")
        return host.strip("[]"), int(port), "--yarp-server"
    folder = config_dir(env)
    space = _namespace(folder, env)
    name = "yarp.conf" if space == "/root" else re.sub(r"[^0-9A-Za-z]", "_", space) + ".conf"
    path = folder / name
    try:
        text = path.read_text(errors="replace")
    except OSError:
        raise NameServerError(f"no YARP name server configured: {path} cannot be read (start "
                              f"'yarpserver --write', or give --yarp-server HOST:PORT)") from None
    found = _parse_conf(text)
    if found is None:
        raise NameServerError(f"{path}: not a YARP name server address (expected 'HOST PORT'); "
                              "rewrite it with 'yarpserver --write' or give --yarp-server HOST:PORT")
    return found[0], found[1], str(path)


class NameServer:
    """A client of one name server at ``(host, port)``; every call is one short connection
    of at most ``timeout`` seconds. ``locate`` re-reads the address before each call (the
    name server may have restarted elsewhere and rewritten its file)."""

    def __init__(self, host: str, port: int, *, timeout: float = 2.0, locate=None):
        self.host, self.port, self.timeout, self._locate = host, port, timeout, locate

    def _refresh(self) -> None:
        if self._locate is not None:
            try:
                self.host, self.port, _ = self._locate()
            except NameServerError:
                pass

    def command(self, text: str) -> str:
        """Send one command, return the reply text (without the end marker)."""
        self._refresh()
        try:
            with socket.create_connection((self.host, self.port), timeout=self.timeout) as s:
                s.sendall(f"NAME_SERVER {text}\n".encode())
                out = bytearray()
                while END not in out and len(out) < 1 << 20:
                    chunk = s.recv(65536)
                    if not chunk:
                        break
                    out += chunk
        except OSError as exc:
            raise NameServerError(f"YARP name server {self.host}:{self.port} does not answer "
                                  f"({exc.strerror or exc})") from None
        if END not in out:
            raise NameServerError(f"YARP name server {self.host}:{self.port}: reply without "
                                  f"'*** end of message' to {text.split()[0]!r}")
        return out.split(END, 1)[0].decode("utf-8", "replace")

    def local_address_for(self) -> str:
        """This host's address on the route to the name server (where YARP peers that
        reach the name server reach us): the local end of a connection to it."""
        self._refresh()
        try:
            with socket.create_connection((self.host, self.port), timeout=self.timeout) as s:
                return s.getsockname()[0]
        except OSError as exc:
            raise NameServerError(f"YARP name server {self.host}:{self.port} does not answer "
                                  f"({exc.strerror or exc})") from None

    def query(self, name: str) -> Registration | None:
        m = _REG.search(self.command(f"query {name}"))
        return Registration(m[1], m[2], int(m[3]), m[4]) if m else None

    def register(self, name: str, host: str, port: int, carrier: str = "tcp") -> Registration:
        m = _REG.search(self.command(f"register {name} {carrier} {host} {port}"))
        if not m:
            raise NameServerError(f"YARP name server refused to register {name}")
        return Registration(m[1], m[2], int(m[3]), m[4])

    def unregister(self, name: str) -> None:
        self.command(f"unregister {name}")
