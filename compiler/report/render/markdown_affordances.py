"""The affordance section of ``report.md`` (thesis 6.3): Tables 7–12 over the networks
evaluated, the thesis's columns beside ours on its own schema."""

from __future__ import annotations

from graspaff.compiler.report.findings import REFERENCE_GRASPS, THESIS, THESIS_PEA
from graspaff.compiler.report.render.markdown_table import (md_table, net_format as _f,
                                                     networks as _nets, thesis as _thesis)
from graspaff.compiler.infer.affordances import action_codes
from graspaff.compiler.report.thesis_tables import compare_rows

__all__ = ["affordances_section"]


def _action_text(schema, aff: dict, which: str) -> str:
    """The best action(s) by state name over the kept action variables; "ALL" if all tie."""
    best, keep = aff[f"{which}_best"], aff["keep"]
    if len(best) == len(aff[which]) and len(best) > 1:
        return "ALL"
    return "; ".join(" / ".join(schema.variables[v].states[c].name
                                for v, c in zip(keep, action_codes(schema, i, keep))) for i in best)


def _aff_cell(schema, aff: dict) -> tuple[str, str, str, str]:
    return (_action_text(schema, aff, "pea"), f"{aff['pea_prob']:.4f}",
            _action_text(schema, aff, "pda"), f"{aff['pda_prob']:.4f}")


def affordances_section(ctx) -> str:
    """Tables 7–12 and the affordance figures."""
    f, s = ctx.facts, ctx.data.schema
    thesis = _thesis(ctx)
    goal_state = s.variable(s.goal).states[s.goal_state].name
    out = ["## Affordances (6.3)",
           f"PDA: the distribution over actions of eq. 4 from the predicted {s.goal} (weights "
           + ", ".join(f"{st.name} {w:g}" for st, w in zip(s.variable(s.goal).states, s.weights))
           + f"); PEA: P(action | object, {s.goal} = {goal_state}) (eq. 5) with the action prior "
           f"P(a) **{ctx.settings['pea_prior']}**"
           + (" — as the shipped tables answer it." if ctx.settings["pea_prior"] ==
              ctx.settings["pea_prior_build"] else
              f" — changed for this report; the shipped tables use {ctx.settings['pea_prior_build']}.")
           + (" The thesis's PEA used the network's own P(a) (the design's action frequencies, "
              "`--pea-prior design`), which moves Table 12 and EN's probe choices."
              if thesis and ctx.settings["pea_prior"] != "design" else "")]
    if thesis and f["table7"]:
        rows = []
        for st in s.variable(s.goal).state_names:
            r = [st]
            for obj in ("brush", "pump"):
                mu, sd = f["table7"][obj][st]
                th = THESIS["table7"][obj].get(st, (float("nan"),) * 2)
                r += [f"{mu:.3f}", f"{sd:.3f}", f"{th[0]:.3f} / {th[1]:.3f}"]
            rows.append(r)
        out += ["### Table 7: outcome means and STDs, DP network (large/small power, large "
                "precision grasps)",
                md_table(["Outcome", "brush mean", "brush STD", "thesis mean / STD", "pump mean",
                          "pump STD", "thesis mean / STD"], rows, "lrrrrrr")]
    ref = f["reference"]
    for m, num in (("DP", 8), ("EN", 9), ("BMA", None)):
        rows = []
        for o, t in REFERENCE_GRASPS.items():
            r = ref.get((m, o))
            if not r:
                continue
            th = THESIS_PEA.get((m, o))
            rows.append((o, r["pea_grasp"], f"{r['pea_prob']:.2f}",
                         f"{th[0]} ({th[1]})" if th else "—", t, r["pda_grasp"], f"{r['pda_prob']:.3f}"))
        if rows:
            title = f"### Table {num}: grasps recommended by PEA for the {m} network" if num else \
                f"### Grasps recommended for the {m} network"
            out += [title, md_table(["object", "our PEA grasp", "P(a | e, o)", "thesis's PEA grasp",
                                     "tailored grasp (Table 2)", "our PDA grasp", "PDA P(a | o)"],
                                    rows, "llrlllr")]
    if thesis and ref:
        out.append("The thesis's \"matches?\" column compared its grasp with the tailored one; "
                   "here the tailored grasp is shown for context only and the verdicts in \"Does "
                   "it hold?\" compare with the thesis's own grasp.")
    for setting, num, title in (("all", 10, "based on all available data"),
                                ("cv", 11, "obtained with cross validation")):
        out.append(f"### Table {num}: affordances {title}")
        for pair in _pairs(ctx):
            tabs = [dict(f[f"aff_{setting}"][m]) for m in pair]
            rows = [(o, *[c for t in tabs for c in _aff_cell(s, t[o])]) for o in tabs[0]]
            keep = "; ".join(f"{m} over {', '.join(f['keep'][m]) or 'all actions'}" for m in pair)
            out += [f"Actions by state name over the influential action variables ({keep}); "
                    "\"ALL\": every action ties.",
                    md_table(["object", *[c for m in pair for c in (f"{m} PEA", "P", f"{m} PDA", "P")]],
                             rows, "l" + "lrlr" * len(pair))]
        if thesis and {"DP", "EN"} <= set(_nets(ctx)):
            rows, counts = compare_rows(f, s, setting)
            agree = ", ".join(f"{m} {w.upper()} {a}/{n}" for (m, w), (a, n) in counts.items())
            out += [f"The thesis's Table {num}, its codes written as state names, and whether "
                    "our cell above agrees (✓: the two sets of best actions share an action; a DP "
                    f"cell naming a grasp stands for both probes). Agreement: {agree}.",
                    md_table(["object", "thesis DP PEA", "", "thesis DP PDA", "", "thesis EN PEA",
                              "", "thesis EN PDA", ""], rows, "llclclclc")]
    rows = []
    for m in _nets(ctx):
        for setting, label in (("all", "all data"), ("cv", "cross validation")):
            t = f["table12"][(m, setting)]
            th = THESIS["table12"].get((m, setting)) if thesis else None
            rows.append((f"{m} {label}", _f(t["mean"], 3), _f(t["std"], 3), t["n"],
                         *([f"{th[0]:.3f} / {th[1]:.3f}" if th else "—"] if thesis else []),
                         _f(t["mean_pea"], 4), f"{t['baseline']:.3f}"))
    out += ["### Table 12: PEA − PDA probability differences",
            "Over objects whose PEA action equals the PDA action or lies in its tied set. The last "
            "two columns: mean PEA probability over those objects with a non-uniform PDA, and the "
            "random baseline (6.3.3).",
            md_table(["", "Mean", "Std", "objects", *(["thesis mean / std"] if thesis else []),
                      "mean PEA", "baseline"], rows)]
    out += [f"![{c}]({p})" for c, p in ctx.figures if "affordances" in p]
    if not s.catalog:
        out.append(f"No affordance figures: schema {s.name!r} names no catalog objects "
                   "(its `[objects]` table), and the figures draw one panel per object.")
    return "\n\n".join(out)


def _pairs(ctx) -> list[tuple[str, ...]]:
    """Tables 10 and 11 side by side: DP beside EN, DP+MCMC beside BMA (the thesis's
    pairing), over the networks evaluated; K2 is not in them, as in the thesis."""
    nets = [m for m in ("DP", "EN", "DP+MCMC", "BMA") if m in _nets(ctx)] or list(_nets(ctx))
    if len(nets) == 4:
        return [("DP", "EN"), ("DP+MCMC", "BMA")]
    return [tuple(nets[k:k + 2]) for k in range(0, len(nets), 2)]
