"""The check that a new table answers what was computed: every stored answer of every
network, read back through the runtime's loader and lookups, against the exact arrays the
writer (:mod:`.tables`) encoded. :func:`graspaff.compiler.tabulate.build_table` runs it
before anything is written; :class:`TableVerifyError` says which network and which answer
differ (a bug in the writer or the runtime, never in the input).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graspaff.compiler.emit.tables import NetworkArrays, misfit_keys
from graspaff.errors import GraspaffError
from graspaff.runtime.table.lookup import Table

__all__ = ["TableVerifyError", "verify_table"]


class TableVerifyError(GraspaffError):
    """A new table does not read back as computed (nothing was written)."""


def _points(shape) -> np.ndarray:
    """Every index of an array of ``shape``, one row each (C order)."""
    if not shape:
        return np.zeros((1, 0), dtype=np.int64)
    return np.stack(np.unravel_index(np.arange(int(np.prod(shape))), shape), axis=-1)


def verify_table(table: Table, arrays: Sequence[NetworkArrays], *, seed: int = 0) -> dict[str, float]:
    """Every stored answer of every network against the exact one, through the runtime.

    In proportion to what is stored: each compact answer is checked at every point of its
    own axes, the other axes set to seeded random codes (unknown included), so the check
    also proves that the answer really does not move along the axes stored with stride 0.
    Returns the largest deviation per network (in probability); :class:`TableVerifyError` if one
    exceeds the table's resolution or a support count differs.
    """
    schema = table.schema.to_schema()
    tol = table.resolution + 1e-9
    rng = np.random.default_rng(seed)
    ext = [c + 1 for c in table.schema.object_cards] + [c + 1 for c in table.schema.action_cards]
    n_obj = len(table.schema.object_cards)
    o_st = table.object_strides
    a_st = table.action_strides
    worst = {}
    for arr in arrays:
        k = table.network_index(arr.name)
        errs = {}
        kinds = ("stability", "support", "pda", "pea") + (("interval",) if arr.interval is not None else ())
        kinds += ("next",) if arr.next is not None else ()
        for kind in kinds:
            comp = arr.compact(kind, schema)
            pts = _points(comp.values.shape[:len(comp.axes)])
            full = np.stack([rng.integers(0, e, size=len(pts)) for e in ext[:comp.n_axes]], axis=-1) \
                if len(pts) else np.zeros((0, comp.n_axes), dtype=np.int64)
            for j, a in enumerate(comp.axes):
                full[:, a] = pts[:, j]
            o_idx = full[:, :n_obj] @ np.asarray(o_st, dtype=np.int64)
            if kind in ("stability", "support", "interval"):
                a_idx = full[:, n_obj:] @ np.asarray(a_st, dtype=np.int64)
            exact = comp.values.reshape(len(pts), -1)
            if kind == "support":
                got = np.array([table.support_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)])
                if not np.array_equal(got, exact[:, 0]):
                    raise TableVerifyError(f"network {arr.name!r}: the new table's support counts "
                                     f"differ from the exact ones")
                continue
            if kind == "next":
                got = np.asarray([table.next_raw(int(o), k) for o in o_idx], dtype=np.int64)
                if not np.array_equal(got.reshape(exact.shape), exact):
                    raise TableVerifyError(f"network {arr.name!r}: the new table's next-trial "
                                     f"choices differ from the computed ones")
                continue
            if kind == "interval":
                got = np.asarray([table.interval_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)],
                                 dtype=np.float64) / table.scale
                # stored outwards: lo at or below the exact one, hi at or above, within 1 unit
                bad = ((got[:, 0] > exact[:, 0] + 1e-9) | (got[:, 1] < exact[:, 1] - 1e-9)
                       | (np.abs(got - exact).max(axis=1, initial=0) > tol))
                if bad.any():
                    raise TableVerifyError(f"network {arr.name!r}: a stored credible interval does "
                                     f"not enclose the computed one within the resolution")
                # the point answer lies inside its own interval at every stored entry (the
                # interval's axes include the answer's, so this is every entry of both)
                g = table.schema.goal_state
                p = np.asarray([table.stability_raw(int(o), int(a), k)[g]
                                for o, a in zip(o_idx, a_idx)], dtype=np.float64) / table.scale
                outside = (p < got[:, 0] - 1e-12) | (p > got[:, 1] + 1e-12) if len(p) else p > 0
                if outside.any():
                    j = int(np.flatnonzero(outside)[0])
                    raise TableVerifyError(f"network {arr.name!r}: at {int(outside.sum())} stored "
                                     f"entries the answer lies outside its own interval (first: "
                                     f"{p[j]:.4f} outside [{got[j, 0]:.4f}, {got[j, 1]:.4f}])")
                continue
            if kind == "stability":
                got = [table.stability_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)]
            elif kind == "pda":
                got = [table.pda_raw(int(o), k) for o in o_idx]
            else:
                got = [table.pea_raw(int(o), k) for o in o_idx]
            got = np.asarray(got, dtype=np.float64).reshape(exact.shape) / table.scale
            errs[kind] = float(np.abs(got - exact).max(initial=0.0))
        if arr.interval is not None:
            _verify_misfit(table, arr, schema, k)
        for what, e in errs.items():
            if not e <= tol:
                raise TableVerifyError(f"network {arr.name!r}: a {what} entry of the new table is "
                                 f"{e:.3g} from the exact value (resolution {table.resolution:.3g})")
        worst[arr.name] = float(max(errs.values()))
    return worst


def _verify_misfit(table: Table, arr: NetworkArrays, schema, k: int) -> None:
    """The stored misfit flags read back exactly: every flagged point reads flagged, as many
    entries are flagged as were computed (so no other one is), and a point one code away from
    each flagged one reads as the computed set says. Cost: the flagged points."""
    keys = misfit_keys(schema, arr.misfit) if arr.misfit is not None else []
    n_a = table.n_action_points
    want = set(keys)
    probe = set(keys) | {key + 1 for key in keys if key + 1 < table.n_object_points * n_a}
    for key in sorted(probe):
        if table.misfit_raw(key // n_a, key % n_a, k) != (key in want):
            raise TableVerifyError(f"network {arr.name!r}: the new table's misfit flag at extended "
                             f"point {key // n_a}, action {key % n_a} differs from the computed one")
    if table.misfit_count(k) != len(keys):
        raise TableVerifyError(f"network {arr.name!r}: the new table flags {table.misfit_count(k)} "
                         f"entries misfit, {len(keys)} were computed")
