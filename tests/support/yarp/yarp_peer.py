"""The real YARP as the test peer: its ``yarpserver`` and ``yarp`` tools, built from the
yarp-middleware 3.5.0 sdist by ``tests/support/yarp/build_yarp.sh`` into a cache outside the
checkout (``$GRASPAFF_YARP_CACHE``, default ``~/.cache/graspaff/yarp-3.5.0``; ``.ci/run``
builds it when it can). Tests that need them skip with the reason when they are missing.

:class:`YarpWorld` is one scratch YARP installation: its own ``YARP_CONFIG_HOME`` and
``YARP_DATA_HOME``, a ``yarpserver --write`` on a free port (it listens on the host's
address, and writes it into ``yarp.conf``, where graspaff and the ``yarp`` tool find it),
and helpers to run ``yarp`` commands in it.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from pathlib import Path

import pytest

CACHE = Path(os.environ.get("GRASPAFF_YARP_CACHE", Path.home() / ".cache/graspaff/yarp-3.5.0"))
BIN = CACHE / "bin"


def yarp_tools() -> tuple[Path, Path] | None:
    server, tool = BIN / "yarpserver", BIN / "yarp"
    if server.exists() and tool.exists():
        return server, tool
    return None


def need_yarp() -> tuple[Path, Path]:
    found = yarp_tools()
    if found is None:
        pytest.skip(f"the real YARP is not built ({BIN}/yarpserver missing; "
                    "bash tests/support/yarp/build_yarp.sh builds it)")
    return found


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


class YarpWorld:
    """A scratch YARP setup with a running name server (``start``/``stop``/``restart``)."""

    def __init__(self, root: Path):
        self.server_bin, self.yarp_bin = need_yarp()
        self.root = root
        self.conf = root / "conf"
        self.data = root / "data"
        self.conf.mkdir(parents=True, exist_ok=True)
        self.data.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.proc: subprocess.Popen | None = None
        self.env = {**os.environ, "YARP_CONFIG_HOME": str(self.conf),
                    "YARP_DATA_HOME": str(self.data)}
        self.env.pop("YARP_NAMESPACE", None)
        self.env.pop("XDG_CONFIG_HOME", None)

    @property
    def address(self) -> tuple[str, int]:
        words = (self.conf / "yarp.conf").read_text().split()
        return words[0], int(words[1])

    def start(self) -> "YarpWorld":
        conf = self.conf / "yarp.conf"
        if conf.exists():
            conf.unlink()
        log = open(self.root / "yarpserver.log", "ab")
        self.proc = subprocess.Popen([str(self.server_bin), "--socket", str(self.port), "--write"],
                                     env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, cwd=self.root)
        log.close()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"yarpserver exited {self.proc.returncode}: "
                                   + (self.root / "yarpserver.log").read_text()[-500:])
            if conf.exists() and conf.read_text().strip():
                try:
                    with socket.create_connection(self.address, timeout=0.5):
                        return self
                except OSError:
                    pass
            time.sleep(0.05)
        raise RuntimeError("yarpserver did not come up within 20 s")

    def stop(self, kill: bool = False) -> None:
        """Stop the name server (``kill``: SIGKILL, as a crash)."""
        if self.proc is not None and self.proc.poll() is None:
            if kill:
                self.proc.kill()
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()

    def yarp(self, *args: str, stdin: str | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
        """Run ``yarp ARGS`` in this world (its output merged: YARP logs to stderr)."""
        return subprocess.run([str(self.yarp_bin), *args], env=self.env, input=stdin,
                              capture_output=True, text=True, timeout=timeout)

    def popen(self, *args: str, **kw) -> subprocess.Popen:
        return subprocess.Popen([str(self.yarp_bin), *args], env=self.env, text=True, **kw)

    def rpc(self, port: str, lines: list[str], timeout: float = 120) -> list[str]:
        """``yarp rpc PORT`` fed ``lines``; the text of each reply, in order."""
        out = self.yarp("rpc", port, stdin="".join(line + "\n" for line in lines), timeout=timeout)
        replies = []
        many: list[str] | None = None
        for line in (out.stdout + "\n" + out.stderr).splitlines():
            text = line.split("] ", 1)[1] if line.startswith("[INFO] ") else line
            if many is not None:
                if text.startswith("  "):
                    many.append(text[2:])
                    continue
                replies.append("\n".join(many))
                many = None
            if text.startswith("Response: "):
                replies.append(text[len("Response: "):])
            elif text.startswith("Responses:"):
                many = []
        if many is not None:
            replies.append("\n".join(many))
        return replies
