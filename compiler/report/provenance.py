"""Which findings the simulator decided before any learning ran.

The simulator's ground truth (:func:`graspaff.simulate.grasp_ground_truth`) sets some parent
configurations of the goal by hand (its ``overrides``): dvd/cube, pump, brush, marker,
softball, spindle. A finding about an object whose features fall in such a configuration —
its recommended grasp (6.3.1, Tables 8/9) or its Table 7 outcome — is fixed in advance: a
network that recovers the truth reproduces the hand-set answer, so the verdict says how
the hand-set rows were written, not how robots behave. :func:`fixed_in_advance` names them
with the answer the truth itself gives, so the report can say so beside each verdict.
"""

from __future__ import annotations

import numpy as np

from graspaff.compiler.report.findings import FAILS, HOLDS, THESIS_PDA, THESIS_PEA

__all__ = ["fixed_in_advance"]


def _truth_row(schema, truth, obj):
    """The truth's distributions of the goal per grasp for catalog object ``obj``, and the
    override note of its configuration (None if not hand-set)."""
    o = schema.catalog_object(obj)
    code = dict(zip(schema.object_vars, o.features))
    g = schema.index("grasp")
    pidx = [schema.index(p) for p in truth.parents]
    dists, note = {}, None
    for c, st in enumerate(schema.variables[g].states):
        code[g] = c
        key = tuple(code[i] for i in pidx)
        dists[st.name] = np.asarray(truth.cpt[key], dtype=float)
        note = truth.overrides.get(key, note)
    return dists, note


def fixed_in_advance(schema, truth) -> dict[str, dict]:
    """Finding id → ``{"note", "truth_answer", "verdict"}`` for every thesis finding the
    simulator's hand-set rows decide (empty without a truth or a grasp variable)."""
    if truth is None or "grasp" not in schema.names or not getattr(truth, "overrides", None):
        return {}
    names = {o.name for o in schema.catalog}
    goal = schema.variable(schema.goal)
    w = np.asarray(schema.weights, dtype=float)
    out = {}
    for which, table in (("pda", THESIS_PDA), ("pea", THESIS_PEA)):
        for (m, obj), (grasp, _) in table.items():
            if obj not in names:
                continue
            dists, note = _truth_row(schema, truth, obj)
            if note is None:
                continue
            score = {g: float(d @ w) if which == "pda" else float(d[schema.goal_state])
                     for g, d in dists.items()}
            best = max(score, key=score.get)
            out[f"{which}_{m}_{obj}"] = {
                "note": note, "truth_answer": best,
                "verdict": HOLDS if best == grasp else FAILS}
    for obj, want in (("brush", "lost"), ("pump", "stable")):
        if obj not in names:
            continue
        dists, note = _truth_row(schema, truth, obj)
        if note is None:
            continue
        big = [d for g, d in dists.items() if g != "small-precision"] or list(dists.values())
        mean = np.mean(big, axis=0)
        top = goal.states[int(np.argmax(mean))].name
        out[f"table7_{obj}"] = {"note": note, "truth_answer": top,
                                "verdict": HOLDS if top == want else FAILS}
    return out
