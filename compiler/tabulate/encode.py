"""Steps 3–5 of the build: the table bytes (:func:`build_table`, deterministic), their
verification through the runtime (:func:`verify_table`) and the atomic write
(:func:`write_table`)."""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from graspaff import __version__
from graspaff.atomic import atomic_write_bytes
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.emit.tables import NetworkArrays, table_payload
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import Table, loads_table

from graspaff.compiler.tabulate.base import BuildError, BuildResult, _plain


def built_at_from(recorded: Sequence[str], override: int | None = None) -> int:
    """Build time from the inputs (unix seconds): ``override`` (``--built-at``), else
    ``SOURCE_DATE_EPOCH``, else the newest trial's ``recorded_at``, else 0. Never the clock,
    so that the same inputs give the same bytes."""
    if override is not None:
        return int(override)
    env = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if env:
        try:
            return int(env)
        except ValueError:
            raise BuildError(f"SOURCE_DATE_EPOCH must be an integer, got {env!r}") from None
    newest = 0
    for text in recorded:
        if not text:
            continue
        try:
            t = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            continue
        if t.tzinfo is None:
            t = t.replace(tzinfo=_dt.timezone.utc)
        newest = max(newest, int(t.timestamp()))
    return newest


def build_table(data: Dataset, arrays: Sequence[NetworkArrays], *, default: str, seed: int,
                params: dict, built_at: int, verify: bool = True) -> BuildResult:
    """Encode, load back and verify; :class:`BuildError` if anything does not match.

    ``verify=False`` only encodes (``table`` is then ``None``): for ``graspaff follow``,
    whose every update is re-validated by the server's loader before it is served."""
    names = [a.name for a in arrays]
    if default not in names:
        raise BuildError(f"default network {default!r} is not among the networks built "
                         f"({', '.join(names)})")
    provenance = {"trials_sha256": data.sha256(), "n_trials": data.n_rows,
                  "compiler_version": __version__, "params": _plain(params), "seed": int(seed),
                  "built_at": int(built_at), "schema_sha256": data.schema.sha256()}
    if params.get("protocol") is False:
        provenance["protocol"] = False
    payload = table_payload(data.schema, arrays, default=default, provenance=provenance)
    blob = fmt.encode_table(payload)
    table = None
    if verify:
        table = loads_table(blob, source="<new table>")
        verify_table(table, arrays)
    return BuildResult(data=blob, table=table, arrays=tuple(arrays), payload=payload)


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
    Returns the largest deviation per network (in probability); :class:`BuildError` if one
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
                    raise BuildError(f"network {arr.name!r}: the new table's support counts "
                                     f"differ from the exact ones")
                continue
            if kind == "next":
                got = np.asarray([table.next_raw(int(o), k) for o in o_idx], dtype=np.int64)
                if not np.array_equal(got.reshape(exact.shape), exact):
                    raise BuildError(f"network {arr.name!r}: the new table's next-trial "
                                     f"choices differ from the computed ones")
                continue
            if kind == "interval":
                got = np.asarray([table.interval_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)],
                                 dtype=np.float64) / table.scale
                # stored outwards: lo at or below the exact one, hi at or above, within 1 unit
                bad = ((got[:, 0] > exact[:, 0] + 1e-9) | (got[:, 1] < exact[:, 1] - 1e-9)
                       | (np.abs(got - exact).max(axis=1, initial=0) > tol))
                if bad.any():
                    raise BuildError(f"network {arr.name!r}: a stored credible interval does "
                                     f"not enclose the computed one within the resolution")
                # the point answer lies inside its own interval at every stored entry (the
                # interval's axes include the answer's, so this is every entry of both)
                g = table.schema.goal_state
                p = np.asarray([table.stability_raw(int(o), int(a), k)[g]
                                for o, a in zip(o_idx, a_idx)], dtype=np.float64) / table.scale
                outside = (p < got[:, 0] - 1e-12) | (p > got[:, 1] + 1e-12) if len(p) else p > 0
                if outside.any():
                    j = int(np.flatnonzero(outside)[0])
                    raise BuildError(f"network {arr.name!r}: at {int(outside.sum())} stored "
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
                raise BuildError(f"network {arr.name!r}: a {what} entry of the new table is "
                                 f"{e:.3g} from the exact value (resolution {table.resolution:.3g})")
        worst[arr.name] = float(max(errs.values()))
    return worst


def _verify_misfit(table: Table, arr: NetworkArrays, schema, k: int) -> None:
    """The stored misfit flags read back exactly: every flagged point reads flagged, as many
    entries are flagged as were computed (so no other one is), and a point one code away from
    each flagged one reads as the computed set says. Cost: the flagged points."""
    from graspaff.compiler.emit.tables import misfit_keys
    keys = misfit_keys(schema, arr.misfit) if arr.misfit is not None else []
    n_a = table.n_action_points
    want = set(keys)
    probe = set(keys) | {key + 1 for key in keys if key + 1 < table.n_object_points * n_a}
    for key in sorted(probe):
        if table.misfit_raw(key // n_a, key % n_a, k) != (key in want):
            raise BuildError(f"network {arr.name!r}: the new table's misfit flag at extended "
                             f"point {key // n_a}, action {key % n_a} differs from the computed one")
    if table.misfit_count(k) != len(keys):
        raise BuildError(f"network {arr.name!r}: the new table flags {table.misfit_count(k)} "
                         f"entries misfit, {len(keys)} were computed")


def write_table(path: str | os.PathLike, data: bytes) -> None:
    """Atomically replace ``path`` with ``data`` and check what landed on disk."""
    target = Path(path)
    try:
        atomic_write_bytes(target, data)  # keeps the old file's mode; a new one gets 0666 & ~umask
        on_disk = target.read_bytes()
    except OSError as exc:
        raise BuildError(f"{path}: cannot write the table ({exc.strerror or exc}); the previous "
                         f"file, if any, is unchanged") from None
    if on_disk != data:
        raise BuildError(f"{path}: the file on disk differs from the table just written")
