"""The socket server under hostile clients, on loopback: what a well-behaved client sees.

``graspaff serve`` runs in its own process (TCP + UDP), the attacker in another (from
127.0.0.2, another peer than the probes), and the well-behaved probes in this one; each
attack runs for a bounded time (``--seconds``):

0. **baseline**: the same probes with no attack, for scale.
1. **burst + reset**: 20 connections each send 256 KiB of pipelined requests and reset
   (SO_LINGER 0), over and over.
2. **slow drip**: 254 connections from 254 source addresses (127.0.0.2 ..) send one byte a
   second and reconnect when dropped, against ``--max-connections 254`` (every slot).
   ``drip1``: the same from one address, against the default ``--max-per-peer``.
3. **garbage**: random bytes as fast as possible over 4 TCP connections (two read their
   answers, two never do), 2 JSON-lines connections of random lines, and a UDP flood.
4. **lag**: the server's own event-loop lag under burst + reset, with its thread's CPU time
   during the worst stalls (to tell the server's work from a loaded machine's scheduling).

Probes, one question at a time, each answer checked against the table: TCP, UDP and JSON
lines on a kept connection (a controller), and TCP on a new connection per question (under
slow drip: TCP and JSON lines on new connections, TCP on a kept one). A probe that times
out after 1 s or gets a wrong answer fails. Per attack: the probes' p50 / p99 / max latency
and success rate, the attacker's bytes, the server's log lines (per MiB of attacker input),
and the server's shutdown time on SIGINT *during* the attack with its exit code. Targets
(issue 12): under burst + reset p99 < 50 ms and max < 100 ms, shutdown < 1 s; >= 99 %
served under slow drip; < 10 log lines per MiB.

Run: ``.venv/bin/python tests/bench/bench_attacks.py [--seconds 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:  # the UDP port must be free too
        u.bind(("127.0.0.1", port))
    return port


# --- the attackers (run in a child process: python bench_attacks.py --attack KIND) ------------

def _stability_frames(nbytes: int) -> bytes:
    from graspaff.runtime.protocol import codec as P
    L = P.Layout.default()
    one = b"".join(P.stream_frame(*P.encode_request(
        P.StabilityRequest(seq=k % 256, object_id=k % len(L.catalog), action=L.action_codes(k % L.n_actions)), L))
        for k in range(256))
    return (one * (nbytes // len(one) + 1))[:nbytes - nbytes % 10]


ATTACKER = "127.0.0.2"   # another loopback address: the attacker is another peer than the probes


def _connect(port: int, timeout: float) -> socket.socket:
    s = socket.socket()
    s.settimeout(timeout)
    s.bind((ATTACKER, 0))
    s.connect(("127.0.0.1", port))
    return s


def _reset(sock: socket.socket) -> None:
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def attack_burst(port: int, seconds: float, sent: list) -> None:
    burst = _stability_frames(256 * 1024)
    end = time.monotonic() + seconds

    def one():
        while time.monotonic() < end:
            try:
                s = _connect(port, 2)
                s.sendall(burst)
                sent.append(len(burst))
                _reset(s)
            except OSError:
                time.sleep(0.01)
    threads = [threading.Thread(target=one) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def attack_drip(port: int, seconds: float, sent: list, one_address: bool = False) -> None:
    end = time.monotonic() + seconds
    addrs = [(ATTACKER, k) if one_address else (f"127.0.0.{k}", 0) for k in range(2, 256)]
    socks: dict[tuple, socket.socket | None] = {a: None for a in addrs}

    def connect(a):
        s = socket.socket()
        s.settimeout(0.5)
        s.bind((a[0], 0))
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        return s
    while time.monotonic() < end:
        t0 = time.monotonic()
        for a in addrs:
            s = socks[a]
            try:
                if s is None:
                    s = socks[a] = connect(a)
                s.send(b"\x09")   # one byte of a stability frame, one byte a second
                sent.append(1)
            except OSError:
                if s is not None:
                    s.close()
                socks[a] = None   # dropped: reconnect on the next round
        time.sleep(max(0.0, 1.0 - (time.monotonic() - t0)))
    for s in socks.values():
        if s is not None:
            s.close()


def attack_garbage(port: int, seconds: float, sent: list) -> None:
    end = time.monotonic() + seconds
    rng = random.Random(7)
    junk = bytes(rng.randrange(256) for _ in range(1 << 16))
    lines = b"".join(b'{"q":' + bytes(rng.choice(b'abc{}[]":,0123 ') for _ in range(40)) + b"\n"
                     for _ in range(1500))

    def tcp(payload: bytes, read: bool):
        while time.monotonic() < end:
            try:
                s = _connect(port, 1)
                if read:
                    threading.Thread(target=_drain, args=(s, end), daemon=True).start()
                while time.monotonic() < end:
                    s.sendall(payload)
                    sent.append(len(payload))
                s.close()
            except OSError:
                time.sleep(0.05)

    def udp():
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.bind((ATTACKER, 0))
        u.setblocking(False)
        k = 0
        while time.monotonic() < end:
            d = junk[k % 60000: k % 60000 + 1 + k % 20]
            k += 7
            try:
                u.sendto(d, ("127.0.0.1", port))
                sent.append(len(d))
            except BlockingIOError:
                time.sleep(0.0005)
            except OSError:
                pass
            if k % 70 == 0:
                time.sleep(0.0002)  # a flood, not a busy loop that starves our own probes
        u.close()
    threads = [threading.Thread(target=tcp, args=(junk, r)) for r in (True, True, False, False)]
    threads += [threading.Thread(target=tcp, args=(lines, True)) for _ in range(2)]
    threads.append(threading.Thread(target=udp))
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _drain(s: socket.socket, end: float) -> None:
    try:
        while time.monotonic() < end and s.recv(65536):
            pass
    except OSError:
        pass


def run_attacker(kind: str, port: int, seconds: float) -> None:
    sent: list = []
    {"burst": attack_burst, "drip": attack_drip, "garbage": attack_garbage,
     "drip1": lambda p, s, out: attack_drip(p, s, out, one_address=True)}[kind](port, seconds, sent)
    print(json.dumps({"bytes": sum(sent)}), flush=True)


# --- the probes (here) --------------------------------------------------------------------------

class Probe:
    """A well-behaved client asking one question at a time; records latency and success."""

    def __init__(self, port: int, kind: str, *, reconnect: bool = False):
        self.json_sock = self.json_buf = None
        from graspaff.runtime.protocol import codec as P
        from graspaff.runtime.table.lookup import load_table
        self.P, self.L = P, P.Layout.default()
        self.table = load_table(ROOT / "tables" / "grasp.msgpack")
        self.port, self.kind, self.reconnect = port, kind, reconnect
        self.lat: list[float] = []
        self.ok = self.failed = 0

    def _question(self, k: int):
        name, _ = self.L.catalog[k % len(self.L.catalog)]
        a = k % self.L.n_actions
        return name, a, tuple(self.table.stability(name, a).raw)

    def run(self, until: float) -> None:
        from graspaff.runtime.transport.client import TcpClient, UdpClient
        client, k = None, 0
        while time.monotonic() < until:
            name, a, want = self._question(k)
            k += 1
            t0 = time.perf_counter()
            try:
                if self.kind == "json":
                    got = self._json(name, a)
                else:
                    if client is None or self.reconnect:
                        if client is not None:
                            client.close()
                        cls = TcpClient if self.kind == "tcp" else UdpClient
                        client = (cls(*("127.0.0.1", self.port), self.L, timeout=1.0) if cls is TcpClient
                                  else cls("127.0.0.1", self.port, self.L, timeout=1.0, retries=0))
                    req = self.P.StabilityRequest(seq=0, object_id=self.L.catalog_id(name),
                                                  action=self.L.action_codes(a))
                    got = tuple(client.ask(req).responses[0].probs)
                good = got == want
            except (OSError, AttributeError, TimeoutError):
                good = False
                if client is not None:
                    client.close()
                client = None
            dt = time.perf_counter() - t0
            self.lat.append(dt)
            if good:
                self.ok += 1
            else:
                self.failed += 1
            time.sleep(0.005)
        if client is not None:
            client.close()
        if self.json_sock is not None:
            self.json_sock.close()

    def _json(self, name: str, a: int):
        if self.json_sock is None or self.reconnect:
            if self.json_sock is not None:
                self.json_sock.close()
            self.json_sock = socket.create_connection(("127.0.0.1", self.port), timeout=1.0)
        s = self.json_sock
        try:
            line = {"q": "stability", "object": name}
            line.update((n, st[c]) for n, st, c in zip(self.L.action_names, self.L.action_states,
                                                       self.L.action_codes(a)))
            s.sendall(json.dumps(line).encode() + b"\n")
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(4096)
                if not chunk:
                    raise OSError("closed")
                buf += chunk
        except OSError:
            s.close()
            self.json_sock = None
            raise
        return tuple(json.loads(buf)["raw"])

    @property
    def label(self) -> str:
        return f"{self.kind}{' (new conn.)' if self.reconnect else ''}"

    def p99(self) -> float:
        xs = sorted(self.lat) or [0.0]
        return xs[min(len(xs) - 1, int(0.99 * len(xs)))] * 1e3

    def summary(self, baseline: dict | None = None) -> str:
        xs = sorted(self.lat) or [0.0]
        pct = lambda q: xs[min(len(xs) - 1, int(q * len(xs)))] * 1e3  # noqa: E731
        n = self.ok + self.failed
        base = (baseline or {}).get(self.label)
        ratio = f"  (p99 {self.p99() / base:5.1f}x the baseline's)" if base else ""
        return (f"{self.label:<16} n={n:>5}  "
                f"ok {100 * self.ok / max(n, 1):6.2f} %  p50 {pct(0.5):6.2f} ms  p99 {pct(0.99):6.2f} ms  "
                f"max {xs[-1] * 1e3:7.2f} ms{ratio}")


# --- orchestration ----------------------------------------------------------------------------

class Server:
    def __init__(self, port: int, *extra: str):
        self.log = open(os.devnull if False else Path(os.environ.get("TMPDIR", "/tmp")) /
                        f"bench-attacks-{os.getpid()}-{port}.log", "w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "graspaff", "serve", "--tcp", f"127.0.0.1:{port}", "--udp",
             f"127.0.0.1:{port}", "--reload-interval", "0", *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.proc.stdout.readline()
        if "listening" not in line:
            raise SystemExit(f"server did not start: {line!r}")

    def log_lines(self) -> list[str]:
        self.log.flush()
        return Path(self.log.name).read_text().splitlines()

    def stop(self) -> tuple[float, int]:
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            rc = self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        return time.monotonic() - t0, rc


_PROBES = (("tcp", False), ("udp", False), ("json", False), ("tcp", True))


def run_attack(kind: str | None, seconds: float, server_args=(), probes=_PROBES) -> dict:
    port = _free_port()
    srv = Server(port, *server_args)
    before = len(srv.log_lines())
    att = None
    if kind is not None:
        att = subprocess.Popen([sys.executable, __file__, "--attack", kind, "--port", str(port),
                                "--seconds", str(seconds)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        time.sleep(min(2.0, seconds / 3) if kind.startswith("drip") else 0.3)  # let it take hold
    until = time.monotonic() + (seconds - (0.6 if kind else 0)
                                - (min(2.0, seconds / 3) if kind and kind.startswith("drip") else 0))
    ps = [Probe(port, k, reconnect=r) for k, r in probes]
    threads = [threading.Thread(target=p.run, args=(until,)) for p in ps]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    shutdown, rc = srv.stop()          # during the attack's last moments
    attacked = 0
    if att is not None:
        out, _ = att.communicate(timeout=seconds + 30)
        attacked = json.loads(out.strip().splitlines()[-1])["bytes"]
    lines = srv.log_lines()[before:]
    noise = [x for x in lines if "INFO graspaff.serve:" not in x and "TCP server on" not in x
             and "UDP server on" not in x]
    Path(srv.log.name).unlink()
    return {"probes": ps, "bytes": attacked, "lines": noise, "shutdown": shutdown, "rc": rc}


BASELINE: dict[str, float] = {}   # probe label -> p99 ms with no attack, this run


def report(title: str, res: dict) -> None:
    mib = res["bytes"] / 2**20
    print(f"\n== {title}")
    for p in res["probes"]:
        print("   " + p.summary(BASELINE))
    per = f"{len(res['lines']) / mib:.2f} per MiB" if mib >= 1 else f"{res['bytes']} bytes"
    print(f"   attacker sent {mib:8.2f} MiB; server log lines {len(res['lines'])} "
          f"({per}); shutdown on SIGINT {res['shutdown'] * 1e3:.0f} ms, exit {res['rc']}")
    bad = [x for x in res["lines"] if "Task was destroyed" in x or "Traceback" in x]
    if bad:
        print("   !! " + "\n   !! ".join(bad[:5]))
    for x in res["lines"][:4]:
        print("   log: " + x[:150])


def loop_lag(kind: str, seconds: float) -> None:
    """The server's event loop itself under an attack: the server runs in this process (no
    probes), a 2 ms timer records how late it fires and how much CPU the server's thread used
    meanwhile. A late timer with little CPU is the OS not running the server (a loaded
    machine), not the server holding its loop."""
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    from graspaff.runtime.table.lookup import load_table
    port = _free_port()
    srv = ServerThread(SocketServer(load_table(ROOT / "tables" / "grasp.msgpack"),
                                    ServerConfig(tcp_port=port, udp_port=port))).start()
    lags: list[tuple[float, float]] = []
    end = time.monotonic() + seconds

    def tick(expected: float, cpu0: float) -> None:
        lags.append((time.monotonic() - expected, time.thread_time() - cpu0))
        if time.monotonic() < end:
            srv._loop.call_later(0.002, tick, time.monotonic() + 0.002, time.thread_time())
    srv.call(tick, time.monotonic(), time.thread_time())
    subprocess.run([sys.executable, __file__, "--attack", kind, "--port", str(port), "--seconds",
                    str(seconds)], cwd=ROOT, stdout=subprocess.DEVNULL, timeout=seconds + 30)
    srv.stop()
    xs = sorted(lags)
    pct = lambda q: xs[min(len(xs) - 1, int(q * len(xs)))][0] * 1e3  # noqa: E731
    print(f"\n== event-loop lag under '{kind}' (server in this process, {len(xs)} ticks; "
          f"load average {os.getloadavg()[0]:.1f})")
    print(f"   lag p50 {pct(0.5):.1f} ms, p99 {pct(0.99):.1f} ms, max {xs[-1][0] * 1e3:.1f} ms")
    worst = ", ".join(f"{lag * 1e3:.0f} ms ({cpu * 1e3:.0f} ms CPU)" for lag, cpu in xs[-5:])
    print(f"   the 5 worst, with the server thread's CPU time during each: {worst}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="per attack")
    ap.add_argument("--only", choices=("baseline", "burst", "drip", "drip1", "garbage", "lag"),
                    action="append",
                    help="run only these (repeatable)")
    ap.add_argument("--attack", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.attack:
        run_attacker(args.attack, args.port, args.seconds)
        return 0
    s, only = args.seconds, set(args.only or ("baseline", "burst", "drip", "drip1", "garbage", "lag"))
    if "baseline" in only:
        res = run_attack(None, min(s, 3.0), probes=_PROBES + (("json", True),))
        report("baseline: no attack", res)
        BASELINE.update((p.label, p.p99()) for p in res["probes"])
    if "burst" in only:
        report("burst 256 KiB + reset, 20 connections", run_attack("burst", s))
    if "drip" in only:
        report("slow drip: 254 connections, 1 byte/s, --max-connections 254",
               run_attack("drip", s + 2, ("--max-connections", "254"),
                          probes=(("tcp", True), ("json", True), ("tcp", False))))
    if "drip1" in only:
        report("slow drip: 254 connections from one address, 1 byte/s, default --max-per-peer",
               run_attack("drip1", s + 2, probes=(("tcp", True), ("json", True), ("tcp", False))))
    if "garbage" in only:
        report("garbage flood: TCP, JSON lines, UDP", run_attack("garbage", s))
    if "lag" in only:
        loop_lag("burst", s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
