"""What differs between two schemas, in one line (for "the store's schema is not the one
given" errors: two schemas with one name may differ in a range or a state label only)."""

from __future__ import annotations

from graspaff.schema.model import Schema

__all__ = ["first_difference", "mismatch"]


def _walk(a, b, path: str) -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{path}{k}: {'absent' if k not in a else a[k]!r} stored, " \
                       f"{'absent' if k not in b else b[k]!r} given"
            d = _walk(a[k], b[k], f"{path}{k}.")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b) \
            and any(isinstance(x, (dict, list)) for x in a):
        for i, (x, y) in enumerate(zip(a, b)):
            name = f" ({x['name']})" if isinstance(x, dict) and "name" in x else ""
            d = _walk(x, y, f"{path[:-1]}[{i}]{name}.")
            if d:
                return d
        return None
    if a != b:
        return f"{path[:-1]}: {a!r} stored, {b!r} given"
    return None


def first_difference(stored: Schema, given: Schema) -> str | None:
    """The first field (in file order) where ``given`` differs from ``stored``, as
    ``"variables[0] (height).measured.range: [0.0, 200.0] stored, [0.0, 100.0] given"``;
    ``None`` when their digests agree."""
    if stored.sha256() == given.sha256():
        return None
    return _walk(stored.to_dict(), given.to_dict(), "") or "their digests differ"


def mismatch(where: str, stored: Schema, given: Schema) -> str:
    """The one-line error for a store whose schema is not the one given."""
    return (f"{where}: the store's schema {stored.name!r} is not the schema given "
            f"({given.name!r}): {first_difference(stored, given)}; a store keeps the schema "
            f"its trials were recorded under (omit --schema to use it)")
