"""Reading a schema: TOML text or file → a validated :class:`~graspaff.schema.model.Schema`.

Every check names the key that is wrong, the value found and what is allowed
(:class:`~graspaff.errors.SchemaError`), so a bad schema file costs the user one line, not a
traceback. Also the bundled default: ``graspaff/data/grasp.toml``, the thesis's grasp domain
(Tables 13–16) — but a schema with other features, three actions or several effects goes
through the same checks.

Standard library only: the controller runtime may import it.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path

from graspaff.errors import SchemaError
from graspaff.runtime.table.bins import MAX_CUTS, check_cuts
from graspaff.schema.model import (LEARN_METHODS, PEA_PRIORS, RESERVED_COLUMNS, ROLES, CatalogObject,
                                   Measure, Schema, State, Variable)

__all__ = ["default_schema", "default_schema_path", "load_schema", "parse_schema"]

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


def default_schema_path() -> Path:
    """Path of the bundled thesis grasp schema."""
    return Path(str(resources.files("graspaff") / "data" / "grasp.toml"))


def default_schema() -> Schema:
    """The bundled thesis grasp schema (Tables 13–16)."""
    return load_schema(default_schema_path())


def load_schema(path: str | Path) -> Schema:
    """Read and validate a schema TOML file; :class:`SchemaError` names what is wrong."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SchemaError(f"cannot read schema file: {exc.strerror}", file=str(p)) from None
    if not raw.strip():
        raise SchemaError("the schema file is empty", file=str(p),
                          allowed="a TOML file with [schema], [goal] and [[variable]] tables")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise SchemaError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})",
                          file=str(p), line=line, allowed="UTF-8 encoded TOML") from None
    return parse_schema(text, source=str(p))


def parse_schema(text: str, source: str = "<schema>") -> Schema:
    """Parse schema TOML text. ``source`` names the file in error messages."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SchemaError(f"invalid TOML: {exc}", file=source,
                          line=int(m.group(1)) if m else None) from None
    return _build(doc, text, source)


def _fail(source: str, key: str, message: str, value: object = None, allowed: str | None = None):
    raise SchemaError(message, file=source, column=key, value=value, allowed=allowed)


_VARIABLE_KEYS = ("name", "role", "states", "labels", "layer", "intervened", "unit", "range",
                  "cuts", "learn")
_MEASURE_KEYS = ("unit", "range", "cuts", "learn")


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _measure(src: str, where: str, rv: dict, role: str, n_states: int) -> Measure | None:
    """The measured keys of one ``[[variable]]`` (docs/schema.md, "Measured features")."""
    given = [k for k in _MEASURE_KEYS if k in rv]
    if not given:
        return None
    if role != "object":
        _fail(src, f"{where}.{given[0]}", "only an object feature can be measured", role,
              "unit/range/cuts/learn on a variable with role = \"object\"")
    for key in ("unit", "range"):
        if key not in rv:
            _fail(src, f"{where}.{key}", f"a measured variable needs {key!r}",
                  allowed="unit = \"mm\" and range = [lo, hi] with cuts = [...] or learn = {...}")
    unit = rv["unit"]
    if not isinstance(unit, str) or not unit.strip() or unit != unit.strip() or any(
            ch.isdigit() or ch in ",=" for ch in unit):
        _fail(src, f"{where}.unit", "bad unit", unit,
              "a non-empty name without digits, commas or '=' (\"mm\", \"g\", \"N\")")
    rng = rv["range"]
    if not (isinstance(rng, list) and len(rng) == 2 and all(_number(x) for x in rng)
            and all(math.isfinite(x) for x in rng) and rng[0] < rng[1]):
        _fail(src, f"{where}.range", "the declared range must be [lo, hi], finite, lo < hi", rng,
              "two numbers, e.g. [0.0, 300.0]: values outside it are unknown")
    lo, hi = float(rng[0]), float(rng[1])
    if ("cuts" in rv) == ("learn" in rv):
        _fail(src, where, "a measured variable needs either cuts = [...] or learn = {...}",
              allowed="cuts (given cut points) or learn (cut points learned at build), not both")
    if "cuts" in rv:
        cuts = rv["cuts"]
        if not isinstance(cuts, list) or not all(_number(c) for c in cuts):
            _fail(src, f"{where}.cuts", "cuts must be a list of numbers", cuts,
                  f"{n_states - 1} increasing numbers inside the range")
        if len(cuts) != n_states - 1:
            _fail(src, f"{where}.cuts", f"{len(cuts)} cut points for {n_states} states", cuts,
                  f"exactly {n_states - 1} (one fewer than the states)")
        problem = check_cuts([float(c) for c in cuts], lo, hi, n_states)
        if problem:
            _fail(src, f"{where}.cuts", problem, cuts,
                  f"{n_states - 1} strictly increasing numbers inside ({lo:g}, {hi:g})")
        return Measure(unit, lo, hi, cuts=tuple(float(c) for c in cuts))
    learn = rv["learn"]
    if isinstance(learn, str):
        learn = {"method": learn}
    if not isinstance(learn, dict):
        _fail(src, f"{where}.learn", "learn must be a method name or a table", learn,
              "learn = { method = \"held-out\", max_states = 4 }")
    bad = set(learn) - {"method", "max_states"}
    if bad:
        _fail(src, f"{where}.learn", f"unknown key {sorted(bad)[0]!r}", allowed="method, max_states")
    method = learn.get("method", LEARN_METHODS[0])
    if method not in LEARN_METHODS:
        _fail(src, f"{where}.learn.method", "unknown method", method, ", ".join(LEARN_METHODS))
    top = min(n_states, MAX_CUTS + 1)
    max_states = learn.get("max_states", top)
    if not isinstance(max_states, int) or isinstance(max_states, bool) or not 2 <= max_states <= top:
        _fail(src, f"{where}.learn.max_states", "bad maximum number of states", max_states,
              f"an integer 2..{top} (the variable's {n_states} states)")
    return Measure(unit, lo, hi, learn=method, max_states=max_states)


def _build(doc: dict, text: str, src: str) -> Schema:
    known_top = {"schema", "goal", "structure", "variable", "objects"}
    for key in doc:
        if key not in known_top:
            _fail(src, key, "unknown top-level table", allowed=", ".join(sorted(known_top)))
    head = doc.get("schema", {})
    name = head.get("name", "")
    if not isinstance(name, str) or not name:
        _fail(src, "schema.name", "missing or empty schema name", name or None, "a non-empty string")

    raw_vars = doc.get("variable")
    if not isinstance(raw_vars, list) or not raw_vars:
        _fail(src, "variable", "no variables declared", allowed="one [[variable]] table per variable")
    variables: list[Variable] = []
    seen: set[str] = set()
    for k, rv in enumerate(raw_vars):
        where = f"variable[{k}]"
        vname = rv.get("name")
        if not isinstance(vname, str) or not _NAME.match(vname):
            _fail(src, f"{where}.name", "bad variable name", vname,
                  "a name of letters, digits, '_' or '-', starting with a letter")
        where = f"variable[{k}] ({vname})"
        if vname in seen:
            _fail(src, f"{where}.name", "duplicate variable name", vname, "unique names")
        if vname in RESERVED_COLUMNS:
            _fail(src, f"{where}.name", "name is reserved for a trial CSV column", vname,
                  "any name but " + ", ".join(RESERVED_COLUMNS))
        seen.add(vname)
        role = rv.get("role")
        if role not in ROLES:
            _fail(src, f"{where}.role", "unknown role", role, ", ".join(ROLES))
        states = rv.get("states")
        if not isinstance(states, list) or len(states) == 0:
            _fail(src, f"{where}.states", "a variable needs at least one state", states,
                  "a non-empty list of state names")
        if len(states) < 2:
            _fail(src, f"{where}.states", "a variable needs at least two states", states,
                  "a list of two or more state names")
        for s in states:
            if not isinstance(s, str) or not s or s.strip().isdigit() or s != s.strip():
                _fail(src, f"{where}.states", "bad state name", s,
                      "non-empty names that are not plain numbers")
        if len({s.lower() for s in states}) != len(states):
            _fail(src, f"{where}.states", "duplicate state names (case-insensitive)", states)
        labels = rv.get("labels", states)
        if not isinstance(labels, list) or len(labels) != len(states):
            _fail(src, f"{where}.labels", "labels must match states one to one", labels,
                  f"a list of {len(states)} strings")
        layer = rv.get("layer", {"object": 1, "action": 1, "effect": 2}[role])
        if not isinstance(layer, int) or isinstance(layer, bool):
            _fail(src, f"{where}.layer", "layer must be an integer", layer)
        intervened = rv.get("intervened", role != "effect")
        if not isinstance(intervened, bool):
            _fail(src, f"{where}.intervened", "intervened must be true or false", intervened)
        unknown = set(rv) - set(_VARIABLE_KEYS)
        if unknown:
            _fail(src, f"{where}", f"unknown key {sorted(unknown)[0]!r}",
                  allowed=", ".join(_VARIABLE_KEYS))
        measure = _measure(src, where, rv, role, len(states))
        variables.append(Variable(vname, role, tuple(State(s, str(l)) for s, l in zip(states, labels)),
                                  layer, intervened, measure))
    by_name = {v.name: v for v in variables}
    for role in ROLES:
        if not any(v.role == role for v in variables):
            _fail(src, "variable", f"no variable has role {role!r}",
                  allowed="at least one object, one action and one effect variable")

    goal_t = doc.get("goal", {})
    goal_keys = ("variable", "state", "weights", "pea_prior")
    for key in goal_t:
        if key not in goal_keys:
            _fail(src, f"goal.{key}", "unknown key in [goal]", key, ", ".join(goal_keys))
    effects = [v.name for v in variables if v.role == "effect"]
    goal = goal_t.get("variable", effects[0])
    if goal not in effects:
        _fail(src, "goal.variable", "the goal must be an effect variable", goal, ", ".join(effects))
    gv = by_name[goal]
    gstate = goal_t.get("state", gv.states[0].name)
    gcode = gv.code_of(gstate) if isinstance(gstate, (str, int)) else None
    if gcode is None:
        _fail(src, "goal.state", f"unknown state of {goal}", gstate, gv.allowed_text())
    wt = goal_t.get("weights")
    if wt is None:
        weights = tuple(1.0 if i == gcode else 0.0 for i in range(gv.card))
    else:
        if not isinstance(wt, dict) or set(wt) != set(gv.state_names):
            _fail(src, "goal.weights", f"weights must name every state of {goal} once", wt,
                  ", ".join(gv.state_names))
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in wt.values()):
            _fail(src, "goal.weights", "weights must be numbers", wt)
        weights = tuple(float(wt[s]) for s in gv.state_names)
    pea_prior = goal_t.get("pea_prior")
    if pea_prior is not None and pea_prior not in PEA_PRIORS:
        _fail(src, "goal.pea_prior", "unknown PEA action prior", pea_prior,
              " or ".join(f'"{p}"' for p in PEA_PRIORS))

    st = doc.get("structure", {})
    k2_order = tuple(st.get("k2_order", ()))
    if k2_order and sorted(k2_order) != sorted(by_name):
        _fail(src, "structure.k2_order", "the K2 order must list every variable exactly once",
              list(k2_order), ", ".join(by_name))
    engineered: dict[str, tuple[str, ...]] = {}
    for child, parents in st.get("engineered", {}).items():
        for x in (child, *parents):
            if x not in by_name:
                _fail(src, f"structure.engineered.{child}", "unknown variable", x, ", ".join(by_name))
        engineered[child] = tuple(parents)
    forbidden = []
    for k, e in enumerate(st.get("forbidden_edges", ())):
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) for x in e)):
            _fail(src, "structure.forbidden_edges", "each forbidden edge is [from, to], two "
                  "variable names", e, ", ".join(by_name))
        for x in e:
            if x not in by_name:
                import difflib
                hit = difflib.get_close_matches(x, list(by_name), n=1, cutoff=0.6)
                _fail(src, f"structure.forbidden_edges[{k}]", "unknown variable (fix the name "
                      "or drop the edge)" + (f"; did you mean {hit[0]!r}?" if hit else ""),
                      x, ", ".join(by_name))
        forbidden.append((e[0], e[1]))
    within = st.get("within_layer_edges", False)
    if not isinstance(within, bool):
        _fail(src, "structure.within_layer_edges", "must be true or false", within)

    obj_vars = [v for v in variables if v.role == "object"]
    catalog: list[CatalogObject] = []
    for oname, spec in doc.get("objects", {}).items():
        key = f"objects.{oname}"
        if isinstance(spec, list):
            if len(spec) != len(obj_vars):
                _fail(src, key, f"expected {len(obj_vars)} feature codes", spec,
                      "codes in the order " + ", ".join(v.name for v in obj_vars))
            pairs = list(zip(obj_vars, spec))
        elif isinstance(spec, dict):
            if set(spec) != {v.name for v in obj_vars}:
                _fail(src, key, "an object must give every object feature once", sorted(spec),
                      ", ".join(v.name for v in obj_vars))
            pairs = [(v, spec[v.name]) for v in obj_vars]
        else:
            _fail(src, key, "an object is a list of codes or a table of features", spec)
        feats = []
        for v, token in pairs:
            code = v.code_of(token) if isinstance(token, (int, str)) and not isinstance(token, bool) else None
            if code is None:
                _fail(src, f"{key}.{v.name}", v.refusal(token), token, v.allowed_text())
            feats.append(code)
        catalog.append(CatalogObject(oname, tuple(feats)))

    return Schema(name=name, description=str(head.get("description", "")),
                  variables=tuple(variables), goal=goal, goal_state=gcode, weights=weights,
                  catalog=tuple(catalog), k2_order=k2_order, engineered=engineered,
                  within_layer_edges=within, forbidden_edges=tuple(forbidden),
                  pea_prior=pea_prior, source=text)
