"""Trial records and the trial CSV (format: docs/schema.md, "The trial CSV").

A trial CSV has a header row; a column per schema variable (1-based codes or state names)
and optionally ``trial`` (a unique integer id), ``object`` (a name), ``operator``,
``recorded_at`` and ``note``. Reading validates everything before returning anything, and
the first problem stops it with a :class:`TrialDataError` naming file, line, column, value
and what was allowed. Standard library only.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from graspaff.atomic import atomic_write_text
from graspaff.errors import TrialDataError
from graspaff.schema import RESERVED_COLUMNS, Schema
from graspaff.runtime.commands.humane import did_you_mean
from graspaff.runtime.table.bins import parse_measurement

__all__ = ["Trial", "catalog_warnings", "format_trials_csv", "outside_range", "parse_trials_csv",
           "read_trials_csv", "write_trials_csv"]


@dataclass(frozen=True)
class Trial:
    """One labelled trial. ``codes`` are 0-based, one per schema variable, in schema order.

    ``values``: the raw measurements, one per schema variable (``None`` where the variable
    is not measured or the trial gave a state instead of a number), or ``()`` when the trial
    has none; a measured variable's code is its value binned by the schema's cut points."""

    codes: tuple[int, ...]
    object: str = ""
    trial_id: int | None = None
    operator: str = ""
    recorded_at: str = ""
    note: str = ""
    values: tuple[float | None, ...] = ()

    def measured(self, schema: Schema) -> dict[str, float]:
        """The raw values by variable name (only those the trial has)."""
        return {schema.names[i]: v for i, v in enumerate(self.values) if v is not None}


def measured_code(var, token: str) -> tuple[int | None, float | None, str | None]:
    """One CSV/CLI cell of a measured variable: (code, raw value, problem). A number (with
    the variable's unit or none) is binned; a state name or 1-based code is taken as the
    state (no raw value: ``2`` in a measured column is a measurement, ``normal`` a state)."""
    m = var.measure
    value = parse_measurement(token, m.unit)
    if value is None:
        if not token[:1].isdigit() and not token[:1] in "+-." and var.code_of(token) is not None:
            return var.code_of(token), None, None
        head = token.rstrip("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZµ°% ")
        if head != token and parse_measurement(head, "") is not None:
            return None, None, f"unit {token[len(head):].strip()!r}; this column is in {m.unit}"
        return None, None, "not a number in " + m.unit + " nor a state name"
    if value != value or value in (float("inf"), float("-inf")):
        return None, None, "not a finite number"
    code = var.bin(value)
    if code is None:
        return None, None, f"outside the declared range [{m.lo:g}, {m.hi:g}] {m.unit}"
    return code, value, None


def outside_range(trial: Trial, schema: Schema, var: int, value: float) -> str:
    """The one line for a stored raw value the schema's declared range no longer holds (the
    store admits only values that bin, so the range was changed after the trial was stored)."""
    m = schema.variables[var].measure
    who = f"trial {trial.trial_id}" if trial.trial_id is not None else "a trial"
    return (f"{who}: {schema.names[var]} = {value:g} {m.unit} is outside the declared range "
            f"[{m.lo:g}, {m.hi:g}] {m.unit} (was the schema's range changed after it was "
            f"stored?); widen the range in the schema or retract the trial")


def measured_allowed(var) -> str:
    m = var.measure
    return (f"a number in {m.unit} within [{m.lo:g}, {m.hi:g}] (e.g. {(m.lo + m.hi) / 2:g} or "
            f"{(m.lo + m.hi) / 2:g}{m.unit}), or a state name ({', '.join(var.state_names)})")


def read_trials_csv(path: str | Path, schema: Schema) -> list[Trial]:
    """Read and validate a trial CSV file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise TrialDataError(f"cannot read trial file: {exc.strerror}", file=str(p)) from None
    return parse_trials_csv(raw, schema, source=str(p))


def parse_trials_csv(data: bytes | str, schema: Schema, source: str = "<csv>") -> list[Trial]:
    """Parse trial CSV bytes (UTF-8, optional BOM) or text."""
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            line = data[:exc.start].count(b"\n") + 1
            raise TrialDataError(
                f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})",
                file=source, line=line, allowed="UTF-8 encoded CSV") from None
    else:
        text = data
    if not text.strip():
        raise TrialDataError("the file is empty", file=source,
                             allowed="a header row naming " + ", ".join(schema.names))
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
    except csv.Error as exc:
        raise TrialDataError(f"malformed CSV: {exc}", file=source, line=1) from None
    # `<name>_code` beside a measured column (what `store export` writes): read, not used —
    # the raw value is binned again by this schema's cuts, the one rule
    allowed_cols = (list(RESERVED_COLUMNS) + list(schema.names)
                    + [f"{schema.names[i]}_code" for i in schema.measured_vars])
    seen: set[str] = set()
    for h in header:
        if h not in allowed_cols:
            raise TrialDataError("unknown column", file=source, line=1, column=h,
                                 allowed=", ".join(allowed_cols))
        if h in seen:
            raise TrialDataError("column appears twice", file=source, line=1, column=h)
        seen.add(h)
    for name in schema.names:
        if name not in seen:
            raise TrialDataError("missing column", file=source, line=1, column=name,
                                 allowed="every schema variable needs a column: " + ", ".join(schema.names))
    pos = {h: k for k, h in enumerate(header)}
    trials: list[Trial] = []
    ids: dict[int, int] = {}
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise TrialDataError(f"expected {len(header)} fields, found {len(row)}",
                                     file=source, line=line)
            codes = []
            values: list[float | None] = []
            for name, var in zip(schema.names, schema.variables):
                token = row[pos[name]].strip()
                value = None
                if var.measure is not None and token:
                    code, value, problem = measured_code(var, token)
                    if code is None:
                        raise TrialDataError(f"bad measurement: {problem}", file=source,
                                             line=line, column=name, value=token,
                                             allowed=measured_allowed(var))
                else:
                    code = var.code_of(token) if token else None
                if code is None:
                    raise TrialDataError(var.refusal(token) if token else "empty value",
                                         file=source, line=line, column=name,
                                         value=token if token else None,
                                         allowed=measured_allowed(var) if var.measure is not None
                                         else var.allowed_text())
                codes.append(code)
                values.append(value)
            tid = None
            if "trial" in pos:
                token = row[pos["trial"]].strip()
                if not token.isdigit():
                    raise TrialDataError("bad trial id", file=source, line=line, column="trial",
                                         value=token, allowed="a positive integer, unique in the file")
                tid = int(token)
                if tid in ids:
                    raise TrialDataError(f"duplicate trial id (first on line {ids[tid]})",
                                         file=source, line=line, column="trial", value=tid,
                                         allowed="a positive integer, unique in the file")
                ids[tid] = line
            get = lambda c: row[pos[c]].strip() if c in pos else ""  # noqa: E731
            if get("recorded_at") and not _is_iso_time(get("recorded_at")):
                raise TrialDataError("not an ISO-8601 time (docs/schema.md)", file=source,
                                     line=line, column="recorded_at", value=get("recorded_at"),
                                     allowed="e.g. 2026-01-02T10:00:00Z or 2026-01-02; empty: "
                                             "the time of the import")
            trials.append(Trial(codes=tuple(codes), object=get("object"), trial_id=tid,
                                operator=get("operator"), recorded_at=get("recorded_at"),
                                note=get("note"),
                                values=tuple(values) if any(v is not None for v in values) else ()))
    except csv.Error as exc:
        raise TrialDataError(f"malformed CSV: {exc}", file=source, line=reader.line_num) from None
    if not trials:
        raise TrialDataError("the file has a header but no trials", file=source, line=2,
                             allowed="one row per trial")
    return trials


def _is_iso_time(text: str) -> bool:
    """Whether ``text`` is an ISO-8601 date or date-time (``Z`` or an offset allowed)."""
    import datetime as _dt
    try:
        _dt.datetime.fromisoformat(text.replace("z", "Z"))
    except ValueError:
        return False
    return True


def format_trials_csv(trials: Iterable[Trial], schema: Schema, *, names: bool = False,
                      extra: Sequence[str] = ("trial", "object")) -> str:
    """Render trials as CSV text; ``names`` writes state names instead of 1-based codes.

    ``extra`` chooses which bookkeeping columns (see :data:`RESERVED_COLUMNS`) to write.
    A schema with measured variables writes both: the variable's column holds the raw value
    where the trial has one (what an import bins again) and a column ``<name>_code`` beside
    it holds the code the store kept — ``store export`` output imports back as it was.
    """
    for c in extra:
        if c not in RESERVED_COLUMNS:
            raise ValueError(f"unknown bookkeeping column {c!r}")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    measured = schema.measured_vars
    code_cols = [f"{schema.names[i]}_code" for i in measured]
    w.writerow([*extra, *schema.names, *code_cols])
    for t in trials:
        meta = {"trial": "" if t.trial_id is None else t.trial_id, "object": t.object,
                "operator": t.operator, "recorded_at": t.recorded_at, "note": t.note}
        vals = [v.states[c].name if names else c + 1 for v, c in zip(schema.variables, t.codes)]
        raw = t.values or (None,) * schema.n
        for i in measured:
            if raw[i] is not None:
                vals[i] = repr(float(raw[i]))          # repr: the shortest exact round trip
            else:                                   # no raw value: the state, by name
                vals[i] = schema.variables[i].states[t.codes[i]].name
        codes = [t.codes[i] + 1 if not names else schema.variables[i].states[t.codes[i]].name
                 for i in measured]
        w.writerow([*(meta[c] for c in extra), *vals, *codes])
    return buf.getvalue()


def write_trials_csv(path: str | Path, trials: Iterable[Trial], schema: Schema, *,
                     parents: bool = False, **kw) -> None:
    """Atomically write trials as CSV (see :func:`format_trials_csv` for options).

    The folder must exist unless ``parents``: a mistyped path is refused, not created."""
    atomic_write_text(path, format_trials_csv(trials, schema, **kw), parents=parents)


def catalog_warnings(trials: Sequence[Trial], schema: Schema) -> list[str]:
    """Warnings on trials that name objects the catalog does not know (with a did-you-mean)
    or whose object features contradict the catalog's; one line per object name.

    Nothing here stops an import: a new object is legitimate, a misspelt one usually not.
    """
    if not schema.catalog:
        return []
    catalog = {o.name: o.features for o in schema.catalog}
    ov = schema.object_vars
    seen: dict[str, list[int]] = {}
    for t in trials:
        if t.object:
            seen.setdefault(t.object, []).append(t.trial_id or 0)
    out = []
    for name in sorted(seen):
        if name not in catalog:
            hint = did_you_mean(name, list(catalog))
            out.append(f"object {name!r} ({len(seen[name])} trials) is not in the schema's "
                       f"catalog" + (f"; {hint}" if hint else ""))
    for name, feats in catalog.items():
        bad = [t for t in trials if t.object == name and tuple(t.codes[i] for i in ov) != feats]
        if bad:
            got = tuple(bad[0].codes[i] + 1 for i in ov)
            ident = f"trial {bad[0].trial_id}" if bad[0].trial_id is not None else "the first"
            out.append(f"object {name!r}: {len(bad)} trials have features that contradict the "
                       f"catalog ({ident} has {','.join(map(str, got))}, the catalog "
                       f"{','.join(str(c + 1) for c in feats)})")
    return out
