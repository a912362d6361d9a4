"""What changed between two compiled tables: the one-screen summary ``graspaff build`` prints.

Used by :func:`graspaff.compiler.tabulate.rebuild` (which re-exports these names) to compare
the new table against the file it replaces. Everything is read through the runtime's
:class:`~graspaff.runtime.table.lookup.Table` API. In proportion to what is stored: the two tables
are compared over the axes either one's blocks vary along, and every other axis is
accounted for by multiplicity (both answers are constant along it).

Standard library and msgpack only (the runtime's loader).
"""

from __future__ import annotations

import os
from pathlib import Path

from graspaff.runtime.errors import TableError
from graspaff.runtime.table.lookup import Table, load_table

__all__ = ["describe_action", "describe_object", "diff_summary", "load_previous"]


def load_previous(path: str | os.PathLike) -> tuple[Table | None, str]:
    """The table currently at ``path`` (``None`` and why, if there is none or it is bad)."""
    if not Path(path).exists():
        return None, "no previous table"
    try:
        return load_table(path), ""
    except TableError as exc:
        return None, f"previous table unreadable ({exc.reason})"


def describe_object(table: Table, obj_ext: int) -> str:
    """A catalog name if the point is a catalog object, else its states (``?`` = unknown)."""
    codes = table.ext_codes(obj_ext, "object")
    for name, cat in table.schema.catalog.items():
        if tuple(cat) == codes:
            return name
    s = table.schema
    return "/".join("?" if c is None else s.states[v][c] for v, c in zip(s.object_vars, codes))


def describe_action(table: Table, action_ext: int) -> str:
    """Action states joined by ``/`` (``?`` = unknown)."""
    s = table.schema
    codes = table.ext_codes(action_ext, "action")
    return "/".join("?" if c is None else s.states[v][c] for v, c in zip(s.action_vars, codes))


def _codes_label(table: Table, action: int) -> str:
    # Thesis notation: 1-based codes of the action variables ("2,1" = small power, rotate).
    return ",".join(str(c + 1) for c in table.action_codes(action))


def _grid(table: Table, axes, n_obj: int, *, objects_only: bool = False):
    """``(object ext index, action ext index, multiplicity)`` over every combination of the
    extended values of ``axes`` (domain axes; the others at code 0). The multiplicity is how
    many points of the space each combination stands for: of the object space only with
    ``objects_only`` (a per-object answer, as the best action, is one value per object
    point, whatever the action axes are), else of the whole object × action space."""
    import itertools
    s = table.schema
    ext = [c + 1 for c in s.object_cards] + [c + 1 for c in s.action_cards]
    strides = list(table.object_strides) + list(table.action_strides)
    counted = range(n_obj) if objects_only else range(len(ext))
    mult = 1
    for k in counted:
        if k not in axes:
            mult *= ext[k]
    for codes in itertools.product(*(range(ext[a]) for a in axes)):
        o = sum(strides[a] * c for a, c in zip(axes, codes) if a < n_obj)
        act = sum(strides[a] * c for a, c in zip(axes, codes) if a >= n_obj)
        yield o, act, mult


def diff_summary(old: Table | None, new: Table, *, note: str = "", sizes: dict | None = None,
                 examples: int = 3) -> list[str]:
    """A one-screen account of what changed from ``old`` to ``new``.

    Per network present in both: the object points (over the whole extended space) whose
    recommended action changed, with the catalog objects among them, and the largest shift
    of a stability and of a PDA probability, with where it happened.
    """
    p = new.provenance
    lines = [f"new table: sha256 {new.checksum.hex()[:12]}, {new.size} bytes, {p['n_trials']} trials, "
             f"networks {', '.join(new.networks)} (default {new.networks[new.default_network]})"]
    if sizes:
        lines.append("  bytes per network: " + ", ".join(f"{k} {v}" for k, v in sizes.items()))
    if old is None:
        lines.append(f"previous: {note or 'none'}; nothing to compare")
        return lines
    q = old.provenance
    lines.append(f"previous:  sha256 {old.checksum.hex()[:12]}, {old.size} bytes, {q['n_trials']} trials, "
                 f"networks {', '.join(old.networks)}")
    if q.get("trials_sha256") != p["trials_sha256"]:
        lines.append(f"trials changed: {q.get('n_trials')} -> {p['n_trials']}")
    if dict(q.get("params", {})) != dict(p["params"]) or q.get("seed") != p["seed"]:
        lines.append("build parameters changed")
    if old.checksum == new.checksum:
        lines.append("identical to the previous table: no answer changed")
        return lines
    if dict(old.schema.raw) != dict(new.schema.raw):
        lines.append("the schema changed: answers are not comparable entry by entry")
        return lines
    added = [n for n in new.networks if n not in old.networks]
    removed = [n for n in old.networks if n not in new.networks]
    if added or removed:
        lines.append(f"networks added: {', '.join(added) or '-'}; removed: {', '.join(removed) or '-'}")
    no, scale = new.n_object_points, new.scale
    n_obj = len(new.schema.object_vars)
    catalog = {ext: name for name, ext in ((n, new.object_index(n)) for n in new.schema.catalog)}
    for name in new.networks:
        if name not in old.networks:
            continue
        k, j = new.network_index(name), old.network_index(name)
        changed, named = 0, []
        obj_axes = tuple(sorted(set(new.block_axes("pda", k)) | set(old.block_axes("pda", j))))
        d_pda, at_pda = 0, 0
        for o, _, mult in _grid(new, obj_axes, n_obj, objects_only=True):
            if new.best_raw(o, k)[0] != old.best_raw(o, j)[0]:
                changed += mult
            d = max(abs(x - y) for x, y in zip(new.pda_raw(o, k), old.pda_raw(o, j)))
            if d > d_pda:
                d_pda, at_pda = d, o
        for cat_o, cat_name in catalog.items():
            bn, bo = new.best_raw(cat_o, k)[0], old.best_raw(cat_o, j)[0]
            if bn != bo:
                named.append((cat_name, bo, bn))
        d_stab, at_stab = 0, (0, 0)
        both = tuple(sorted(set(new.block_axes("stability", k)) | set(old.block_axes("stability", j))))
        for o, a, _ in _grid(new, both, n_obj):
            d = max(abs(x - y) for x, y in zip(new.stability_raw(o, a, k), old.stability_raw(o, a, j)))
            if d > d_stab:
                d_stab, at_stab = d, (o, a)
        if not changed and not d_stab and not d_pda:
            lines.append(f"  {name}: unchanged")
            continue
        lines.append(f"  {name}: best action changed at {changed}/{no} object points, "
                     f"{len(named)} of them catalog objects")
        lines.append(f"      max |dP(outcome)| {d_stab / scale:.4f} at {describe_object(new, at_stab[0])}"
                     f" x {describe_action(new, at_stab[1])}; max |dPDA| {d_pda / scale:.4f} at "
                     f"{describe_object(new, at_pda)}")
        if named:
            ex = "; ".join(f"{obj} {_codes_label(new, bo)}->{_codes_label(new, bn)}"
                           for obj, bo, bn in named[:examples])
            more = f" (+{len(named) - examples} more)" if len(named) > examples else ""
            lines.append(f"      e.g. {ex}{more}")
    return lines
