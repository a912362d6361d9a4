"""Transport benchmark, side by side in one run:

0. The frame handler alone: µs per frame and message, the compiled fast path against the
   codec's reference path (both answer identically; ``tests/runtime/wire/test_fastpath.py``).
1. CAN round trip on python-can's virtual bus: the bridge (decode, table lookup, encode)
   against a bare echo responder running the same receive/send loop on the same kind of bus
   (target: the bridge adds at most 50 %). The answer cache is off in the primary rows
   and on in the rows that say so.
2. TCP: ``graspaff serve`` in its own process, pipelined queries per second and latency
   percentiles, against a bare asyncio echo server with the same framing, also in its own
   process.
3. Bus frames per answer for each message, and the query rate a 1 Mbit/s bus allows
   (~7 400 classic frames/s with worst-case bit stuffing).

Run: ``.venv/bin/python tests/bench/serve/bench_transport.py [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FRAMES_PER_SECOND_1MBIT = 7400


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


# --- 1. virtual-bus round trip -----------------------------------------------------------------

class EchoCore:
    """The peer: answers every frame in the request range with its own payload, no codec."""

    def __init__(self, base_id=0x600):
        from graspaff.runtime.transport.can_bridge import BridgeStats
        self.base_id, self.stats = base_id, BridgeStats()

    def handle_message(self, msg):
        # the same frame filter as BridgeCore, then the request's own bytes back
        off = msg.arbitration_id - self.base_id
        if (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd
                or not 0 <= off < 0x10):
            return []
        return [(msg.arbitration_id + 0x10, bytes(msg.data))]


class EchoCore3(EchoCore):
    """Peer for the PDA row: three frames back, like a PDA answer."""

    def handle_message(self, msg):
        return super().handle_message(msg) * 3


class _BusPair:
    """A responder serving on its own virtual channel, and a client bus on that channel."""

    def __init__(self, core, request, frames_back: int):
        import dataclasses

        import can

        from graspaff.runtime.transport.can_bridge import BridgeThread
        from graspaff.runtime.protocol.codec import Layout, encode_request
        ch = f"bench-{os.getpid()}-{time.monotonic_ns()}"
        self.sb, self.cb = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
        self.serving = BridgeThread(self.sb, core=core, poll_interval=0.05).start()
        lay = Layout.default()
        self.msgs = []
        for seq in range(256):  # seq increments, as a controller's does
            off, data = encode_request(dataclasses.replace(request, seq=seq), lay)
            self.msgs.append(can.Message(arbitration_id=0x600 + off, data=data, is_extended_id=False))
        self.frames_back, self.i, self.samples = frames_back, 0, []

    def ask(self, record: bool) -> None:
        msg = self.msgs[self.i % 256]
        self.i += 1
        t0 = time.perf_counter()
        self.cb.send(msg)
        for _ in range(self.frames_back):
            if self.cb.recv(timeout=2.0) is None:
                raise RuntimeError("no answer on the virtual bus")
        if record:
            self.samples.append(time.perf_counter() - t0)

    def close(self):
        self.serving.stop(5)
        self.sb.shutdown()
        self.cb.shutdown()


def bench_can(table, n: int) -> dict:
    """All responders run at once on their own channels; questions alternate between them,
    so load from the rest of the machine hits every row alike."""
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.transport.can_bridge import BridgeCore
    from graspaff.runtime.protocol.responder import Responder
    stab = P.StabilityRequest(seq=1, object_id=8, action=(0, 0))
    pda = P.PdaRequest(seq=2, object_id=8)

    def bridge(cache):
        return BridgeCore(Responder(table, cache_size=4096 if cache else 0))

    pairs = {"echo (peer)": _BusPair(EchoCore(), stab, 1),
             "bridge stability": _BusPair(bridge(False), stab, 1),
             "bridge stability, cache on": _BusPair(bridge(True), stab, 1),
             "echo, 3 frames back (peer)": _BusPair(EchoCore3(), pda, 3),
             "bridge PDA (3 frames)": _BusPair(bridge(False), pda, 3),
             "bridge PDA, cache on": _BusPair(bridge(True), pda, 3)}
    try:
        for i in range(n + 100):
            for p in pairs.values():
                p.ask(record=i >= 100)   # the first 100 rounds warm up
    finally:
        for p in pairs.values():
            p.close()
    rows = {k: p.samples for k, p in pairs.items()}
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"\n[1] CAN round trip on the virtual bus, {n} questions per row, interleaved (µs); "
          f"answer cache off unless named")
    print(f"    {'responder':<28} {'median':>8} {'p90':>8} {'p99':>8}")
    for k, xs in rows.items():
        print(f"    {k:<28} {med[k] * 1e6:8.0f} {_pct(xs, .9) * 1e6:8.0f} {_pct(xs, .99) * 1e6:8.0f}")
    out = {"stability": med["bridge stability"] / med["echo (peer)"],
           "stability_cache": med["bridge stability, cache on"] / med["echo (peer)"],
           "pda": med["bridge PDA (3 frames)"] / med["echo, 3 frames back (peer)"],
           "pda_cache": med["bridge PDA, cache on"] / med["echo, 3 frames back (peer)"]}
    print(f"    bridge / echo (median), target <= 1.50: stability {out['stability']:.2f} "
          f"(cache on: {out['stability_cache']:.2f}); PDA {out['pda']:.2f} "
          f"(cache on: {out['pda_cache']:.2f})")

    def paired(row, peer):  # median of per-round ratios: a busy phase slows both alike
        return statistics.median(b / e for b, e in zip(rows[row], rows[peer]))
    out["stability_paired"] = paired("bridge stability", "echo (peer)")
    out["pda_paired"] = paired("bridge PDA (3 frames)", "echo, 3 frames back (peer)")
    print(f"    bridge / echo, median of per-round ratios: stability {out['stability_paired']:.2f} "
          f"(cache on: {paired('bridge stability, cache on', 'echo (peer)'):.2f}); PDA "
          f"{out['pda_paired']:.2f} (cache on: {paired('bridge PDA, cache on', 'echo, 3 frames back (peer)'):.2f})")
    return out


# --- 0. the frame handler alone ----------------------------------------------------------------

def bench_handler(table, n: int) -> dict:
    """µs per ``BridgeCore.handle_frame`` in a tight loop, per message: the compiled fast path
    (the default, answer cache off) against the codec's reference path (``fast_path=False``),
    measured in the same run; best of 5 repeats (the minimum is the least disturbed)."""
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.transport.can_bridge import BridgeCore
    from graspaff.runtime.protocol.responder import Responder
    lay = P.Layout.default()
    frames = {
        "STABILITY, catalog id": P.encode_request(P.StabilityRequest(seq=1, object_id=8, action=(0, 0)), lay),
        "STABILITY, features": P.encode_request(
            P.StabilityRequest(seq=1, network=1, features=(1, 0, None, 2, 1), action=(0, None)), lay),
        "PDA (3 frames)": P.encode_request(P.PdaRequest(seq=2, object_id=8), lay),
        "PEA": P.encode_request(P.PeaRequest(seq=2, object_id=8), lay),
        "BEST": P.encode_request(P.BestActionRequest(seq=2, object_id=8), lay),
        "INFO": P.encode_request(P.InfoRequest(seq=2), lay),
        "ANNOUNCE": P.encode_request(P.Announce(seq=2, object_id=8, action=(1, 1)), lay),
        "error: code out of range": (P.STABILITY, bytes([1, 0xFF, 0xFF, 0xFE, 0xFF, 0xFF, 0x0F, 0])),
        "error: unknown network": (P.STABILITY, bytes([1, 0xEE, 8, 0xFF, 0xFF, 0x0F, 0, 0])),
        "error: bad length": (P.STABILITY, bytes([1, 2, 3])),
    }
    cores = {"fast": BridgeCore(Responder(table, cache_size=0)),
             "codec": BridgeCore(Responder(table, cache_size=0, fast_path=False))}
    res = {}
    print(f"\n[0] BridgeCore.handle_frame, µs per frame (best of 5 x {n}), answer cache off")
    print(f"    {'message':<26} {'fast path':>10} {'codec path':>11} {'ratio':>6}")
    for name, (off, data) in frames.items():
        t = {}
        for which, core in cores.items():
            h, cid = core.handle_frame, 0x600 + off
            best = float("inf")
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(n):
                    h(cid, data)
                best = min(best, (time.perf_counter() - t0) / n)
            t[which] = best * 1e6
        res[name] = t
        print(f"    {name:<26} {t['fast']:10.2f} {t['codec']:11.2f} {t['fast'] / t['codec']:6.2f}")
    return res


# --- 2. TCP --------------------------------------------------------------------------------------

def _echo_server_main(port_file: str) -> None:
    """Peer for the TCP benchmark: same framing, answers each frame with itself."""
    from graspaff.runtime.protocol.codec import StreamDecoder, stream_frame

    class Echo(asyncio.Protocol):
        def connection_made(self, t):
            self.t, self.dec = t, StreamDecoder()

        def data_received(self, data):
            self.dec.push(data)
            out = []
            while (f := self.dec.next()) is not None:
                out.append(stream_frame((f[0] or 0) + 0x10, f[1]))
            self.t.write(b"".join(out))

    async def main():
        srv = await asyncio.get_running_loop().create_server(Echo, "127.0.0.1", 0)
        Path(port_file).write_text(str(srv.sockets[0].getsockname()[1]))
        await asyncio.sleep(3600)

    asyncio.run(main())


def _tcp_load(port: int, seconds: float, window: int, frames_per_answer: int, request) -> dict:
    """``window`` requests per write; latency = until the last answer of the batch arrived
    (exact per request at window 1, the worst request of its batch otherwise)."""
    import socket

    from graspaff.runtime.protocol.codec import Layout, StreamDecoder, encode_request, stream_frame
    off, data = encode_request(request, Layout.default())
    batch = stream_frame(off, data) * window
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    dec = StreamDecoder()
    lat, n = [], 0
    t_start = time.perf_counter()
    t_end = t_start + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        sock.sendall(batch)
        got = 0
        while got < window * frames_per_answer:
            got += len(dec.feed(sock.recv(65536)))
        lat.append(time.perf_counter() - t0)
        n += window
    elapsed = time.perf_counter() - t_start
    sock.close()
    return {"qps": n / elapsed, "p50": _pct(lat, .5), "p99": _pct(lat, .99), "n": n}


def bench_tcp(table_path: str, seconds: float) -> dict:
    from graspaff.runtime.protocol import codec as P
    procs = []
    try:
        serve = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--table", table_path,
                                  "--tcp", "127.0.0.1:0", "--log-level", "WARNING", "--duration", "600"],
                                 stdout=subprocess.PIPE, text=True)
        procs.append(serve)
        port = int(re.search(r"tcp [\d.]+:(\d+)", serve.stdout.readline()).group(1))
        pf = tempfile.NamedTemporaryFile(delete=False, suffix=".port").name
        echo = subprocess.Popen([sys.executable, __file__, "--echo-server", pf])
        procs.append(echo)
        for _ in range(200):
            if Path(pf).read_text().strip():
                break
            time.sleep(0.05)
        eport = int(Path(pf).read_text())
        os.unlink(pf)
        stab = P.StabilityRequest(seq=1, object_id=8, action=(0, 0))
        pda = P.PdaRequest(seq=1, object_id=8)
        print(f"\n[2] TCP on loopback, one client, {seconds:.0f} s per row")
        print(f"    {'server':<12} {'question':<10} {'window':>6} {'answers/s':>10} {'p50 µs':>8} {'p99 µs':>8}")
        res = {}
        for name, port_, fpa in (("echo", eport, 1), ("graspaff", port, 1)):
            for window in (1, 64):
                r = _tcp_load(port_, seconds, window, fpa, stab)
                res[(name, window)] = r
                print(f"    {name:<12} {'stability':<10} {window:>6} {r['qps']:10,.0f} {r['p50'] * 1e6:8.0f} "
                      f"{r['p99'] * 1e6:8.0f}")
        r = _tcp_load(port, seconds, 64, 3, pda)
        print(f"    {'graspaff':<12} {'PDA':<10} {64:>6} {r['qps']:10,.0f} {r['p50'] * 1e6:8.0f} {r['p99'] * 1e6:8.0f}")
        for w in (1, 64):
            print(f"    graspaff / echo answers/s at window {w}: "
                  f"{res[('graspaff', w)]['qps'] / res[('echo', w)]['qps']:.2f}")
        return res
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)


# --- 3. bus budget --------------------------------------------------------------------------------

def bus_budget() -> None:
    from graspaff.runtime.transport.client import frames_expected
    from graspaff.runtime.protocol.codec import Layout, message_specs
    from graspaff.runtime.protocol import codec as P
    lay = Layout.default()
    specs = message_specs(lay)
    examples = {P.STABILITY: P.StabilityRequest(seq=0, object_id=0, action=(0, 0)),
                P.PDA: P.PdaRequest(seq=0, object_id=0), P.PEA: P.PeaRequest(seq=0, object_id=0),
                P.BEST: P.BestActionRequest(seq=0, object_id=0), P.INFO: P.InfoRequest(seq=0),
                P.ANNOUNCE: P.Announce(seq=0, object_id=0, action=(0, 0))}
    print(f"\n[3] bus frames per answer; 1 Mbit/s carries ~{FRAMES_PER_SECOND_1MBIT} classic frames/s "
          f"(worst-case stuffing)")
    print(f"    {'message':<16} {'frames':>6} {'queries/s at 100 % bus':>24} {'at 30 % bus':>12}")
    for off, req in examples.items():
        n = 1 + frames_expected(req, lay)
        print(f"    {specs[off].name:<16} {n:>6} {FRAMES_PER_SECOND_1MBIT / n:>24,.0f} "
              f"{0.3 * FRAMES_PER_SECOND_1MBIT / n:>12,.0f}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--echo-server", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo_server:
        _echo_server_main(args.echo_server)
        return 0
    from graspaff.runtime.table.lookup import default_table_path, load_table
    path = str(default_table_path())
    table = load_table(path)
    print(f"table {path}: {table}")
    bench_handler(table, 2000 if args.quick else 20000)
    bench_can(table, 500 if args.quick else 3000)
    bench_tcp(path, 1.0 if args.quick else 3.0)
    bus_budget()
    return 0


if __name__ == "__main__":
    sys.exit(main())
