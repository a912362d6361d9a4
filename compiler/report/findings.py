"""The thesis's own results, row by row, and whether this run reproduces each of them.

Every finding is checked against *what the thesis found* — its numbers, its rankings and its
"no"s — never against what the thesis intended (the tailored grasps of Table 2 are printed as
context only). Each row is marked

* ``holds``          — our result agrees with the thesis's by the stated criterion;
* ``does not hold``  — it disagrees;
* ``not comparable`` — the thesis gives nothing we can compare with, or this run cannot
  compute the quantity; the reason is given.

The comparison is only made for the thesis's own grasp schema, recognised by its schema
digest (:func:`is_thesis_schema`); on any other schema there is nothing to compare with and
:func:`thesis_findings` returns no rows. The thesis's numbers are printed beside ours and
never used to tune anything.
"""

from __future__ import annotations

import functools

import numpy as np

from graspaff.compiler.infer.views import stability_view
from graspaff.schema import default_schema
from graspaff.compiler.infer.affordances import influential_actions, outcome_summary

__all__ = ["FAILS", "HOLDS", "NOT_COMPARABLE", "ORDER", "REFERENCE_GRASPS", "THESIS",
           "THESIS_PDA", "THESIS_PEA", "THESIS_THREE", "grasp_scores", "hold_split",
           "is_thesis_schema", "thesis_findings", "verdict_counts", "verdict_text"]

HOLDS, FAILS, NOT_COMPARABLE = "holds", "does not hold", "not comparable"

# Table 2: the grasp each reference object was tailored for (context, not the reference).
REFERENCE_GRASPS = {"spindle": "large-power", "cube": "small-power",
                    "softball": "large-precision", "marker": "small-precision"}
# The thesis's own numbers (never used to tune anything).
THESIS = {
    "median_kl": {"DP": 4.37, "EN": 4.63, "K2": 5.08},
    "friedman_p": 0.01457,
    "table5": {"DP": (10, 5), "EN": (4, 5), "K2": (2, 1)},
    "uniform_share": {"K2": 0.047, "DP": 0.333, "EN": 0.762},
    "uncertainty_reduction": {"DP": 61.20, "EN": 57.49, "K2": 14.10},
    "k2_goal_parents": ("height", "grasp"),
    "edges": {"K2": 2, "EN": 6},
    "table7": {"brush": {"stable": (0.235, 0.077), "unstable": (0.289, 0.172), "lost": (0.476, 0.119)},
               "pump": {"stable": (0.840, 0.000), "unstable": (0.120, 0.030), "lost": (0.041, 0.030)}},
    "table12": {("DP", "all"): (-0.028, 0.178), ("EN", "all"): (0.004, 0.141),
                ("DP", "cv"): (-0.019, 0.081), ("EN", "cv"): (0.000, 0.013)},
    # 6.3.3: uniform PDA predictions under cross-validation (Table 11), of 21 objects
    "table11_uniform_pda": {"DP": 8, "EN": 16},
    # 6.3.3: with all data PEA and PDA give the same grasp (or PEA lies in PDA's tied set)
    "table10_congruent": {"DP": 20, "EN": 20},
}
# 6.3.1 (Figures 17, 18): the grasp the thesis's PDA recommends, with its probability.
THESIS_PDA = {
    ("DP", "marker"): ("small-power", "≈ 0.26"), ("DP", "softball"): ("large-precision", "≈ 0.24"),
    ("DP", "spindle"): ("large-power", "≈ 0.34"),
    ("DP", "cube"): ("large-power", "≈ 0.32; small precision ≈ 0.17"),
    ("EN", "marker"): ("small-power", "≈ 0.29"), ("EN", "spindle"): ("large-power", "≈ 0.38"),
    ("EN", "cube"): ("large-power", "≈ 0.29"),
    ("EN", "softball"): ("large-power", "0.2072; large precision 0.2055"),
}
# Tables 8 and 9: the grasp the thesis's PEA recommends, P(a | e, o).
THESIS_PEA = {
    ("DP", "marker"): ("small-power", "0.60"), ("DP", "softball"): ("large-precision", "0.48"),
    ("DP", "spindle"): ("large-power", "0.79"), ("DP", "cube"): ("large-power", "0.63"),
    ("EN", "marker"): ("small-power", "0.35"), ("EN", "softball"): ("large-power", "0.22"),
    ("EN", "spindle"): ("large-power", "0.59"), ("EN", "cube"): ("large-power", "0.36"),
}
# The report's networks in print order, and the three the thesis compared.
ORDER = ("DP", "DP+MCMC", "K2", "EN", "BMA")
THESIS_THREE = ("DP", "EN", "K2")
# Table 12: "the mean of the differences approaches zero" — read as |mean| ≤ this.
NEAR_ZERO = 0.05
TIE = 1e-9


@functools.lru_cache(maxsize=1)
def _thesis_digest() -> str:
    return default_schema().sha256()


def is_thesis_schema(schema) -> bool:
    """True for the thesis's grasp schema (same schema digest as the bundled one)."""
    return schema.sha256() == _thesis_digest()


def _grasp_axis(schema) -> int | None:
    return schema.index("grasp") if "grasp" in schema.names else None


def grasp_scores(aff: dict, schema, which: str) -> np.ndarray | None:
    """Per grasp, the affordance of its best action (thesis 6.3.1: "only the grasp type and
    the respectively higher probability of the probing movements is reported")."""
    g = _grasp_axis(schema)
    if g is None or g not in aff["keep"]:
        return None
    shape = [schema.cards[v] for v in aff["keep"]]
    arr = np.asarray(aff[which]).reshape(shape)
    k = list(aff["keep"]).index(g)
    other = tuple(a for a in range(len(shape)) if a != k)
    return arr.max(axis=other) if other else arr


def verdict_counts(rows) -> dict[str, int]:
    """How many rows hold, do not hold, are not comparable."""
    out = {HOLDS: 0, FAILS: 0, NOT_COMPARABLE: 0}
    for r in rows:
        out[r["status"]] += 1
    return out


def hold_split(rows, fixed: dict | None = None, robustness: dict | None = None) -> dict[str, int]:
    """The rows that hold, split by why a reader may trust them: ``fixed`` (decided in
    advance by the simulator's hand-set rows: ``fixed``, :func:`~graspaff.compiler.report.
    provenance.fixed_in_advance`), ``robust`` (holds at every point of the robustness grid),
    ``fragile`` (at some points only, or none), ``unchecked`` (no robustness run for it)."""
    out = {"fixed": 0, "robust": 0, "fragile": 0, "unchecked": 0}
    for r in rows:
        if r["status"] != HOLDS:
            continue
        if fixed and r["id"] in fixed:
            out["fixed"] += 1
        elif robustness and robustness.get(r["id"], {}).get("kind") in ("robust", "fragile", "never"):
            out["robust" if robustness[r["id"]]["kind"] == "robust" else "fragile"] += 1
        else:
            out["unchecked"] += 1
    return out


def verdict_text(rows, fixed: dict | None = None, robustness: dict | None = None) -> str:
    """``24 hold (6 robust, 6 fragile, 12 fixed in advance by the simulator), 3 do not hold,
    1 not comparable``: the counts with the holds split (:func:`hold_split`)."""
    c, h = verdict_counts(rows), hold_split(rows, fixed, robustness)
    parts = [f"{h['robust']} robust (at every robustness setting)" if robustness else "",
             f"{h['fragile']} fragile (at some settings only)" if robustness else "",
             f"{h['fixed']} fixed in advance by the simulator" if fixed else "",
             f"{h['unchecked']} not checked for robustness" if h["unchecked"] and robustness else ""]
    parts = [p for p in parts if p]
    split = f" ({', '.join(parts)})" if parts and c[HOLDS] else ""
    return (f"{c[HOLDS]} hold{split}, {c[FAILS]} do not hold, "
            f"{c[NOT_COMPARABLE]} not comparable")


def thesis_findings(f: dict, dp_model, schema) -> None:
    """Add Table 7 (``table7``), the reference objects (``reference``) and the verdicts
    (``holds``: a list of rows, empty unless ``schema`` is the thesis's) to the facts ``f``;
    ``dp_model`` is the DP network fitted on all data."""
    if not is_thesis_schema(schema):
        f["table7"], f["reference"], f["holds"] = {}, {}, []
        return
    f["table7"] = _table7(dp_model, schema)
    f["reference"] = _reference(f, schema)
    f["holds"] = findings_rows(f, schema)


def _table7(model, schema) -> dict:
    """Table 7: brush and pump, DP network, over the large/small power and large precision grasps."""
    g = _grasp_axis(schema)
    stab = stability_view(model)
    grasps = [schema.variable("grasp").code_of(n) for n in ("large-power", "small-power", "large-precision")]
    acts = tuple(slice(0, schema.cards[v]) for v in schema.action_vars)
    keep = influential_actions(stab, schema) or tuple(schema.action_vars)
    out = {}
    for obj in ("brush", "pump"):
        block = stab[schema.catalog_object(obj).features + acts]
        # average the axes that have no influence away, then pick the chosen grasps
        drop = tuple(k for k, v in enumerate(schema.action_vars) if v not in keep)
        red = block.mean(axis=drop, keepdims=True) if drop else block
        codes = np.array(np.unravel_index(np.arange(int(np.prod(red.shape[:-1]))), red.shape[:-1])).T
        gk = list(schema.action_vars).index(g)
        idx = [i for i, c in enumerate(codes) if c[gk] in grasps]
        mean, std = outcome_summary(red.reshape(-1, red.shape[-1]), idx)
        out[obj] = {s: (float(mu), float(sd)) for s, mu, sd in
                    zip(schema.variable(schema.goal).state_names, mean, std)}
    return out


def _reference(f: dict, schema) -> dict:
    """Recommended grasp (PDA and PEA, grasp level) for the Table 2 reference objects."""
    gstates = schema.variable("grasp").state_names
    out = {}
    for m in ORDER:
        if m not in f["aff_all"]:
            continue
        rows = dict(f["aff_all"][m])
        for obj, tailored in REFERENCE_GRASPS.items():
            aff = rows.get(obj)
            pd_g = grasp_scores(aff, schema, "pda") if aff else None
            pe_g = grasp_scores(aff, schema, "pea") if aff else None
            if pd_g is None or pe_g is None:
                continue
            out[(m, obj)] = {
                "tailored": tailored,
                "pda_grasp": gstates[int(np.argmax(pd_g))], "pda_prob": float(pd_g.max()),
                "pea_grasp": gstates[int(np.argmax(pe_g))], "pea_prob": float(pe_g.max()),
                "pda_tied": [gstates[i] for i in np.flatnonzero(pd_g >= pd_g.max() - TIE)],
                "pea_tied": [gstates[i] for i in np.flatnonzero(pe_g >= pe_g.max() - TIE)],
                "pda_by_grasp": dict(zip(gstates, pd_g.tolist())),
                "pea_by_grasp": dict(zip(gstates, pe_g.tolist())),
            }
    return out


def _row(key, finding, thesis, here, status, reason) -> dict:
    return {"id": key, "finding": finding, "thesis": thesis, "here": here, "status": status,
            "holds": status == HOLDS, "reason": reason}


def _nan(x) -> bool:
    return x is None or x != x


def _name(state: str) -> str:
    return state.replace("-", " ")


def findings_rows(f: dict, schema) -> list[dict]:
    """Every finding of the thesis with its number, ours, the verdict and the reason.

    Needs the facts of the thesis's three networks (DP, EN, K2): ``median_kl``, ``edges``,
    ``goal_parents``, ``uniform_share``, ``friedman_three``, ``table5_three``, ``aff_all``,
    ``aff_cv``, ``table12``, ``table7``, ``reference``.
    """
    out = []
    med = f["median_kl"]
    th = THESIS["median_kl"]
    here = ", ".join(f"{m} {med[m]:.2f}" for m in THESIS_THREE)
    dp_best = med["DP"] < min(med["EN"], med["K2"])
    out.append(_row("kl_dp_best", "DP has the lowest median KL under leave-one-object-out (5.2)",
                    "DP 4.37 < EN 4.63 < K2 5.08", here, HOLDS if dp_best else FAILS,
                    "our DP median is the lowest of the three" if dp_best else
                    f"our lowest median is {min(THESIS_THREE, key=lambda m: med[m])}'s"))
    order = sorted(THESIS_THREE, key=lambda m: med[m])
    same = order == sorted(th, key=th.get) and len({med[m] for m in THESIS_THREE}) == 3
    out.append(_row("kl_order", "Median KL order DP < EN < K2 (5.2)", "DP < EN < K2",
                    " < ".join(order), HOLDS if same else FAILS,
                    "same order" if same else "our order (ties count as different) differs"))
    p = f["friedman_three"][1]
    out.append(_row("friedman", "Friedman test: significant difference between DP, EN, K2 (5.2)",
                    "p < 0.01457", "p undefined (all tied)" if _nan(p) else f"p = {p:.4g}",
                    NOT_COMPARABLE if _nan(p) else (HOLDS if p < 0.05 else FAILS),
                    "the statistic is undefined" if _nan(p) else
                    ("p < 0.05" if p < 0.05 else "p ≥ 0.05: no significant difference")))
    t5 = f["table5_three"]
    best = max(THESIS_THREE, key=lambda m: t5[m][0])
    unique = sum(t5[m][0] == t5[best][0] for m in THESIS_THREE) == 1
    ok = best == "DP" and unique
    out.append(_row("table5", "Table 5: DP is strictly best on the most objects",
                    "DP 10, EN 4, K2 2 objects", ", ".join(f"{m} {t5[m][0]}" for m in THESIS_THREE),
                    HOLDS if ok else FAILS, "DP has the most strict wins" if ok else
                    "another network has as many or more strict wins"))
    us = f["uniform_share"]
    here = ", ".join(f"{m} {100 * us[m]:.1f} %" for m in THESIS_THREE)
    ok = us["EN"] > max(us["DP"], us["K2"])
    out.append(_row("uniform_en", "EN gives the most all-uniform held-out objects (5.2)",
                    "K2 4.7 %, DP 33.3 %, EN 76.2 %", here, HOLDS if ok else FAILS,
                    "EN's share is the largest" if ok else "EN's share is not the largest"))
    ok = us["K2"] < min(us["DP"], us["EN"])
    out.append(_row("uniform_k2", "K2 gives the fewest all-uniform held-out objects (5.2)",
                    "K2 4.7 %", here, HOLDS if ok else FAILS,
                    "K2's share is the smallest" if ok else "K2's share is not the smallest"))
    edges = f["edges"]
    ok = edges["K2"] < min(edges["DP"], edges["EN"])
    out.append(_row("k2_sparsest", "K2 gives the sparsest network (4.3.2)", "K2: 2 edges",
                    ", ".join(f"{m} {edges[m]}" for m in THESIS_THREE) + " edges",
                    HOLDS if ok else FAILS, "fewest edges" if ok else "not the fewest edges"))
    k2p = tuple(f["goal_parents"]["K2"])
    ok = set(k2p) == set(THESIS["k2_goal_parents"])
    out.append(_row("k2_parents", f"K2's parents of {schema.goal} (4.3.2)", "height, grasp",
                    ", ".join(k2p) or "none", HOLDS if ok else FAILS,
                    "same parent set" if ok else "a different parent set"))
    out.append(_row("uncertainty", "Uncertainty removed: DP 61.2 % > EN 57.5 % > K2 14.1 % (4.4)",
                    "DP 61.20 %, EN 57.49 %, K2 14.10 %", "see section 4.4", NOT_COMPARABLE,
                    "the thesis does not define its per-network percentage; ours is printed "
                    "in 4.4 without a verdict"))
    out += _table7_rows(f)
    out += _reference_rows(f)
    out += _table12_rows(f)
    out += _table10_11_rows(f)
    return out


def _table7_rows(f: dict) -> list[dict]:
    t7, out = f.get("table7") or {}, []
    for obj, want in (("brush", "lost"), ("pump", "stable")):
        th = THESIS["table7"][obj][want][0]
        if obj not in t7:
            out.append(_row(f"table7_{obj}", f"Table 7: the most common outcome for the {obj} is "
                            f"{want}", f"{want} {th:.3f}", "—", NOT_COMPARABLE,
                            f"no {obj} in the catalog"))
            continue
        means = {s: v[0] for s, v in t7[obj].items()}
        top = max(means, key=means.get)
        out.append(_row(f"table7_{obj}", f"Table 7: the most common outcome for the {obj} is "
                        f"{want} (DP, large/small power and large precision grasps)",
                        f"{want} {th:.3f}", f"{top} {means[top]:.3f}",
                        HOLDS if top == want else FAILS,
                        f"our most likely outcome is {top}"))
    if {"brush", "pump"} <= set(t7):
        sd = {o: float(np.mean([v[1] for v in t7[o].values()])) for o in ("brush", "pump")}
        ok = sd["brush"] > sd["pump"]
        out.append(_row("table7_spread", "Table 7: more variation across grasps for the brush "
                        "than for the pump (mean STD)", "brush 0.123 > pump 0.020",
                        f"brush {sd['brush']:.3f}, pump {sd['pump']:.3f}", HOLDS if ok else FAILS,
                        "brush varies more" if ok else "the pump varies as much or more"))
    return out


def _reference_rows(f: dict) -> list[dict]:
    ref, out = f.get("reference") or {}, []
    for which, table, source in (("pda", THESIS_PDA, "6.3.1, Fig. 17/18"),
                                 ("pea", THESIS_PEA, "Tables 8/9")):
        for (m, obj), (grasp, num) in table.items():
            label = f"{obj} ({m}, {which.upper()}): recommended grasp ({source})"
            r = ref.get((m, obj))
            tailored = _name(REFERENCE_GRASPS[obj])
            thesis = f"{_name(grasp)} ({num}); tailored: {tailored}"
            if r is None:
                out.append(_row(f"{which}_{m}_{obj}", label, thesis, "—", NOT_COMPARABLE,
                                f"no {obj} in the catalog, or no grasp variable"))
                continue
            tied = r[f"{which}_tied"]
            here = " = ".join(_name(g) for g in tied) + f" ({r[f'{which}_prob']:.3f})"
            ok = grasp in tied
            reason = (f"ours is the thesis's {_name(grasp)}" if ok else
                      f"the thesis found {_name(grasp)}, ours is {_name(tied[0])}")
            if len(tied) > 1 and ok:
                reason += " (tied with another grasp)"
            out.append(_row(f"{which}_{m}_{obj}", label, thesis, here, HOLDS if ok else FAILS, reason))
    return out


def _table12_rows(f: dict) -> list[dict]:
    out, t12 = [], f["table12"]
    for (m, setting), (mean, std) in THESIS["table12"].items():
        ours = t12.get((m, setting))
        label = (f"Table 12: mean PEA − PDA difference near zero (|mean| ≤ {NEAR_ZERO}), {m}, "
                 f"{'all data' if setting == 'all' else 'cross validation'}")
        if ours is None or _nan(ours["mean"]):
            out.append(_row(f"table12_{m}_{setting}", label, f"{mean:+.3f} (STD {std:.3f})", "—",
                            NOT_COMPARABLE, "no object where PEA and PDA agree"))
            continue
        ok = abs(ours["mean"]) <= NEAR_ZERO
        sd = "—" if _nan(ours["std"]) else f"{ours['std']:.3f}"
        out.append(_row(f"table12_{m}_{setting}", label, f"{mean:+.3f} (STD {std:.3f})",
                        f"{ours['mean']:+.3f} (STD {sd}, {ours['n']} objects)",
                        HOLDS if ok else FAILS,
                        "near zero" if ok else f"|{ours['mean']:+.3f}| > {NEAR_ZERO}: PEA and PDA "
                                               "differ systematically here"))
    for m in ("DP", "EN"):
        a, c = t12.get((m, "all")), t12.get((m, "cv"))
        tha, thc = THESIS["table12"][(m, "all")][1], THESIS["table12"][(m, "cv")][1]
        label = f"Table 12: the STD is larger with all data than under cross validation, {m}"
        if not a or not c or _nan(a["std"]) or _nan(c["std"]):
            out.append(_row(f"table12_std_{m}", label, f"{tha:.3f} > {thc:.3f}", "—",
                            NOT_COMPARABLE, "a STD needs two agreeing objects"))
            continue
        ok = a["std"] > c["std"]
        out.append(_row(f"table12_std_{m}", label, f"{tha:.3f} > {thc:.3f}",
                        f"{a['std']:.3f} vs {c['std']:.3f}", HOLDS if ok else FAILS,
                        "larger with all data" if ok else "not larger with all data"))
    return out


def _table10_11_rows(f: dict) -> list[dict]:
    out = []
    uni = {m: sum(1 for _, a in f["aff_cv"][m] if a["pda_uniform"]) for m in ("DP", "EN")}
    ok = uni["EN"] > uni["DP"]
    out.append(_row("table11_uniform", "Table 11: under cross validation EN gives more uniform "
                    "PDAs than DP (6.3.3)", "DP 8, EN 16 objects",
                    f"DP {uni['DP']}, EN {uni['EN']} objects", HOLDS if ok else FAILS,
                    "EN has more" if ok else "EN has as many or fewer"))
    for m in ("DP", "EN"):
        rows = f["aff_all"][m]
        n = len(rows)
        cong = sum(1 for _, a in rows if a["pea_best"][0] in a["pda_best"])
        th = THESIS["table10_congruent"][m]
        ok = cong >= 0.9 * n
        out.append(_row(f"table10_congruent_{m}", f"Table 10: with all data PEA and PDA agree for "
                        f"nearly every object (≥ 90 %), {m}", f"{th} of 21",
                        f"{cong} of {n}", HOLDS if ok else FAILS,
                        "PEA's action is PDA's (or in its tied set)" if ok else
                        "PEA and PDA disagree for more than 10 % of the objects"))
    return out
