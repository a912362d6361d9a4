"""Helpers for the protocol / bridge / server tests: a synthetic table, unique channels.

The synthetic table is a real compiled table (written by the compiler's table writer and
loaded by the runtime) with random but valid contents: Dirichlet outcome rows, PDA and PEA
rows, support counts with zeros (novel points) and a few objects whose PDA is exactly
uniform (ties), over two networks. It exercises every status flag without learning anything.
"""

from __future__ import annotations

import itertools
import json
import os
import socket
import threading
import time
from pathlib import Path

from graspaff.schema import default_schema

_counter = itertools.count()


def unique_channel(prefix: str = "gaff") -> str:
    """A virtual-bus channel name no other test uses."""
    return f"{prefix}-{os.getpid()}-{threading.get_ident()}-{next(_counter)}"


def synthetic_table_bytes(seed: int = 0, n_networks: int = 2, built_at: int = 1_750_000_000,
                          schema=None, record_schema_digest: bool = False) -> bytes:
    """``schema`` defaults to the bundled grasp schema; ``record_schema_digest`` writes
    ``schema_sha256`` into the provenance as ``graspaff build`` does (otherwise the runtime
    derives it from the stored schema)."""
    import numpy as np

    from graspaff.compiler.emit.tables import NetworkArrays, table_bytes
    schema = schema or default_schema()
    rng = np.random.default_rng(seed)
    ext_o = tuple(schema.cards[i] + 1 for i in schema.object_vars)
    ext_a = tuple(schema.cards[i] + 1 for i in schema.action_vars)
    r = schema.cards[schema.goal_index]
    nets = []
    for k in range(n_networks):
        stab = rng.dirichlet(np.ones(r), size=ext_o + ext_a)
        support = rng.integers(0, 6, size=ext_o + ext_a) * (rng.random(ext_o + ext_a) < 0.7)
        pda = rng.dirichlet(np.ones(schema.n_actions()), size=ext_o)
        pea = rng.dirichlet(np.ones(schema.n_actions()), size=ext_o)
        flat = pda.reshape(-1, schema.n_actions())
        flat[::17] = 1.0 / schema.n_actions()          # uniform PDA rows: the thesis's "ALL"
        pea.reshape(-1, schema.n_actions())[::13, :2] = 0.5  # PEA ties between actions 0 and 1
        pea.reshape(-1, schema.n_actions())[::13, 2:] = 0.0
        nets.append(NetworkArrays(name=f"net{k}", method="en", stability=stab, support=support,
                                  pda=pda, pea=pea))
    prov = {"built_at": built_at, "trials_sha256": "0" * 64, "n_trials": 0,
            "compiler_version": "test", "params": {"synthetic_seed": seed}, "seed": seed}
    if record_schema_digest:
        prov["schema_sha256"] = schema.sha256()
    return table_bytes(schema, nets, default=n_networks - 1, provenance=prov)


def write_synthetic_table(path: Path, seed: int = 0, **kw) -> Path:
    from graspaff.atomic import atomic_write_bytes
    atomic_write_bytes(path, synthetic_table_bytes(seed, **kw))
    return path


def synthetic_table(seed: int = 0, **kw):
    from graspaff.runtime.table.lookup import loads_table
    return loads_table(synthetic_table_bytes(seed, **kw))


def synthetic_holder(path: Path, seed: int = 0, **kw):
    """A ``TableHolder`` serving a synthetic table written to ``path`` (for hot-reload tests)."""
    from graspaff.runtime.table.reload import TableHolder
    return TableHolder(write_synthetic_table(path, seed, **kw))


def replace_synthetic_table(holder, seed: int, **kw) -> bool:
    """Rewrite ``holder``'s file with the synthetic table of ``seed``; whether it reloaded."""
    write_synthetic_table(Path(holder.path), seed, **kw)
    return holder.maybe_reload()


def drain_in_background(sock, limit: float = float("inf")):
    """Read ``sock`` in a daemon thread until it closes, fails or ``limit`` bytes came, so
    that a pipelining client never stalls the server on a full send buffer. Returns the
    thread and a one-item list holding the bytes read so far."""
    got = [0]

    def drain():
        try:
            while got[0] < limit:
                chunk = sock.recv(1 << 20)
                if not chunk:
                    return
                got[0] += len(chunk)
        except OSError:
            pass
    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    return reader, got


def free_tcp_port() -> int:
    """A loopback TCP port free at the moment of asking."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    """A loopback UDP port free at the moment of asking."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(cond, timeout: float = 10.0) -> bool:
    """Poll ``cond`` every 5 ms until it holds or ``timeout`` seconds pass; its last value."""
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)
    return cond()


def ask_json_line(port: int, obj: dict, timeout: float = 10.0) -> dict:
    """One JSON-lines question to a server on loopback ``port``, its answer parsed (an
    OSError or ValueError when there is none)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as c:
        c.sendall((json.dumps(obj) + "\n").encode())
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = c.recv(65536)
            if not chunk:
                break
            buf += chunk
    return json.loads(buf)
