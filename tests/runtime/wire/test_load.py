"""Load: 200 concurrent TCP clients against ``graspaff serve`` in its own process.

Every client pipelines batches of mixed questions for a bounded time; every answer is
checked against the runtime's in-process answers, no client may see an error, and the
server's resident memory after warm-up must stay within a bound while the load runs.
"""

from __future__ import annotations

import asyncio
import dataclasses
import random
import re
import subprocess
import sys
import time

import pytest

psutil = pytest.importorskip("psutil")

from graspaff.runtime.protocol import codec as P  # noqa: E402
from graspaff.runtime.protocol.codec import Layout  # noqa: E402

from proto_support import synthetic_table, write_synthetic_table  # noqa: E402

L = Layout.default()
CLIENTS = 200
SECONDS = 6.0
BATCH = 8
RSS_GROWTH_BOUND = 24 << 20   # bytes the server may grow by after warm-up


def _questions(table):
    """(request, check(responses)) pairs covering every message type, from the table."""
    out = []
    for name, _ in L.catalog:
        oid = L.catalog_id(name)
        o_ext = table.object_index(name)
        for a in range(L.n_actions):
            want = table.stability(name, a).raw
            out.append((P.StabilityRequest(seq=0, object_id=oid, action=L.action_codes(a)),
                        lambda rs, w=want: rs[0].probs == w))
        want = table.pda_raw(o_ext, 0)
        out.append((P.PdaRequest(seq=0, object_id=oid, network=0),
                    lambda rs, w=want: tuple(v for f in rs for v in f.values) == w))
        act, _ = table.pea(name)
        out.append((P.PeaRequest(seq=0, object_id=oid), lambda rs, w=act: rs[0].action == w))
        act, _ = table.best_action(name)
        out.append((P.BestActionRequest(seq=0, object_id=oid), lambda rs, w=act: rs[0].action == w))
    return out


async def _client(host, port, questions, rng, until, stats):
    reader, writer = await asyncio.open_connection(host, port)
    dec = P.StreamDecoder()
    seq = 0
    try:
        while time.monotonic() < until:
            batch, expect = [], []
            for _ in range(BATCH):
                req, check = questions[rng.randrange(len(questions))]
                req = dataclasses.replace(req, seq=seq)
                seq = (seq + 1) % 256
                batch.append(P.stream_frame(*P.encode_request(req, L)))
                expect.append((req, check, 3 if isinstance(req, P.PdaRequest) else 1))
            writer.write(b"".join(batch))
            await writer.drain()
            need = sum(n for _, _, n in expect)
            frames = []
            while len(frames) < need:
                data = await asyncio.wait_for(reader.read(65536), timeout=20)
                if not data:
                    raise ConnectionError("server closed the connection")
                frames += dec.feed(data)
            pos = 0
            for req, check, n in expect:
                rs = [P.decode_response(o, d, L) for o, d in frames[pos:pos + n]]
                pos += n
                if any(isinstance(r, P.ErrorResponse) for r in rs) or any(r.seq != req.seq for r in rs) \
                        or not check(rs):
                    stats["wrong"] += 1
                stats["answers"] += 1
    finally:
        writer.close()


async def _load(host, port, questions, proc, samples):
    stats = {"answers": 0, "wrong": 0}
    until = time.monotonic() + SECONDS

    async def sample():
        while time.monotonic() < until:
            samples.append((time.monotonic(), proc.memory_info().rss))
            await asyncio.sleep(0.25)

    rngs = [random.Random(k) for k in range(CLIENTS)]
    results = await asyncio.gather(sample(), *[_client(host, port, questions, r, until, stats) for r in rngs],
                                   return_exceptions=True)
    errors = [r for r in results if isinstance(r, BaseException)]
    return stats, errors


def test_200_concurrent_clients(tmp_path):
    table = synthetic_table(seed=21)
    path = write_synthetic_table(tmp_path / "t.msgpack", seed=21)
    proc = subprocess.Popen([sys.executable, "-m", "graspaff", "serve", "--table", str(path),
                             "--tcp", "127.0.0.1:0", "--duration", "120", "--log-level", "WARNING",
                             "--max-connections", str(CLIENTS + 10),
                             "--max-per-peer", str(CLIENTS + 10),    # all from 127.0.0.1
                             "--connect-rate", "0"],                 # all at once
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"tcp ([\d.]+):(\d+)", line)
        assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
        host, port = m.group(1), int(m.group(2))
        ps = psutil.Process(proc.pid)
        samples: list[tuple[float, int]] = []
        stats, errors = asyncio.run(_load(host, port, _questions(table), ps, samples))
        assert errors == []
        # every client finishes the batch it started, however slow the machine: no rate asserted
        assert stats["wrong"] == 0 and stats["answers"] >= CLIENTS * BATCH
        t0 = samples[0][0]
        warm = [rss for t, rss in samples if t - t0 >= SECONDS / 3]
        growth = max(warm) - warm[0]
        print(f"\nload: {stats['answers']} answers from {CLIENTS} clients in {SECONDS} s "
              f"({stats['answers'] / SECONDS:,.0f}/s); server RSS {warm[0] / 2**20:.1f} MiB "
              f"after warm-up, growth {growth / 2**20:.2f} MiB")
        assert growth < RSS_GROWTH_BOUND
    finally:
        proc.terminate()   # SIGTERM to our own child: serve shuts down cleanly
        try:
            rc = proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise
    assert rc == 0
