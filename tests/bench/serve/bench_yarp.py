"""YARP benchmark (issue 34), side by side in one run, against one ``graspaff serve`` process
that serves the bundled table over both transports (``--tcp`` and ``--yarp``):

1. Round trip, one question at a time: a YARP RPC client over the tcp carrier
   (graspaff's ``YarpRpcClient``, what a C++ RpcClient does on the wire) against the TCP
   frame transport's ``TcpClient``; median and p99 per question, and the ratio (target:
   within 3×).
2. Hostile input on the RPC port while a well-behaved YARP client asks one question every
   2 ms: the well-behaved client's worst and p99 round trip under each attack (garbage
   connections, Bottles cut mid-way, a 10 MB Bottle, deep nesting, resets, unknown
   commands), against the 100 ms bound.

Needs the real ``yarpserver`` (tests/support/yarp/build_yarp.sh). Run under ``nice``:
``nice -n 10 .venv/bin/python tests/bench/serve/bench_yarp.py [--quick]``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "support" / "yarp"))

from yarp_peer import YarpWorld, yarp_tools  # noqa: E402

from graspaff.runtime.protocol import codec as P  # noqa: E402
from graspaff.runtime.transport.client import TcpClient  # noqa: E402
from graspaff.runtime.transport.yarp import bottle as B  # noqa: E402
from graspaff.runtime.transport.yarp.carriers import tcp_header, yarp_number  # noqa: E402
from graspaff.runtime.transport.yarp.client import YarpRpcClient  # noqa: E402

I32 = struct.Struct("<i")


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def _serve(world: YarpWorld):
    proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--tcp", "127.0.0.1:0",
                             "--yarp", "/gbench", "--log-level", "WARNING"],
                            env=world.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    tcp = yarp = None
    while tcp is None or yarp is None:
        line = proc.stdout.readline()
        if not line:
            raise SystemExit(f"serve stopped: {proc.stderr.read()[-400:]}")
        if line.startswith("listening: tcp "):
            host, port = line.split()[2].rsplit(":", 1)
            tcp = (host, int(port))
        if line.startswith("yarp: "):
            part = line.split("/gbench/rpc ", 1)[1].split(",", 1)[0]
            host, port = part.rsplit(":", 1)
            yarp = (host, int(port))
    return proc, tcp, yarp


QUESTIONS = {
    "stability": (P.StabilityRequest(seq=0, object_id=8, action=(0, 0)),
                  ["stability", "dvd", "large-power", "rotate"]),
    "pda": (P.PdaRequest(seq=0, object_id=5), ["pda", "cube"]),
    "best (features, unknowns)": (P.BestActionRequest(seq=0, features=(2, 0, None, 0, None)),
                                  ["best", ["short-narrow", "short", "?", "smooth", "?"]]),
    "info": (P.InfoRequest(seq=0), ["info"]),
}


def round_trips(tcp, yarp, n: int) -> None:
    print(f"\n1. round trip, one question at a time ({n} each, after 200 warm-up; µs)")
    print(f"{'question':28s} {'TCP frames p50':>15s} {'p99':>7s} {'YARP tcp p50':>13s} "
          f"{'p99':>7s} {'ratio p50':>10s}")
    layout = P.Layout.default()
    ratios = []
    with TcpClient(*tcp, layout, check_schema=False) as tc, YarpRpcClient(*yarp) as yc:
        for name, (req, bottle) in QUESTIONS.items():
            t_tcp, t_yarp = [], []
            for k in range(n + 200):          # interleaved: both see the same machine load
                t0 = time.perf_counter()
                tc.ask(req)
                t1 = time.perf_counter()
                reply = yc.ask(bottle)
                t2 = time.perf_counter()
                if k >= 200:
                    t_tcp.append(t1 - t0)
                    t_yarp.append(t2 - t1)
            assert reply[0] == B.Vocab("ok"), reply
            r = statistics.median(t_yarp) / statistics.median(t_tcp)
            ratios.append(r)
            print(f"{name:28s} {statistics.median(t_tcp) * 1e6:15.0f} {_pct(t_tcp, .99) * 1e6:7.0f} "
                  f"{statistics.median(t_yarp) * 1e6:13.0f} {_pct(t_yarp, .99) * 1e6:7.0f} {r:10.2f}")
    print(f"YARP / TCP frames, median round trip: worst {max(ratios):.2f}x, best "
          f"{min(ratios):.2f}x (target: within 3x)")


def _message(payload: bytes, key: bytes = b"d") -> bytes:
    body = I32.pack(0) + b"~" + key + b"\x00\x01" + payload
    return yarp_number(10) + bytes((1, 1)) + b"\xff" * 8 + I32.pack(len(body)) + I32.pack(0) + body


def _hello(addr):
    s = socket.create_connection(addr, timeout=5)
    name = b"/attacker\0"
    s.sendall(tcp_header(True) + I32.pack(len(name)) + name)
    s.recv(8)
    return s


def _attack(kind: str, addr, seconds: float) -> None:
    """One attacker process (not a thread: the well-behaved client's timings must not
    include this process's own work under the GIL)."""
    deep = I32.pack(B.LIST) + I32.pack(1) + (I32.pack(B.LIST) + I32.pack(1)) * 200 + I32.pack(1) + I32.pack(0)
    huge = _message(B.encode(["x" * (10 << 20)]))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            if kind == "garbage connections":
                with socket.create_connection(addr, timeout=5) as s:
                    s.sendall(bytes(range(256)) * 4)
                    s.recv(4096)
            elif kind == "Bottles cut mid-way":
                s = _hello(addr)
                s.sendall(_message(B.encode(["pda", "cube"]))[:-5])
                time.sleep(0.02)      # left open: closed at the frame deadline
            elif kind == "10 MB Bottles":
                s = _hello(addr)
                try:
                    s.sendall(huge)
                except OSError:
                    pass
                s.close()
            elif kind == "deep nesting":
                s = _hello(addr)
                for _ in range(50):
                    s.sendall(_message(deep))
                    s.recv(65536)
                s.close()
            elif kind == "resets":
                s = _hello(addr)
                s.sendall(_message(B.encode(["pda", "cube"]))[:30])
                s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                s.close()
            elif kind == "unknown commands":
                with YarpRpcClient(*addr) as c:
                    for _ in range(200):
                        c.ask(["frobnicate", list(range(100))])
        except OSError:
            pass


def hostile(yarp, seconds: float) -> None:
    print(f"\n2. a well-behaved YARP client (one question every 2 ms) during each attack "
          f"({seconds:g} s each; ms)")
    print(f"{'attack':24s} {'questions':>10s} {'p50':>7s} {'p99':>7s} {'worst':>7s}  bound 100 ms")
    for kind in ("none", "garbage connections", "Bottles cut mid-way", "10 MB Bottles",
                 "deep nesting", "resets", "unknown commands"):
        threads = [] if kind == "none" else [
            multiprocessing.Process(target=_attack, args=(kind, yarp, seconds + 0.5), daemon=True)
            for _ in range(2)]
        times = []
        question = ["stability", "dvd", "large-power", "rotate"]
        # connected and asking before the attack starts, as a robot's RpcClient is (a client
        # that asks keeps its slot: server.py's eviction of the least useful connection);
        # after the last attack's connection flood this address's connect rate (shared
        # with the attacker: one host) needs a moment to refill
        time.sleep(1.5)
        with YarpRpcClient(*yarp) as c:
            for _ in range(20):
                c.ask(question)
                time.sleep(0.002)
            for t in threads:
                t.start()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                t0 = time.perf_counter()
                reply = c.ask(question)
                times.append(time.perf_counter() - t0)
                assert reply[0] == B.Vocab("ok")
                time.sleep(0.002)
        for t in threads:
            t.join(10)
            if t.is_alive():
                t.terminate()
        worst = max(times) * 1e3
        print(f"{kind:24s} {len(times):10d} {statistics.median(times) * 1e3:7.2f} "
              f"{_pct(times, .99) * 1e3:7.2f} {worst:7.2f}  {'ok' if worst <= 100 else 'OVER'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    if yarp_tools() is None:
        print("bench_yarp: the real YARP is not built (bash tests/support/yarp/build_yarp.sh)")
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        world = YarpWorld(Path(tmp)).start()
        proc = None
        try:
            proc, tcp, yarp = _serve(world)
            round_trips(tcp, yarp, 500 if args.quick else 3000)
            hostile(yarp, 1.0 if args.quick else 4.0)
        finally:
            if proc is not None:
                proc.terminate()
                proc.wait(20)
            world.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
