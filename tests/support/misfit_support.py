"""Tables with chosen misfit flags, for the tests of everything that shows them.

The lead's rule may flag few entries (or none) on small test data, so these helpers take a
built table and give each network's ``misfit`` block chosen fully known points, re-encoded
through the format's own encoder (which validates it as the loader does).
"""

from __future__ import annotations

import random

from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import loads_table


def known_keys(table, n: int, seed: int = 0) -> list[tuple[int, int]]:
    """``n`` distinct fully known ``(obj_ext, action_ext)`` points of ``table``, seeded."""
    rng = random.Random(seed)
    s = table.schema
    total = table.n_actions
    for c in s.object_cards:
        total *= c
    n = min(n, total)              # a tiny schema has fewer known points than asked for
    out: set[tuple[int, int]] = set()
    while len(out) < n:
        obj = [rng.randrange(c) for c in s.object_cards]
        act = rng.randrange(table.n_actions)
        out.add((table.object_index(obj), table.action_index(act)))
    return sorted(out)


def with_flags(data: bytes, points: dict[int, list[tuple[int, int]]]) -> bytes:
    """Table bytes whose network ``k`` (with intervals) flags exactly ``points[k]``
    (extended ``(obj_ext, action_ext)``); networks not named keep their blocks."""
    contents = fmt.decode_table(data)
    p = dict(contents.payload)
    p["blocks"] = list(p["blocks"])
    p["networks"] = [dict(n, blocks=dict(n["blocks"])) for n in p["networks"]]
    n_a = p["space"]["n_action_points"]
    dtype = fmt.misfit_dtype(p["space"]["n_object_points"], n_a)
    for k, pts in points.items():
        keys = sorted({o * n_a + a for o, a in pts})
        p["networks"][k]["blocks"]["misfit"] = len(p["blocks"])
        p["blocks"].append({"kind": "misfit", "dtype": dtype, "data": fmt.encode_rows(keys, dtype)})
    return fmt.encode_table(p)


def flagged_table(data: bytes, n: int = 6, seed: int = 0):
    """``(table bytes, loaded table, {network: points})``: every network with intervals flags
    ``n`` seeded points (a different set per network)."""
    t = loads_table(data)
    pts = {k: known_keys(t, n, seed + k) for k in range(len(t.networks))
           if "interval" in t.network_info(k)["blocks"]}
    out = with_flags(data, pts)
    return out, loads_table(out), pts
