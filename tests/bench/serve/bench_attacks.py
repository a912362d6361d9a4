"""The socket server under hostile clients, on loopback: what a well-behaved client sees.

``graspaff serve`` runs in its own process (TCP + UDP on 127.0.0.1), each attacker in
another process, and the well-behaved probes in this one. Every attack is bounded in time
(``--seconds``) and in sockets (at most 320 at once), and only loopback is used. The
attackers run at ``--nice 10`` by default: on loopback they share the machine's CPUs with
the server and the probes, which over a network they would not, and the figures are meant
to show what the *server* does under each attack; ``--nice 0`` lets them compete.

Attacks (issue 23), each against a fresh server:

* **control**: no attack, the same probes, in the same run (the scale for the others).
* **blank**: 20 connections (127.0.0.2) each send one valid JSON line, then newlines as
  fast as the server takes them.
* **udp-flood**: valid stability datagrams from one source (127.0.0.2) at the highest rate
  one process can send.
* **spoof**: refused datagrams at 2 000/s from the probes' own address (127.0.0.1) on 64
  other ports — what a spoofer forging the victim's address can do.
* **drip8**: 256 "smart" slow-drip connections from 8 addresses (127.0.0.2 .. 9), each
  completing one valid frame every 2 s, a byte every 0.2 s (5 B/s), reading its answers and
  reconnecting when dropped.
* **drip-self**: the same 256 from the probes' own address (127.0.0.1; the per-peer limit
  is shared with the good client).
* **conn-flood**: connections as fast as 4 threads of one process can open them, from 8
  addresses (127.0.0.2 .. 9), each held until 64 newer ones of its thread exist.

Probes (this process), each answer checked against the table: a binary TCP client on a kept
connection and a UDP client, both asking one question at a time (2 ms apart); and new
clients, a new TCP connection per question every 40 ms: connect time, and "served" = an
answer within 1 s. A question unanswered after 1 s counts as lost. The server's CPU use
(user + system, from /proc) is shown too: an attack that keeps the server busy shows there.

Reported per attack over ``--runs`` runs: the good clients' p50 / p99 and % answered, new
clients' connect p99 and % served, server log lines per 10 s (all lines the server logged
during the run, which is shorter than 10 s, so this bounds every 10 s window in it), and
the shutdown time (SIGINT during the attack to process exit) — the worst run and the spread
(min..max). Targets: p99 < 50 ms and >= 99 % answered; new clients >= 99 % with connect p99
< 100 ms; <= 8 log lines / 10 s; shutdown < 200 ms.

Run: ``.venv/bin/python tests/bench/serve/bench_attacks.py [--seconds 6] [--runs 3] [--only blank]``.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
ATTACKS = ("blank", "udp-flood", "spoof", "drip8", "drip-self", "conn-flood")
SETTLE = 0.5   # seconds the attack runs before the probes start


def _free_port() -> int:
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:  # UDP on the same port
                u.bind(("127.0.0.1", port))
            return port
        except OSError:
            continue
    raise SystemExit("no free port")


def _layout():
    from graspaff.runtime.protocol import codec as P
    return P, P.Layout.default()


def _stability(k: int) -> tuple[int, bytes]:
    P, L = _layout()
    return P.encode_request(P.StabilityRequest(seq=k % 256, object_id=k % len(L.catalog),
                                               action=L.action_codes(k % L.n_actions)), L)


# --- the attackers (each in a child process: bench_attacks.py --attack KIND) ------------------

def attack_blank(port: int, end: float, sent: list) -> None:
    newlines = b"\n" * 65536

    def one():
        while time.monotonic() < end:
            try:
                s = socket.socket()
                s.bind(("127.0.0.2", 0))
                s.settimeout(1)
                s.connect(("127.0.0.1", port))
                threading.Thread(target=_drain, args=(s, end), daemon=True).start()
                s.sendall(b'{"q":"info"}\n')
                while time.monotonic() < end:
                    s.sendall(newlines)
                    sent.append(len(newlines))
            except OSError:
                time.sleep(0.01)
            finally:
                s.close()
    _threads(one, 20)


def attack_udp_flood(port: int, end: float, sent: list) -> None:
    off, payload = _stability(8)
    d = bytes((off,)) + payload
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    u.bind(("127.0.0.2", 0))
    u.setblocking(False)
    threading.Thread(target=_drain_udp, args=(u, end), daemon=True).start()
    n, send, dst, t0 = 0, u.sendto, ("127.0.0.1", port), time.monotonic()
    while time.monotonic() < end:
        for _ in range(256):
            try:
                send(d, dst)
                n += 1
            except BlockingIOError:
                break
            except OSError:
                pass
    sent.append(n * len(d))
    print(json.dumps({"datagrams_per_s": n / max(1e-9, time.monotonic() - t0)}), file=sys.stderr)


def attack_spoof(port: int, end: float, sent: list) -> None:
    socks = []
    for _ in range(64):   # the victim's address, other ports
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.bind(("127.0.0.1", 0))
        u.setblocking(False)
        socks.append(u)
    d, dst, k = b"\x07garbage!", ("127.0.0.1", port), 0
    t0 = time.monotonic()
    while time.monotonic() < end:
        due = int((time.monotonic() - t0) * 2000)   # 2 000 datagrams per second
        while k < due:
            try:
                socks[k % 64].sendto(d, dst)
                sent.append(len(d))
            except OSError:
                pass
            k += 1
        for u in socks[:4]:   # drain some answers so our buffers do not matter
            try:
                while u.recv(2048):
                    pass
            except OSError:
                pass
        time.sleep(0.002)
    for u in socks:
        u.close()


def attack_drip(port: int, end: float, sent: list, addresses: list[str]) -> None:
    """256 connections, each sending a valid 10-byte frame a byte every 0.2 s (a frame
    every 2 s, within the 2 s frame deadline), reading answers, reconnecting when dropped
    (at its next frame: a connection cycle every 2 s at most)."""
    frames = [b"".join((bytes((1 + len(p), o)), p)) for o, p in (_stability(k) for k in range(256))]
    sel = selectors.DefaultSelector()
    conns: list[dict] = [{"sock": None, "pos": 0, "k": k, "addr": addresses[k % len(addresses)]}
                         for k in range(256)]

    def connect(c):
        s = socket.socket()
        s.setblocking(False)
        s.bind((c["addr"], 0))
        try:
            s.connect(("127.0.0.1", port))
        except BlockingIOError:
            pass
        c["sock"], c["pos"] = s, 0
        sel.register(s, selectors.EVENT_READ, c)

    def drop(c):
        try:
            sel.unregister(c["sock"])
        except (KeyError, ValueError):
            pass
        c["sock"].close()
        c["sock"] = None
    tick = 0
    while time.monotonic() < end:
        t0 = time.monotonic()
        for c in conns:
            if c["sock"] is None:
                if (tick - c["k"]) % 10 == 0:   # reconnect at its next frame
                    connect(c)
                continue
            f = frames[c["k"]]
            try:
                c["sock"].send(f[c["pos"]:c["pos"] + 1])
                sent.append(1)
                c["pos"] = (c["pos"] + 1) % len(f)
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                drop(c)
        for key, _ in sel.select(0):
            c = key.data
            try:
                if not c["sock"].recv(65536):
                    drop(c)
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                drop(c)
        tick += 1
        time.sleep(max(0.0, 0.2 - (time.monotonic() - t0)))
    for c in conns:
        if c["sock"] is not None:
            c["sock"].close()


def attack_conn_flood(port: int, end: float, sent: list) -> None:
    def one(t):
        held: list[socket.socket] = []
        k = 0
        while time.monotonic() < end:
            s = socket.socket()
            try:
                s.bind((f"127.0.0.{2 + (k + t) % 8}", 0))
                s.settimeout(1)
                s.connect(("127.0.0.1", port))
                sent.append(1)
                held.append(s)
            except OSError:
                s.close()
            k += 1
            while len(held) > 64:
                held.pop(0).close()
        for s in held:
            s.close()
    _threads(one, 4, with_index=True)


def _threads(fn, n, with_index=False):
    ts = [threading.Thread(target=fn, args=((k,) if with_index else ())) for k in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


def _drain(s: socket.socket, end: float) -> None:
    try:
        while time.monotonic() < end and s.recv(65536):
            pass
    except OSError:
        pass


def _drain_udp(u: socket.socket, end: float) -> None:
    while time.monotonic() < end:
        try:
            u.recv(2048)
        except BlockingIOError:
            time.sleep(0.001)
        except OSError:
            return


def run_attacker(kind: str, port: int, seconds: float) -> None:
    sent: list = []
    end = time.monotonic() + seconds
    fn = {"blank": attack_blank, "udp-flood": attack_udp_flood, "spoof": attack_spoof,
          "conn-flood": attack_conn_flood,
          "drip8": lambda p, e, s: attack_drip(p, e, s, [f"127.0.0.{k}" for k in range(2, 10)]),
          "drip-self": lambda p, e, s: attack_drip(p, e, s, ["127.0.0.1"])}[kind]
    fn(port, end, sent)
    print(json.dumps({"bytes": sum(sent), "units": len(sent)}), flush=True)


# --- the probes (this process) ----------------------------------------------------------------

class Probe:
    """Asks one question at a time until ``until``; latencies and outcomes."""

    def __init__(self, port: int, kind: str):
        from graspaff.runtime.table.lookup import load_table
        self.P, self.L = _layout()
        self.table = load_table(ROOT / "tables" / "grasp.msgpack")
        self.port, self.kind = port, kind
        self.lat: list[float] = []       # question to answer (answered ones)
        self.connect: list[float] = []   # new clients: connect() time
        self.ok = self.failed = 0

    def _question(self, k: int):
        name, _ = self.L.catalog[k % len(self.L.catalog)]
        a = k % self.L.n_actions
        req = self.P.StabilityRequest(seq=0, object_id=self.L.catalog_id(name), action=self.L.action_codes(a))
        return req, tuple(self.table.stability(name, a).raw)

    def run(self, until: float) -> None:
        from graspaff.runtime.transport.client import TcpClient, UdpClient
        client, k = None, 0
        while time.monotonic() < until:
            req, want = self._question(k)
            k += 1
            good = False
            try:
                if self.kind == "new":
                    t0 = time.perf_counter()
                    s = socket.create_connection(("127.0.0.1", self.port), timeout=1.0)
                    self.connect.append(time.perf_counter() - t0)
                    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    with s:
                        t1 = time.perf_counter()
                        off, payload = self.P.encode_request(req, self.L)
                        s.sendall(self.P.stream_frame(off, payload))
                        buf = b""
                        while len(buf) < 10:
                            chunk = s.recv(64)
                            if not chunk:
                                raise OSError("closed")
                            buf += chunk
                    got = self.P.decode_response(buf[1], buf[2:10], self.L).probs
                    dt = time.perf_counter() - t1
                else:
                    if client is None:
                        client = (TcpClient("127.0.0.1", self.port, self.L, timeout=1.0) if self.kind == "tcp"
                                  else UdpClient("127.0.0.1", self.port, self.L, timeout=1.0, retries=0))
                        client.verify_schema()
                    t1 = time.perf_counter()
                    got = client.ask(req).responses[0].probs
                    dt = time.perf_counter() - t1
                good = tuple(got) == want
            except (OSError, AttributeError, TimeoutError, ValueError):
                if client is not None:
                    client.close()
                client = None
            if good:
                self.ok += 1
                self.lat.append(dt)
            else:
                self.failed += 1
            time.sleep(0.002 if self.kind != "new" else 0.04)
        if client is not None:
            client.close()

    def figures(self) -> dict:
        def pct(xs, q):
            xs = sorted(xs)
            return xs[min(len(xs) - 1, int(q * len(xs)))] * 1e3 if xs else float("nan")
        n = self.ok + self.failed
        out = {"n": n, "ok": 100.0 * self.ok / max(n, 1), "p50": pct(self.lat, 0.5),
               "p99": pct(self.lat, 0.99)}
        if self.kind == "new":
            out["connect_p99"] = pct(self.connect, 0.99)
        return out


# --- orchestration ----------------------------------------------------------------------------

class Server:
    def __init__(self, port: int):
        self.logpath = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-attacks-{os.getpid()}-{port}.log"
        self.log = open(self.logpath, "w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "graspaff", "serve", "--tcp", f"127.0.0.1:{port}", "--udp",
             f"127.0.0.1:{port}", "--reload-interval", "0"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=self.log, text=True,
            # Ctrl-C as a terminal sends it, also when this bench runs as a background job
            # (which inherits SIGINT ignored, and serve keeps an ignored SIGINT ignored)
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        line = self.proc.stdout.readline()
        if "listening" not in line:
            raise SystemExit(f"server did not start: {line!r}")
        threading.Thread(target=self.proc.stdout.read, daemon=True).start()

    def client_lines(self) -> list[str]:
        """What the server logged about clients (and anything asyncio or a traceback said):
        everything but the start-up and shutdown lines."""
        if not self.log.closed:
            self.log.flush()
        return [x for x in self.logpath.read_text().splitlines()
                if (" graspaff.server: " in x and " server on " not in x)
                or " asyncio: " in x or "Traceback" in x]

    def cpu(self) -> float:
        """The server process's CPU seconds so far (user + system)."""
        try:
            f = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return float("nan")

    def stop(self) -> tuple[float, int]:
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            rc = self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        dt = time.monotonic() - t0
        self.log.close()
        return dt, rc


NICE = [10]


def run_once(kind: str | None, seconds: float) -> dict:
    port = _free_port()
    srv = Server(port)
    att = None
    t_start = time.monotonic()
    if kind is not None:
        att = subprocess.Popen([sys.executable, __file__, "--attack", kind, "--port", str(port),
                                "--seconds", str(seconds + 1.0), "--nice", str(NICE[0])], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(SETTLE + (1.5 if kind.startswith("drip") else 0))   # let it take hold
    until = time.monotonic() + seconds
    cpu0, t0 = srv.cpu(), time.monotonic()
    probes = [Probe(port, k) for k in ("tcp", "udp", "new")]
    threads = [threading.Thread(target=p.run, args=(until,)) for p in probes]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    span = time.monotonic() - t_start
    cpu = (srv.cpu() - cpu0) / (time.monotonic() - t0)
    shutdown, rc = srv.stop()          # during the attack
    lines_after = srv.client_lines()   # with what the shutdown flushed
    srv.logpath.unlink()
    sent = {}
    if att is not None:
        out, err = att.communicate(timeout=seconds + 30)
        sent = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        for x in err.splitlines():
            if x.startswith("{"):
                sent.update(json.loads(x))
    f = {p.kind: p.figures() for p in probes}
    return {"tcp": f["tcp"], "udp": f["udp"], "new": f["new"], "sent": sent,
            "lines_per_10s": len(lines_after) * 10.0 / max(span, 10.0), "lines": len(lines_after),
            "log_sample": lines_after[:3], "shutdown": shutdown * 1e3, "rc": rc, "cpu": 100 * cpu}


def _spread(xs, worst=max):
    xs = [x for x in xs if x == x]
    if not xs:
        return "n/a"
    return f"{worst(xs):7.2f} ({min(xs):.2f}..{max(xs):.2f})"


def report(title: str, runs: list[dict]) -> bool:
    print(f"\n== {title}  ({len(runs)} runs; worst (min..max))")
    ok = True
    for probe, label in (("tcp", "good TCP client "), ("udp", "good UDP client ")):
        p99 = [r[probe]["p99"] for r in runs]
        ans = [r[probe]["ok"] for r in runs]
        good = max(p99) < 50 and min(ans) >= 99
        ok &= good
        print(f"   {label} p50 {_spread([r[probe]['p50'] for r in runs])} ms  p99 {_spread(p99)} ms  "
              f"answered {_spread(ans, min)} %  n={min(r[probe]['n'] for r in runs)}  {'ok' if good else 'MISSED'}")
    cp, sv = [r["new"]["connect_p99"] for r in runs], [r["new"]["ok"] for r in runs]
    good = max(cp) < 100 and min(sv) >= 99
    ok &= good
    print(f"   new clients      connect p99 {_spread(cp)} ms  served {_spread(sv, min)} %  "
          f"answer p99 {_spread([r['new']['p99'] for r in runs])} ms  {'ok' if good else 'MISSED'}")
    lines, shut = [r["lines_per_10s"] for r in runs], [r["shutdown"] for r in runs]
    good = max(lines) <= 8 and max(shut) < 200 and all(r["rc"] == 130 for r in runs)
    ok &= good
    print(f"   log lines / 10 s {_spread(lines)}   shutdown {_spread(shut)} ms  exit "
          f"{sorted({r['rc'] for r in runs})}  {'ok' if good else 'MISSED'}")
    print(f"   server CPU       {_spread([r['cpu'] for r in runs])} % of one core")
    def met(r):
        return (all(r[k]["p99"] < 50 and r[k]["ok"] >= 99 for k in ("tcp", "udp"))
                and r["new"]["connect_p99"] < 100 and r["new"]["ok"] >= 99
                and r["lines_per_10s"] <= 8 and r["shutdown"] < 200 and r["rc"] == 130)
    print(f"   runs meeting every target: {sum(met(r) for r in runs)} of {len(runs)}")
    sent = runs[-1]["sent"]
    if sent:
        extra = (f", {sent['datagrams_per_s']:.0f} datagrams/s" if "datagrams_per_s" in sent else "")
        print(f"   attacker (last run): {sent.get('bytes', 0) / 2**20:.2f} MiB, "
              f"{sent.get('units', 0)} sends{extra}")
    for x in runs[-1]["log_sample"]:
        print("   log: " + x[:160])
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="probing time per run (< 10)")
    ap.add_argument("--runs", type=int, default=3, help="runs per attack")
    ap.add_argument("--only", choices=ATTACKS, action="append", help="only these attacks (repeatable)")
    ap.add_argument("--nice", type=int, default=10,
                    help="niceness of the attacker processes (default 10: on loopback they share "
                         "the CPUs with the server and the probes, as they would not over a network; "
                         "0 to let them compete)")
    ap.add_argument("--attack", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.attack:
        os.nice(args.nice)
        run_attacker(args.attack, args.port, args.seconds)
        return 0
    NICE[0] = args.nice
    sys.setswitchinterval(0.0005)   # three probe threads: do not let one wait 5 ms for the GIL
    seconds = min(args.seconds, 7.0)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    ok = report("control: no attack", [run_once(None, seconds) for _ in range(args.runs)])
    for kind in args.only or ATTACKS:
        ok &= report(kind, [run_once(kind, seconds) for _ in range(args.runs)])
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}; all targets {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
