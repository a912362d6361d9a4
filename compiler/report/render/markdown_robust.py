"""Markdown of the report's verdict sections: "Does it hold?", the structure-ESS sensitivity
and the robustness of every finding over seeds × ESS × protocol.

Pure formatting of what :mod:`~graspaff.compiler.report.findings`,
:mod:`~graspaff.compiler.report.sensitivity`, :mod:`~graspaff.compiler.report.robustness`
and :mod:`~graspaff.compiler.report.provenance` computed; every verdict printed is the one
computed (the tests compare them).
"""

from __future__ import annotations

from graspaff.compiler.report.findings import (FAILS, HOLDS, NOT_COMPARABLE, is_thesis_schema,
                                               verdict_counts)
from graspaff.compiler.report.render.markdown_table import md_table, p_text
from graspaff.compiler.report.robustness import KNOBS, summarise_robustness
from graspaff.compiler.report.sensitivity import median_winner
from graspaff.compiler.report.findings import verdict_text

__all__ = ["holds_section", "protocol_text", "robustness_section", "robustness_summary",
           "sensitivity_section", "share_text"]

SYMBOL = {HOLDS: "✓", FAILS: "✗", NOT_COMPARABLE: "–"}


def protocol_text(proto: str, schema) -> str:
    """How a LOO protocol is named; "(thesis)" only on the thesis's own schema."""
    if proto == "once":
        return "structure once" + (" (thesis)" if is_thesis_schema(schema) else "")
    return "structure re-learned per fold"


def share_text(v: dict) -> str:
    """"7/10 (70 %)" for a robustness summary entry."""
    if not v["comparable"]:
        return "not comparable"
    return f"{v['holds']}/{v['comparable']} ({100 * v['share']:.0f} %)"


def robustness_summary(ctx) -> dict:
    if ctx.robustness is None:
        return {}
    return summarise_robustness(ctx.robustness)


def holds_section(ctx) -> str:
    rows_in = ctx.facts["holds"]
    if not rows_in:
        return ""
    mark = {HOLDS: "**holds**", FAILS: "**does not hold**", NOT_COMPARABLE: "not comparable"}
    fixed = ctx.facts.get("fixed_in_advance") or {}
    summ = robustness_summary(ctx)
    rows = []
    for h in rows_in:
        r = [h["finding"], h["thesis"], h["here"], mark[h["status"]], h["reason"]]
        if summ:
            r.append(share_text(summ[h["id"]]) if h["id"] in summ else "—")
        if fixed:
            fx = fixed.get(h["id"])
            r.append(f"yes: {fx['note']}; the truth's answer is {fx['truth_answer']}, so it "
                     f"{'holds' if fx['verdict'] == HOLDS else 'fails'} by construction"
                     if fx else "no")
        rows.append(r)
    c = verdict_counts(rows_in)
    lead = ("Each result the thesis reports, compared with *its own* number or answer (never with "
            "what it intended, e.g. the tailored grasp): holds / does not hold by the stated "
            "criterion, or not comparable with the reason. The thesis's numbers are printed "
            "beside ours and are not used by any computation. ")
    if fixed:
        nf = sum(1 for h in rows_in if h["id"] in fixed)
        nfail = sum(1 for h in rows_in if h["id"] in fixed and h["status"] == FAILS)
        lead += (f"**{nf} of these rows are fixed in advance by the simulator** (column \"fixed "
                 "in advance\"): its hand-set rows decide the recommended grasp or outcome for "
                 "those objects — mostly making the tailored grasp best, against the thesis — "
                 f"so {nfail} of the {c[FAILS]} \"does not hold\" say how the simulator was "
                 "written, not how the pipeline or a robot behaves. ")
    lead += ("On these simulated trials a \"holds\" is a recovery check (see the top)."
             if ctx.simulated else "The trials are not known to be simulated.")
    if summ:
        lead += (" \"Holds at\": the share of the robustness grid (section Robustness) where "
                 "the finding holds.")
    head = ["finding", "thesis", "here", "verdict", "reason",
            *(["holds at (seeds × ESS × protocol)"] if summ else []),
            *(["fixed in advance"] if fixed else [])]
    return (f"## Does it hold?\n\n{lead}\n\n**{verdict_text(rows_in, fixed, summ)}.**\n\n" +
            md_table(head, rows, "lllcl" + "r" * bool(summ) + "l" * bool(fixed)))


def sensitivity_section(ctx) -> str:
    sens = ctx.sensitivity
    if sens is None:
        return ""
    schema = ctx.data.schema
    grid = [f"{e:g}" for e in sens.grid]
    g = schema.goal
    out = ["## Sensitivity: structure ESS and cross-validation protocol",
           f"On the trials given: DP and K2 learned again at every structure ESS "
           f"({', '.join(grid)}; layering {'on' if ctx.learning.layering else 'off'}, EN is "
           "fixed), each evaluated with structures learned once on all trials and re-learned in "
           "every fold. DP+MCMC and BMA are not repeated here."]
    rows = []
    for proto in sens.protocols:
        for key, label in (("friedman", "Friedman p (DP, EN, K2)"), ("win", "lowest median KL"),
                           ("dp", f"DP parents of {g}"), ("k2", f"K2 parents of {g}")):
            cells = []
            for e in sens.grid:
                pt = sens.points[(e, proto)]
                cells.append(p_text(pt["friedman"][1], 3) if key == "friedman" else
                             median_winner(pt) if key == "win" else
                             ", ".join(pt["dp_parents" if key == "dp" else "k2_parents"]) or "∅")
            rows.append((f"{label}, {protocol_text(proto, schema)}", *cells))
    out.append(md_table(["structure ESS", *grid], rows, "l" + "c" * len(grid)))
    if sens.findings:
        rows = []
        for fid, text in sens.findings.items():
            for p in sens.protocols:
                rows.append((text, protocol_text(p, schema),
                             *[SYMBOL[sens.points[(e, p)]["status"].get(fid, NOT_COMPARABLE)]
                               for e in sens.grid]))
        out += ["Per thesis finding, protocol and structure ESS: ✓ holds, ✗ does not, – not "
                "comparable (one symbol per cell).",
                md_table(["finding", "protocol", *grid], rows, "ll" + "c" * len(grid))]
    return "\n\n".join(out)


def _knob_cell(v) -> str:
    if isinstance(v, str):
        return v
    lo, hi = v
    return f"{100 * lo:.0f} %" if lo == hi else f"{100 * lo:.0f}–{100 * hi:.0f} %"


def robustness_section(ctx) -> str:
    rob = ctx.robustness
    if rob is None:
        return ""
    plan, schema = rob.plan, ctx.data.schema
    summ = robustness_summary(ctx)
    pe = ", ".join("10 % of the training rows" if e is None else f"{e:g}" for e in plan.param_ess)
    n = len(plan.points())
    out = ["## Robustness: seeds × ESS × protocol",
           f"Every finding evaluated again at {n} settings: the trials given and "
           f"{plan.replicates} replicate data sets of the same design ({rob.source}) × structure "
           f"ESS {', '.join(f'{e:g}' for e in plan.structure_ess)} × parameter ESS {pe} × "
           f"protocol ({'; '.join(protocol_text(p, schema) for p in plan.protocols)}). "
           "\"Share\": the settings where it holds, of those where it is comparable. Per knob: "
           "the lowest–highest share over that knob's values; \"cannot vary\": the finding "
           "cannot change with that knob by construction (EN's structure is the schema's; an "
           "all-data finding does not use the folds; a structure-only finding does not use the "
           "parameters), so it is not counted as robust to it. Robust: holds at every setting; "
           "fragile: at some; never: at none."]
    rows = []
    for fid, text in rob.findings.items():
        v = summ[fid]
        rows.append((text, share_text(v), v["kind"], *[_knob_cell(v["knobs"][k]) for k in KNOBS]))
    out.append(md_table(["finding", "holds at", "kind", *[f"by {k}" for k in KNOBS]], rows,
                        "lrl" + "c" * len(KNOBS)))
    return "\n\n".join(out)
