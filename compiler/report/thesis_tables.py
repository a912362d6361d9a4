"""Tables 10 and 11 of the thesis, object by object, beside ours (thesis schema only).

The thesis's cells are kept in its own notation (grasp codes for DP, ``grasp,probe`` pairs
for EN, ``;`` between tied actions, ``ALL``) and translated to state names for the report.
Two cells *agree* when their sets of actions intersect — each set expanded to full
(grasp, probe) actions, so a DP cell that names only a grasp stands for both probes — except
that ``ALL`` (every action ties, no recommendation) agrees only with ``ALL``.
"""

from __future__ import annotations

import itertools

from graspaff.compiler.infer.affordances import action_codes

__all__ = ["THESIS_TABLE10", "THESIS_TABLE11", "compare_rows"]

# object: (DP PEA, p, DP PDA, p, EN PEA, p, EN PDA, p)
_T10 = """bottle 1 0.3840 1 0.4745 1,2 0.2808 1,1;1,2;3,1 0.2800
brush 2 0.4523 2 0.3722 2,2 0.3161 2,2 0.2233
bscarf 3 0.2922 3 0.3577 1,1 0.1497 1,1 0.1840
bubbles 2 0.6034 2 0.5174 2,2 0.3486 2,2 0.2856
chick 3 0.2922 3 0.3577 1,1 0.1497 1,1 0.1840
cube 1 0.6312 1 0.6342 1,1 0.3628 1,1 0.2949
cup 1 0.3840 1 0.4745 2,2 0.2048 2,1;2,2 0.2262
drumsticks 2 0.4523 2 0.3722 2,2 0.3161 2,2 0.2233
dvd 1 0.2567 1 1.0000 1,2 0.1288 1,1 0.6667
flummi 1 0.4297 1 0.4402 1,2 0.2310 1,2 0.2196
marker 2 0.6034 2 0.5174 2,2 0.3486 2,2 0.2856
pdice 1 0.2917 1 0.3400 3,1 0.1677 2,1;3,1 0.2857
pump 1 0.2917 1 0.3400 1,2 0.1637 1,1;1,2;3,1;3,2 0.1563
rbubbles 1 0.3694 1 0.3636 1,1 0.1978 1,1 0.1864
rmarker 1 0.3694 1 0.3636 1,1 0.1978 1,1;3,2 0.1864
rubber 3 0.4011 1 0.4211 3,2 0.4174 3,2 0.3333
scarf 3 0.2922 3 0.3577 1,1 0.1497 1,1 0.1840
softball 3 0.4789 3 0.4711 1,2 0.2260 3,2 0.2073
specbox 1 0.7879 1 0.6735 1,2 0.4355 1,2 0.3750
spindle 1 0.7879 1 0.6735 1,2 0.5973 1,2 0.3758
taperoll 2 0.4523 2 0.3722 2,2 0.3540 2,2 0.3000"""
_T11 = """bottle 2 0.3940 2 0.5979 1,2 0.1290 ALL 0.1250
brush 1 0.4669 1 0.5000 3,2 0.1292 ALL 0.1250
bscarf 3 0.2918 3 0.3428 3,1 0.1542 3,1 0.1869
bubbles 1 0.2565 ALL 0.2500 1,1 0.1286 ALL 0.1250
chick 3 0.2962 3 0.3757 3,2 0.1582 3,2 0.1826
cube 1 0.2571 ALL 0.2500 1,1 0.1290 ALL 0.1250
cup 1 0.5231 1 0.5600 1,2 0.1290 ALL 0.1250
drumsticks 1 0.4669 1 0.5000 3,2 0.1292 ALL 0.1250
dvd 1 0.2570 ALL 0.2500 1,2 0.1290 ALL 0.1250
flummi 1 0.2590 ALL 0.2500 1,1 0.1303 ALL 0.1250
marker 1 0.2565 ALL 0.2500 1,1 0.1286 ALL 0.1250
pdice 1 0.3237 1 0.3500 1,2 0.1290 ALL 0.1250
pump 2 0.2821 2 0.4000 1,2 0.1290 ALL 0.1250
rbubbles 2 0.3622 2 0.3684 1,1 0.1933 1,1;2,1;2,2;3,2 0.1803
rmarker 1 0.3976 1 0.3962 1,2 0.2030 1,1;1,2;3,2 0.1930
rubber 1 0.2570 ALL 0.2500 1,2 0.1290 ALL 0.1250
scarf 1 0.3106 1 0.4286 1,1 0.1658 1,1 0.1970
softball 1 0.2589 ALL 0.2500 1,2 0.1311 ALL 0.1250
specbox 1 0.8984 1 0.6766 1,2 0.1290 ALL 0.1250
spindle 1 0.6141 1 0.6667 1,2 0.1287 ALL 0.1250
taperoll 2 0.4891 2 0.4126 1,2 0.1290 ALL 0.1250"""
COLUMNS = (("DP", "pea"), ("DP", "pda"), ("EN", "pea"), ("EN", "pda"))


def _parse(text: str) -> dict:
    out = {}
    for line in text.splitlines():
        obj, *cells = line.split()
        out[obj] = {col: (cells[2 * k], float(cells[2 * k + 1])) for k, col in enumerate(COLUMNS)}
    return out


THESIS_TABLE10 = _parse(_T10)
THESIS_TABLE11 = _parse(_T11)


def _full(schema):
    return list(itertools.product(*[range(schema.cards[v]) for v in schema.action_vars]))


def _thesis_set(schema, cell: str) -> set:
    """Full actions (0-based codes per action variable) named by a thesis cell."""
    if cell == "ALL":
        return set(_full(schema))
    out = set()
    for part in cell.split(";"):
        codes = [int(c) - 1 for c in part.split(",")]
        out |= {a for a in _full(schema) if tuple(a[:len(codes)]) == tuple(codes)}
    return out


def _our_set(schema, aff: dict, which: str) -> set:
    keep = aff["keep"]
    pos = [list(schema.action_vars).index(v) for v in keep]
    out = set()
    for i in aff[f"{which}_best"]:
        codes = action_codes(schema, i, keep)
        out |= {a for a in _full(schema) if all(a[p] == c for p, c in zip(pos, codes))}
    return out


def thesis_cell_names(schema, cell: str) -> str:
    """A thesis cell with state names instead of codes."""
    if cell == "ALL":
        return "ALL"
    return "; ".join(" / ".join(schema.variables[v].states[int(c) - 1].name
                                for v, c in zip(schema.action_vars, part.split(",")))
                     for part in cell.split(";"))


def compare_rows(f: dict, schema, setting: str) -> tuple[list[tuple], dict]:
    """Rows (object, then per column: thesis cell, agreement mark) and agreement counts."""
    table = THESIS_TABLE10 if setting == "all" else THESIS_TABLE11
    ours = {m: dict(f[f"aff_{setting}"][m]) for m in ("DP", "EN")}
    rows, counts = [], {col: [0, 0] for col in COLUMNS}
    for obj, cells in table.items():
        row = [obj]
        for col in COLUMNS:
            m, which = col
            th_cell, th_p = cells[col]
            aff = ours[m].get(obj)
            if aff is None:
                row += [f"{thesis_cell_names(schema, th_cell)} ({th_p:.4f})", "–"]
                continue
            a, b, full = _thesis_set(schema, th_cell), _our_set(schema, aff, which), set(_full(schema))
            # "ALL" (every action ties) agrees only with "ALL": it recommends nothing
            same = (a == b == full) if full in (a, b) else bool(a & b)
            counts[col][0] += same
            counts[col][1] += 1
            row += [f"{thesis_cell_names(schema, th_cell)} ({th_p:.4f})", "✓" if same else "✗"]
        rows.append(tuple(row))
    return rows, counts
