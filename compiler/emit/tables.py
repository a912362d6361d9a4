"""The table writer: exact full-space answers (numpy) → a compiled table (bytes).

Input is plain arrays and metadata (:class:`NetworkArrays`), so the writer does not care how
the numbers were obtained; :mod:`graspaff.compiler.tabulate` feeds it from the learners and the
exact inference. The container itself is :mod:`graspaff.runtime.table.format`'s business.

Two steps make the tables small without giving up constant-time lookups:

* **Fixed point.** Every probability row (an outcome distribution, a PDA or a PEA row) is
  rounded to u16 by largest remainder, so each row sums to exactly ``SCALE`` and each entry
  is within one unit (1/65535) of the exact value. Ties go to the lower index, so rounding is
  deterministic.
* **Lossless projection.** The effect usually depends on a few features only (its parents,
  plus whatever an unknown parent's marginalisation drags in when object features are
  dependent). After rounding, every axis along which a block is *exactly* constant is dropped
  and gets stride 0: the runtime's offset ``Σ stride_k · code_k`` then lands on the same row
  for every value of that feature. The check is on the rounded integers, so dropping an axis
  never changes a single stored answer; it is proven, not assumed from the structure.

Identical blocks (two networks with the same stability parents and data, or the same
support) are stored once and shared.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from graspaff.runtime.table import format as fmt
from graspaff.schema import Schema
from graspaff.compiler.infer.inference import Compact

__all__ = ["NetworkArrays", "as_compact", "block_bytes", "misfit_block", "misfit_keys",
           "network_sizes", "project", "quantize", "table_bytes", "table_payload"]


@dataclass(frozen=True, eq=False)
class NetworkArrays:
    """The exact answers of one network over the extended space (unknown = index ``card``).

    Attributes:
        name: the network's name in the table (what a query selects it by).
        method: how its structure was obtained (``dp``, ``dpmcmc``, ``k2``, ``en``, ``bma``).
        structure: plain data describing the structure (parents, ensemble members, ...).
        settings: plain data: what was used to learn it.
        stability: ``(*ext object cards, *ext action cards, r_goal)`` float, rows sum to 1.
        support: ``(*ext object cards, *ext action cards)`` non-negative int.
        pda: ``(*ext object cards, n_actions)`` float, rows sum to 1.
        pea: ``(*ext object cards, n_actions)`` float, rows sum to 1.

    Each answer is either a dense array of that shape or a
    :class:`~graspaff.compiler.infer.inference.Compact` over the axes it depends on (what
    ``graspaff build`` hands over: the writer never needs the dense form).
    """

    name: str
    method: str
    stability: object
    support: object
    pda: object
    pea: object
    structure: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    interval: object = None   # optional: (lo, hi) of P(goal state | a, o), see uncertainty.py
    next: object = None       # optional: the stored next-trial choice, see next_trial.py
    # optional (with interval): the flagged fully known points, see infer/misfit.py
    misfit: object = None

    def compact(self, kind: str, schema: Schema):
        """The answer ``kind`` as a :class:`~graspaff.compiler.infer.inference.Compact`."""
        return as_compact(getattr(self, kind), kind, schema)

    def dense(self, kind: str, schema: Schema) -> np.ndarray:
        """The answer ``kind`` over the whole extended domain (small schemas, tests)."""
        return np.asarray(self.compact(kind, schema).dense(_domain(kind, schema)[0]))


def _domain(kind: str, schema: Schema) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(extended domain shape, row shape)`` of a block kind."""
    ext_o = tuple(schema.cards[i] + 1 for i in schema.object_vars)
    ext_a = tuple(schema.cards[i] + 1 for i in schema.action_vars)
    return {"stability": (ext_o + ext_a, (schema.cards[schema.goal_index],)),
            "interval": (ext_o + ext_a, (2,)),
            "support": (ext_o + ext_a, ()),
            "pda": (ext_o, (schema.n_actions(),)),
            "pea": (ext_o, (schema.n_actions(),)),
            "next": (ext_o, (fmt.NEXT_ROW,))}[kind]


def as_compact(value, kind: str, schema: Schema):
    """A dense array of the full domain shape, or a Compact, as a checked Compact."""
    ext, row = _domain(kind, schema)
    if isinstance(value, Compact):
        want = tuple(ext[a] for a in value.axes) + row
        if value.values.shape != want or value.n_axes != len(ext):
            raise ValueError(f"{kind}: compact values of shape {value.values.shape} over axes "
                             f"{value.axes}, expected {want}")
        return value
    arr = np.asarray(value)
    if arr.shape != ext + row:
        raise ValueError(f"{kind} has shape {arr.shape}, expected {ext + row}")
    return Compact(tuple(range(len(ext))), arr, len(ext))


def quantize(p: np.ndarray, scale: int = fmt.SCALE) -> np.ndarray:
    """Rows along the last axis → non-negative integers summing to exactly ``scale``.

    Largest-remainder rounding: floor every entry, then give the missing units to the
    largest fractional parts (lower index first on ties). Each entry ends within one unit of
    ``p * scale`` (plus 1e-6 of a unit, see below). Rows are renormalised first, so float noise in their sums does not matter.
    """
    p = np.asarray(p, dtype=np.float64)
    if not np.isfinite(p).all() or (p < 0).any():
        raise ValueError("probabilities must be finite and non-negative")
    tot = p.sum(axis=-1, keepdims=True)
    if (tot <= 0).any():
        raise ValueError("a probability row sums to zero")
    # Round away float noise first: entries that are equal in exact arithmetic (two actions
    # the effect does not tell apart, a feature that does not matter) must get the same
    # remainder, so that ties break by index and equal rows stay equal; 1e-6 of a unit is far
    # below the resolution and far above the noise of the float computations.
    x = np.round(p / tot * scale, 6)
    base = np.floor(x)
    rem = x - base
    deficit = (scale - base.sum(axis=-1)).astype(np.int64)  # 0 .. row length - 1
    order = np.argsort(-rem, axis=-1, kind="stable")          # largest remainder first
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(p.shape[-1]), axis=-1)
    out = base.astype(np.int64) + (rank < deficit[..., None])
    assert (out.sum(axis=-1) == scale).all()
    return out


def project(q: np.ndarray, n_axes: int) -> tuple[list[int], np.ndarray]:
    """Drop every one of the first ``n_axes`` axes along which ``q`` is exactly constant.

    Returns the kept axes and the reduced array (kept axes, then the trailing row axes).
    Lossless: broadcasting the reduced array back over the dropped axes gives ``q``.
    """
    cur = np.asarray(q)
    kept = []
    for k in range(n_axes):
        first = np.take(cur, [0], axis=k)
        if np.array_equal(cur, np.broadcast_to(first, cur.shape)):
            cur = first
        else:
            kept.append(k)
    reduced = cur.reshape(tuple(cur.shape[k] for k in kept) + cur.shape[n_axes:])
    assert np.array_equal(np.broadcast_to(cur, q.shape), q)
    return kept, reduced


def quantize_interval(lo_hi: np.ndarray, scale: int = fmt.SCALE) -> np.ndarray:
    """``(lo, hi)`` rows in probability → fixed point, rounded outwards (lo down, hi up) so
    the stored interval always contains the exact one."""
    x = np.asarray(lo_hi, dtype=np.float64)
    if not np.isfinite(x).all() or (x[..., 0] > x[..., 1] + 1e-12).any():
        raise ValueError("an interval is not finite or has lo > hi")
    y = np.round(np.clip(x, 0.0, 1.0) * scale, 6)   # float noise first, as quantize() does
    return np.stack([np.floor(y[..., 0]), np.ceil(y[..., 1])], axis=-1).astype(np.int64)


def _block(kind: str, comp, values: np.ndarray) -> dict:
    """A block from the (quantised) values of a compact answer: its constant axes dropped
    as well, stride 0 along every axis it does not keep."""
    kept_k, reduced = project(values, len(comp.axes))
    axes = [comp.axes[k] for k in kept_k]
    ext = values.shape[:len(comp.axes)]
    kept = fmt.c_strides([ext[k] for k in kept_k])
    strides = [0] * comp.n_axes
    for a, st in zip(axes, kept):
        strides[a] = st
    if kind == "support":
        dtype = "u16" if reduced.max(initial=0) <= 0xFFFF else "u32"
    else:
        dtype = fmt.PROB_DTYPE
    data = np.ascontiguousarray(reduced, dtype="<u2" if dtype == "u16" else "<u4").tobytes()
    return {"kind": kind, "dtype": dtype, "axes": axes, "strides": strides, "data": data}


def misfit_keys(schema: Schema, misfit) -> list[int]:
    """The sorted extended keys ``obj_ext * n_action_points + action_ext`` of the flagged
    points of ``misfit`` (a :class:`~graspaff.compiler.infer.misfit.Misfit`, or a sequence of
    points: codes in query-axis order, object variables then action variables). Cost: the
    flagged points. A point with an unknown or an out-of-range code is refused."""
    points = getattr(misfit, "points", misfit)
    cards = [schema.cards[i] for i in schema.object_vars + schema.action_vars]
    n_obj = len(schema.object_vars)
    o_st = fmt.c_strides([c + 1 for c in cards[:n_obj]])
    a_st = fmt.c_strides([c + 1 for c in cards[n_obj:]])
    n_act = int(np.prod([c + 1 for c in cards[n_obj:]]))
    keys = set()
    for p in points:
        p = tuple(int(c) for c in p)
        if len(p) != len(cards) or any(not 0 <= c < k for c, k in zip(p, cards)):
            raise ValueError(f"misfit point {p}: expected {len(cards)} known codes "
                             f"(object variables, then action variables) below {cards}")
        o = sum(c * st for c, st in zip(p[:n_obj], o_st))
        a = sum(c * st for c, st in zip(p[n_obj:], a_st))
        keys.add(o * n_act + a)
    return sorted(keys)


def misfit_block(schema: Schema, misfit, name: str = "") -> dict:
    """The sparse ``misfit`` block of one network (FORMAT.md): its sorted keys, nothing
    per point of the feature space."""
    try:
        keys = misfit_keys(schema, misfit)
    except ValueError as exc:
        raise ValueError(f"network {name!r}: {exc}") from None
    sp = space(schema)
    dtype = fmt.misfit_dtype(sp["n_object_points"], sp["n_action_points"])
    return {"kind": "misfit", "dtype": dtype, "data": fmt.encode_rows(keys, dtype)}


def space(schema: Schema) -> dict:
    """The ``space`` map of a table: the extended query space of ``schema``."""
    ext_o = [schema.cards[i] + 1 for i in schema.object_vars]
    ext_a = [schema.cards[i] + 1 for i in schema.action_vars]
    return {"object_vars": [schema.names[i] for i in schema.object_vars],
            "action_vars": [schema.names[i] for i in schema.action_vars],
            "object_strides": fmt.c_strides(ext_o), "action_strides": fmt.c_strides(ext_a),
            "n_object_points": int(np.prod(ext_o)), "n_action_points": int(np.prod(ext_a)),
            "n_actions": schema.n_actions(), "n_outcomes": schema.cards[schema.goal_index]}


def _compacts(schema: Schema, net: NetworkArrays) -> dict:
    out = {}
    for kind in ("stability", "support", "pda", "pea"):
        try:
            out[kind] = net.compact(kind, schema)
        except ValueError as exc:
            raise ValueError(f"network {net.name!r}: {exc}") from None
    for kind in ("interval", "next"):
        if getattr(net, kind) is not None:
            try:
                out[kind] = net.compact(kind, schema)
            except ValueError as exc:
                raise ValueError(f"network {net.name!r}: {exc}") from None
    if (np.asarray(out["support"].values) < 0).any():
        raise ValueError(f"network {net.name!r}: negative support")
    return out


def table_payload(schema: Schema, networks: Sequence[NetworkArrays], *, default: int | str = 0,
                  provenance: dict) -> dict:
    """The payload map of a table holding ``networks`` (``default`` by index or name)."""
    if not networks:
        raise ValueError("a table needs at least one network")
    names = [n.name for n in networks]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate network names: {names}")
    d = names.index(default) if default in names else default
    if isinstance(d, str) or not 0 <= d < len(networks):
        raise ValueError(f"default network {default!r} is not one of {names}")
    blocks: list[dict] = []
    index: dict[tuple, int] = {}

    def add(block: dict) -> int:
        key = (block["kind"], block["dtype"], tuple(block.get("axes", ())), block["data"])
        if key not in index:
            index[key] = len(blocks)
            blocks.append(block)
        return index[key]

    nets = []
    for net in networks:
        c = _compacts(schema, net)
        sup = np.asarray(c["support"].values, dtype=np.int64)[..., None]
        refs = {
            "stability": add(_block("stability", c["stability"], quantize(c["stability"].values))),
            "support": add(_block("support", c["support"], sup)),
            "pda": add(_block("pda", c["pda"], quantize(c["pda"].values))),
            "pea": add(_block("pea", c["pea"], quantize(c["pea"].values))),
        }
        if "interval" in c:
            refs["interval"] = add(_block("interval", c["interval"],
                                          quantize_interval(c["interval"].values)))
        if "next" in c:   # already integers (compiler/infer/choice/next_trial.py)
            refs["next"] = add(_block("next", c["next"], np.asarray(c["next"].values, np.int64)))
        if net.misfit is not None:
            if "interval" not in c:
                raise ValueError(f"network {net.name!r}: misfit flags without intervals")
            refs["misfit"] = add(misfit_block(schema, net.misfit, net.name))
        nets.append({"name": net.name, "method": net.method, "structure": dict(net.structure),
                     "settings": dict(net.settings), "blocks": refs})
    return {"schema": schema.to_dict(), "space": space(schema),
            "fixed_point": {"dtype": fmt.PROB_DTYPE, "scale": fmt.SCALE,
                            "resolution": 1.0 / fmt.SCALE},
            "provenance": dict(provenance), "networks": nets, "default_network": d,
            "blocks": blocks}


def table_bytes(schema: Schema, networks: Sequence[NetworkArrays], *, default: int | str = 0,
                provenance: dict) -> bytes:
    """The file bytes of the table (deterministic: same inputs, same bytes)."""
    return fmt.encode_table(table_payload(schema, networks, default=default,
                                          provenance=provenance))


def block_bytes(payload: dict) -> list[int]:
    """Packed size of each block of a payload, in bytes."""
    import msgpack
    return [len(msgpack.packb(fmt.canonical(b), **fmt.PACK_OPTIONS)) for b in payload["blocks"]]


def network_sizes(payload: dict) -> dict[str, int]:
    """Bytes each network needs: its blocks (shared ones counted in full for each network
    that uses them) plus its own metadata. The schema and provenance are not included."""
    import msgpack
    sizes = block_bytes(payload)
    out = {}
    for net in payload["networks"]:
        meta = len(msgpack.packb(fmt.canonical(net), **fmt.PACK_OPTIONS))
        out[net["name"]] = meta + sum(sizes[ref] for ref in net["blocks"].values())
    return out
