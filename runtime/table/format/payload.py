"""Validation of a decoded table payload: every invariant the loader relies on (FORMAT.md).

Private: :func:`validate_payload` is part of :mod:`graspaff.runtime.table.format`, the one public
module of the format, which runs it on every table it decodes and encodes.

Standard library only.
"""

from __future__ import annotations

import math

from graspaff.runtime.table.format.layout import (_DTYPES, BLOCK_KINDS, DEFAULT_LIMITS,
                                             NETWORK_BLOCKS, NEXT_MODES, NEXT_REASONS,
                                             NEXT_ROW, NEXT_TIE, OPTIONAL_BLOCKS, PROB_DTYPE,
                                             ROLES, SPARSE_DOMAIN, Limits, c_strides,
                                             decode_keys, decode_rows)
from graspaff.runtime.errors import (CorruptTableError, MissingBlockError,
                                     StrideMismatchError, TableLimitError)
from graspaff.runtime.table.bins import MAX_CUTS, check_cuts

__all__ = ["validate_payload"]


def _field(m: dict, key: str, types, where: str, *, missing=MissingBlockError):
    """``m[key]`` checked for presence (MissingBlockError) and type (CorruptTableError)."""
    if key not in m:
        raise missing(f"{where}: required field {key!r} is missing")
    val = m[key]
    want = types if isinstance(types, tuple) else (types,)
    if not isinstance(val, want) or (isinstance(val, bool) and bool not in want):
        names = " or ".join(t.__name__ for t in want)
        raise CorruptTableError(f"{where}.{key}: expected {names}, got {type(val).__name__}")
    return val


def _str_list(val, where: str, lo: int, hi: int) -> list:
    if not isinstance(val, list) or not all(isinstance(x, str) for x in val):
        raise CorruptTableError(f"{where}: expected a list of strings")
    if not lo <= len(val) <= hi:
        raise (TableLimitError if len(val) > hi else CorruptTableError)(
            f"{where}: {len(val)} entries, allowed {lo}..{hi}")
    return val


def _int_list(val, where: str) -> list:
    if not isinstance(val, list) or not all(isinstance(x, int) and not isinstance(x, bool) for x in val):
        raise CorruptTableError(f"{where}: expected a list of integers")
    return val


def _check_schema(s, limits: Limits) -> dict:
    """Validate the schema map; return the facts the rest of the validation needs."""
    where = "payload.schema"
    if not isinstance(s, dict):
        raise CorruptTableError(f"{where}: expected a map, got {type(s).__name__}")
    _field(s, "name", str, where)
    variables = _field(s, "variables", list, where)
    if len(variables) > limits.max_variables:
        raise TableLimitError(f"{where}.variables: {len(variables)} variables, the loader "
                              f"accepts at most {limits.max_variables}")
    names, cards, roles = [], [], []
    for k, v in enumerate(variables):
        w = f"{where}.variables[{k}]"
        if not isinstance(v, dict):
            raise CorruptTableError(f"{w}: expected a map")
        names.append(_field(v, "name", str, w))
        role = _field(v, "role", str, w)
        if role not in ROLES:
            raise CorruptTableError(f"{w}.role: {role!r} is not one of {', '.join(ROLES)}")
        roles.append(role)
        for key, typ in (("layer", int), ("intervened", bool)):
            if key in v:  # not used for queries, but TableSchema.to_schema() reads them
                _field(v, key, typ, w)
        states = _str_list(_field(v, "states", list, w), f"{w}.states", 2, limits.max_states)
        _str_list(_field(v, "labels", list, w), f"{w}.labels", len(states), len(states))
        cards.append(len(states))
    if len(set(names)) != len(names):
        raise CorruptTableError(f"{where}.variables: duplicate variable names")
    for role in ROLES:
        if role not in roles:
            raise CorruptTableError(f"{where}: no {role} variable")
    goal = _field(s, "goal", str, where)
    if goal not in names or roles[names.index(goal)] != "effect":
        raise CorruptTableError(f"{where}.goal: {goal!r} is not an effect variable")
    g = names.index(goal)
    gs = _field(s, "goal_state", int, where)
    if not 0 <= gs < cards[g]:
        raise CorruptTableError(f"{where}.goal_state: {gs} outside 0..{cards[g] - 1}")
    weights = _field(s, "weights", list, where)
    if len(weights) != cards[g] or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                           for x in weights):
        raise CorruptTableError(f"{where}.weights: expected {cards[g]} numbers")
    obj = [i for i, r in enumerate(roles) if r == "object"]
    for k, entry in enumerate(_field(s, "catalog", list, where)):
        w = f"{where}.catalog[{k}]"
        if not (isinstance(entry, list) and len(entry) == 2 and isinstance(entry[0], str)):
            raise CorruptTableError(f"{w}: expected [name, codes]")
        codes = _int_list(entry[1], f"{w}.codes")
        if len(codes) != len(obj) or any(not 0 <= c < cards[i] for c, i in zip(codes, obj)):
            raise CorruptTableError(f"{w}: codes {codes} do not fit the object features")
    return {"names": names, "cards": cards, "roles": roles, "goal": g,
            "object": obj, "action": [i for i, r in enumerate(roles) if r == "action"]}


def _check_space(space, sch: dict) -> tuple[list[int], list[int], int, int]:
    """The stored extended space must be the one the schema implies (else stride mismatch)."""
    where = "payload.space"
    if not isinstance(space, dict):
        raise CorruptTableError(f"{where}: expected a map")
    ext = {}
    for role in ("object", "action"):
        idx = sch[role]
        want_names = [sch["names"][i] for i in idx]
        got = _field(space, f"{role}_vars", list, where)
        if got != want_names:
            raise StrideMismatchError(f"{where}.{role}_vars is {got}, but the schema's {role} "
                                      f"variables are {want_names}")
        ext[role] = [sch["cards"][i] + 1 for i in idx]
        want = c_strides(ext[role])
        strides = _int_list(_field(space, f"{role}_strides", list, where), f"{where}.{role}_strides")
        if strides != want:
            raise StrideMismatchError(
                f"{where}.{role}_strides is {strides}, but the schema's extended cards "
                f"{ext[role]} (each card + 1 for 'unknown') give {want}")
        n_points = _field(space, f"n_{role}_points", int, where)
        if n_points != math.prod(ext[role]):
            raise StrideMismatchError(f"{where}.n_{role}_points is {n_points}, but the schema "
                                      f"gives {math.prod(ext[role])}")
    n_actions = math.prod(e - 1 for e in ext["action"])
    if _field(space, "n_actions", int, where) != n_actions:
        raise StrideMismatchError(f"{where}.n_actions is {space['n_actions']}, but the schema "
                                  f"gives {n_actions}")
    r = sch["cards"][sch["goal"]]
    if _field(space, "n_outcomes", int, where) != r:
        raise StrideMismatchError(f"{where}.n_outcomes is {space['n_outcomes']}, but the goal "
                                  f"has {r} states")
    return ext["object"], ext["action"], n_actions, r


def _check_block(b, k: int, ext_obj, ext_act, n_actions: int, r: int, scale: int,
                 limits: Limits) -> tuple:
    where = f"payload.blocks[{k}]"
    if not isinstance(b, dict):
        raise CorruptTableError(f"{where}: expected a map")
    kind = _field(b, "kind", str, where)
    if kind not in BLOCK_KINDS:
        raise CorruptTableError(f"{where}.kind: {kind!r} is not one of {', '.join(BLOCK_KINDS)}")
    domain, dtypes = BLOCK_KINDS[kind]
    where = f"{where} ({kind})"
    dtype = _field(b, "dtype", str, where)
    if dtype not in dtypes:
        raise CorruptTableError(f"{where}.dtype: {dtype!r}, allowed {', '.join(dtypes)}")
    if domain == SPARSE_DOMAIN:
        return _check_keys(b, where, ext_obj, ext_act, limits)
    ext = list(ext_obj) + (list(ext_act) if domain == "object+action" else [])
    axes = _int_list(_field(b, "axes", list, where), f"{where}.axes")
    if axes != sorted(set(axes)) or any(not 0 <= a < len(ext) for a in axes):
        raise StrideMismatchError(f"{where}.axes {axes}: expected increasing axis numbers "
                                  f"in 0..{len(ext) - 1}")
    strides = _int_list(_field(b, "strides", list, where), f"{where}.strides")
    kept = c_strides([ext[a] for a in axes])
    want = [0] * len(ext)
    for a, st in zip(axes, kept):
        want[a] = st
    if strides != want:
        raise StrideMismatchError(f"{where}.strides is {strides}; axes {axes} over the extended "
                                  f"cards {ext} give {want}")
    _field(b, "data", bytes, where)
    n_rows = math.prod(ext[a] for a in axes)
    if n_rows > limits.max_block_rows:
        raise TableLimitError(f"{where}: {n_rows} rows, the loader accepts at most "
                              f"{limits.max_block_rows}")
    row = {"stability": r, "support": 1, "pda": n_actions, "pea": n_actions, "interval": 2,
           "next": NEXT_ROW}[kind]
    rows = decode_rows(b, n_rows, row, None if kind in ("support", "interval", "next") else scale,
                       where)
    if kind == "next":
        _check_next(rows, n_actions, where)
    if kind == "interval":
        for k, (lo, hi) in enumerate(rows):
            if not lo <= hi <= scale:
                raise CorruptTableError(f"{where}: row {k} is the interval [{lo}, {hi}]; "
                                        f"expected 0 <= lo <= hi <= {scale}")
    return rows


def _check_keys(b: dict, where: str, ext_obj, ext_act, limits: Limits):
    """A sparse block (``misfit``): strictly increasing keys ``obj_ext * n_action_points +
    action_ext``, each a *fully known* point (no code is the unknown value). Cost: the keys."""
    _field(b, "data", bytes, where)
    keys = decode_keys(b, where)
    if len(keys) > limits.max_block_rows:
        raise TableLimitError(f"{where}: {len(keys)} keys, the loader accepts at most "
                              f"{limits.max_block_rows}")
    ext = list(ext_obj) + list(ext_act)
    n_act = math.prod(ext_act)
    top = math.prod(ext_obj) * n_act
    strides = c_strides(ext_obj) + c_strides(ext_act)
    prev = -1
    for k, key in enumerate(keys):
        if not prev < key < top:
            raise CorruptTableError(f"{where}: key {k} is {key}; expected strictly increasing "
                                    f"keys below {top} (n_object_points x n_action_points)")
        prev = key
        o, a = divmod(key, n_act)
        for j, (card, st) in enumerate(zip(ext, strides)):
            if ((o if j < len(ext_obj) else a) // st) % card == card - 1:
                raise CorruptTableError(f"{where}: key {k} ({key}) has axis {j} unknown; only "
                                        f"fully known points are flagged")
    return keys


def _check_next(rows, n_actions: int, where: str) -> None:
    """A next-trial row: per mode an action below ``n_actions`` and a known reason code."""
    for k, row in enumerate(rows):
        for m, mode in enumerate(NEXT_MODES):
            action, reason = row[4 * m], row[4 * m + 3]
            if action >= n_actions:
                raise CorruptTableError(f"{where}: row {k} ({mode}) names action {action}; "
                                        f"the schema has {n_actions}")
            if reason & ~NEXT_TIE not in NEXT_REASONS or reason > (NEXT_TIE | 0xFF):
                raise CorruptTableError(f"{where}: row {k} ({mode}) has reason {reason}; "
                                        f"allowed {sorted(NEXT_REASONS)} (+{NEXT_TIE} for a tie)")


def _check_measured(m, sch: dict) -> None:
    """The optional ``measured`` map (FORMAT.md): per measured object feature its unit,
    declared range and cut points — what the runtime bins a number with."""
    where = "payload.measured"
    if not isinstance(m, dict):
        raise CorruptTableError(f"{where}: expected a map")
    if len(m) > len(sch["object"]):
        raise TableLimitError(f"{where}: {len(m)} entries for {len(sch['object'])} object features")
    objects = {sch["names"][i]: sch["cards"][i] for i in sch["object"]}
    for name, b in m.items():
        w = f"{where}.{name}"
        if name not in objects:
            raise CorruptTableError(f"{w}: not an object feature of the schema")
        if not isinstance(b, dict):
            raise CorruptTableError(f"{w}: expected a map")
        _field(b, "unit", str, w)
        _field(b, "origin", str, w)
        rng = _field(b, "range", list, w)
        cuts = _field(b, "cuts", list, w)
        if len(cuts) > MAX_CUTS or len(rng) != 2 or not all(
                isinstance(x, float) for x in rng + cuts):
            raise CorruptTableError(f"{w}: range must be 2 floats and cuts at most {MAX_CUTS} floats")
        problem = check_cuts(cuts, rng[0], rng[1], objects[name])
        if problem:
            raise CorruptTableError(f"{w}: {problem}")


def validate_payload(p, limits: Limits = DEFAULT_LIMITS) -> tuple:
    """Check every invariant of the payload map; return each block's decoded rows."""
    if not isinstance(p, dict):
        raise CorruptTableError(f"payload: expected a map, got {type(p).__name__}")
    for key in ("schema", "space", "fixed_point", "provenance", "networks", "default_network",
                "blocks"):
        if key not in p:
            raise MissingBlockError(f"payload: required block {key!r} is missing")
    sch = _check_schema(p["schema"], limits)
    if "measured" in p:   # optional (measured features; FORMAT.md), absent in other tables
        _check_measured(p["measured"], sch)
    ext_obj, ext_act, n_actions, r = _check_space(p["space"], sch)
    fp = _field(p, "fixed_point", dict, "payload")
    if _field(fp, "dtype", str, "payload.fixed_point") != PROB_DTYPE:
        raise CorruptTableError(f"payload.fixed_point.dtype: {fp['dtype']!r}, this runtime reads {PROB_DTYPE!r}")
    scale = _field(fp, "scale", int, "payload.fixed_point")
    if not 1 <= scale <= _DTYPES[PROB_DTYPE][2]:
        raise CorruptTableError(f"payload.fixed_point.scale: {scale} outside 1..{_DTYPES[PROB_DTYPE][2]}")
    _field(fp, "resolution", float, "payload.fixed_point")
    prov = _field(p, "provenance", dict, "payload")
    for key, typ in (("trials_sha256", str), ("n_trials", int), ("compiler_version", str),
                     ("params", dict), ("seed", int), ("built_at", int)):
        _field(prov, key, typ, "payload.provenance")
    blocks = _field(p, "blocks", list, "payload")
    if len(blocks) > limits.max_blocks:
        raise TableLimitError(f"payload.blocks: {len(blocks)} blocks, at most {limits.max_blocks}")
    rows = tuple(_check_block(b, k, ext_obj, ext_act, n_actions, r, scale, limits)
                 for k, b in enumerate(blocks))
    nets = _field(p, "networks", list, "payload")
    if not nets:
        raise MissingBlockError("payload.networks: the table has no network")
    if len(nets) > limits.max_networks:
        raise TableLimitError(f"payload.networks: {len(nets)} networks, at most {limits.max_networks}")
    seen = set()
    for k, net in enumerate(nets):
        where = f"payload.networks[{k}]"
        if not isinstance(net, dict):
            raise CorruptTableError(f"{where}: expected a map")
        name = _field(net, "name", str, where)
        if name in seen:
            raise CorruptTableError(f"{where}.name: duplicate network name {name!r}")
        seen.add(name)
        where = f"{where} ({name})"
        _field(net, "method", str, where)
        _field(net, "structure", dict, where)
        _field(net, "settings", dict, where)
        refs = _field(net, "blocks", dict, where)
        unknown = sorted(set(refs) - set(NETWORK_BLOCKS) - set(OPTIONAL_BLOCKS))
        if unknown:
            raise CorruptTableError(f"{where}.blocks: unknown block kind {unknown[0]!r}; allowed "
                                    f"{', '.join(NETWORK_BLOCKS + OPTIONAL_BLOCKS)}")
        for kind in NETWORK_BLOCKS + tuple(k for k in OPTIONAL_BLOCKS if k in refs):
            ref = _field(refs, kind, int, f"{where}.blocks")
            if not 0 <= ref < len(blocks):
                raise MissingBlockError(f"{where}.blocks.{kind} refers to block {ref}; the "
                                        f"table has {len(blocks)} blocks")
            if blocks[ref]["kind"] != kind:
                raise CorruptTableError(f"{where}.blocks.{kind} refers to block {ref}, which "
                                        f"is a {blocks[ref]['kind']} block")
        if "misfit" in refs and "interval" not in refs:
            raise CorruptTableError(f"{where}.blocks: a misfit block without an interval block "
                                    f"(the flag is about the stored interval)")
    default = _field(p, "default_network", int, "payload")
    if not 0 <= default < len(nets):
        raise CorruptTableError(f"payload.default_network: {default} outside 0..{len(nets) - 1}")
    return rows
