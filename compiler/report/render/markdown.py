"""Markdown for the report: thesis-shaped tables from a :class:`~graspaff.compiler.report.assemble.ReportContext`.

Pure formatting — every number was computed in :mod:`graspaff.compiler.report.assemble` and
:mod:`graspaff.compiler.report.findings`. Tables keep the thesis's layout (rows, columns,
1-based codes, action ``g,p`` notation, "ALL" for uniform PDA) so the two can be read side
by side.
"""

from __future__ import annotations

from typing import Sequence

from graspaff.compiler.report.findings import THESIS
from graspaff.compiler.evaluate.loo import KL_TIE
from graspaff.compiler.report.render.markdown_robust import (holds_section, protocol_text,
                                                      robustness_section, robustness_summary,
                                                      sensitivity_section, share_text)
from graspaff.compiler.report.render.markdown_affordances import affordances_section
from graspaff.compiler.report.render.markdown_table import (md_table, net_format as _f, networks as _nets,
                                                     p_text, thesis as _thesis,
                                                     thesis_three as _three)
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.compiler.report.sensitivity import friedman_range
from graspaff.compiler.report.findings import verdict_text

__all__ = ["md_table", "render"]


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def render(ctx) -> str:
    """The whole ``report.md``."""
    parts = [_head(ctx), _skipped(ctx), _headline(ctx), _structures(ctx), _mcmc(ctx), _links(ctx),
             _prediction(ctx), _calibration(ctx), affordances_section(ctx), holds_section(ctx),
             robustness_section(ctx), sensitivity_section(ctx), _files(ctx)]
    return "\n\n".join(p for p in parts if p) + "\n"


_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}


def _skipped(ctx) -> str:
    """One line per section left out (what, why, what brings it back); nothing if none."""
    rows = getattr(ctx, "skipped", [])
    if not rows:
        return ""
    return "## Left out\n\n" + "\n".join(f"- {section}: left out — {why}." for section, why in rows)


def _head(ctx) -> str:
    s, d, st, ls = ctx.data.schema, ctx.data, ctx.settings, ctx.learning
    objs = len({o for o in d.objects if o})
    # against what a default build of these trials uses, its plan's DP+MCMC bound included
    build = DEFAULT_SETTINGS.replace(
        mcmc_max_samples=st.get("mcmc_max_samples_build", DEFAULT_SETTINGS.mcmc_max_samples))
    diff = ls.differences(build)
    if st["pea_prior"] != st["pea_prior_build"]:
        diff = {**diff, "pea_prior": (st["pea_prior"], st["pea_prior_build"])}
    same = ("These are the learning settings `graspaff build` uses by default, so the networks "
            "evaluated here are the ones a default build ships."
            if not diff else
            "Differs from the default `graspaff build` settings in: " +
            ", ".join(f"{k} = {a} (build: {b})" for k, (a, b) in sorted(diff.items())) +
            " — the networks evaluated here are not exactly those a default build ships.")
    title = ("# graspaff report: the thesis's evaluation on this trial set" if _thesis(ctx) else
             f"# graspaff report: evaluation of the `{s.name}` networks")
    lines = [title, ""]
    if ctx.simulated and _thesis(ctx):
        lines += ["> **What agreement means here.** These trials are *simulated*, and the "
                  "simulator's ground truth was written from the thesis's findings (its parents of "
                  f"{s.goal} are the thesis's DP parents; hand-set rows carry the dvd/cube, pump, "
                  "brush and tailored-grasp results). A finding that holds on them shows that the "
                  "pipeline *recovers* what was put into the data — a recovery check — not that "
                  "the thesis's results replicate. Only real robot trials can replicate them. "
                  "Where a hand-set row decides a finding in advance — mostly by making the "
                  "tailored grasp best, against the thesis — \"Does it hold?\" says so in its "
                  "column \"fixed in advance\".", ""]
    elif ctx.simulated:
        lines += ["> These trials are simulated: agreement with the generating distribution is a "
                  "recovery check of the pipeline.", ""]
    lines += [
        f"Data: `{ctx.data_label}` — {d.n_rows} trials, {objs} objects, schema `{s.name}` "
        f"(schema sha256 {s.sha256()[:12]}…; trials sha256 {d.sha256()[:12]}…). Goal: "
        f"**{s.goal}**, desired state "
        f"**{s.variable(s.goal).states[s.goal_state].name}**. Seed {st['seed']}.",
        "",
        f"Learning settings: structure score BDeu ESS {ls.structure_ess:g}; layering "
        f"{'on' if ls.layering else 'off'}; parameters BDeu posterior mean, ESS {st['ess']}; "
        f"DP+MCMC {ls.mcmc_chains} chains of ≥ {ls.mcmc_samples} samples after {ls.mcmc_burn_in} "
        f"burn-in, doubled until the between-chain spread of every edge frequency is below "
        f"{ls.mcmc_tol:g} (at most {ls.mcmc_max_samples} per chain); BMA keeps the most frequent "
        f"sampled DAGs up to {100 * st['bma_mass']:.0f} % of the sample mass (at most "
        f"{st['bma_max_members']}); PEA's action prior P(a) {st['pea_prior']} (eq. 5; "
        f"`graspaff build` ships {st['pea_prior_build']} for this schema). {same}",
        "",
        ("Evaluation: in leave-one-object-out cross-validation every structure is learned "
         "again from the trials of the other objects (stricter than the thesis). "
         if st["relearn"] else
         "Evaluation as in the thesis (5.1): structures learned once from all trials; in "
         "leave-one-object-out cross-validation the parameters of every structure are re-fitted "
         "on the trials of the other objects (the sensitivity section repeats it with structures "
         "re-learned per fold). ") +
        f"KL(P‖Q) in **bits** (log₂), P the held-out MLE of {s.goal}, Q the prediction, summed "
        "over the object's actions." + (" The thesis does not state its unit; it most likely "
        "used nats (MATLAB's natural log), so Table 4 also gives our medians in nats (× ln 2 = "
        "0.693) beside its numbers." if _thesis(ctx) else "")]
    return "\n".join(lines)


def _headline(ctx) -> str:
    f = ctx.facts
    out = ["## Headline", ""]
    p1 = f["friedman_three"][1]
    sens = ctx.sensitivity
    if _thesis(ctx):
        text = verdict_text(f["holds"], f.get("fixed_in_advance"), robustness_summary(ctx))
        out.append(f"- Thesis findings checked row by row: **{text}** (section \"Does it hold?\").")
    three = _three(ctx)
    if three:
        lo = min(f["median_kl"][m] for m in three)
        best = " = ".join(m for m in three if f["median_kl"][m] <= lo + KL_TIE)
        out.append(f"- Lowest median held-out KL of {', '.join(three)}: {best}; Friedman p = "
                   f"{p_text(p1)} (structure learned once; ties within the stated tolerance "
                   "ranked as ties).")
    if sens is not None:
        e0 = ctx.learning.structure_ess
        for proto in sens.protocols:
            pt = sens.points.get((float(e0), proto))
            lo, hi = friedman_range(sens, proto)
            here = f"p = {p_text(pt['friedman'][1])} at ESS {e0:g}; " if pt else ""
            out.append(f"- Friedman p, {_proto(ctx, proto)}: {here}{p_text(lo, 3)} – {p_text(hi, 3)} over the "
                       f"structure ESS grid {', '.join(f'{e:g}' for e in sens.grid)}.")
    summ = robustness_summary(ctx)
    if summ:
        rob = ctx.robustness
        n = len(rob.plan.points())
        for kind, label in (("robust", "**Robust** (hold at every one of the {n} settings of "
                             "seeds × ESS × protocol)"),
                            ("fragile", "**Hang on the setting** (hold at some settings only)"),
                            ("never", "Never hold at any setting")):
            ids = [fid for fid, v in summ.items() if v["kind"] == kind]
            items = []
            for fid in ids:
                fixed = [k for k, v in summ[fid]["knobs"].items() if v == "cannot vary"]
                items.append(f"{rob.findings[fid]} [{share_text(summ[fid])}"
                             + (f"; cannot vary with {', '.join(fixed)}" if fixed else "") + "]")
            out.append(f"- {label.format(n=n)}: " + ("; ".join(items) or "none") + ".")
    cal = f["calibration"]
    nets = [m for m in _nets(ctx) if m in cal]

    def best(key):
        lo = min(cal[m][key] for m in nets)
        return " = ".join(m for m in nets if cal[m][key] <= lo + 1e-12)
    out.append(f"- Best held-out log loss: {best('log_loss')}; best Brier score: {best('brier')} "
               "(section Calibration).")
    mc = f["mcmc"]
    if mc is None:
        return "\n".join(out)
    out.append(f"- DP+MCMC: {mc['chains']} chains × {mc['samples_per_chain']} samples, largest "
               f"between-chain spread {mc['max_spread']:.4f} — " +
               ("converged." if mc["converged"] else
                "**not converged: the bound on samples per chain was hit**." if mc["bound_hit"]
                else "fixed sample size, no convergence target."))
    return "\n".join(out)


def _proto(ctx, p: str) -> str:
    return protocol_text(p, ctx.data.schema)


def _structures(ctx) -> str:
    f, s = ctx.facts, ctx.data.schema
    rows = [(m, f["edges"][m], ", ".join(f["goal_parents"][m]) or "—") for m in f["edges"]]
    b = f["bma"]
    if b is not None:
        rows.append(("BMA", f"{b['members']} DAGs", f"{b['distinct_dags']} distinct sampled, "
                     f"{100 * b['covered_mass']:.1f} % of the samples kept"))
    fams = "; ".join(f"{{{', '.join(k) or '∅'}}} {100 * v:.1f} %" for k, v in f["goal_family_posterior"])
    table = "## Structures (4.3)\n\n" + md_table(["network", "edges", f"parents of {s.goal}"], rows, "lrl")
    if f["mcmc"] is None:
        return table
    return (table + f"\n\nDP+MCMC posterior of {s.goal}'s parent set (share of samples): {fams}. "
            "Where the sampled DAGs agree on it and differ only in edges the interventional "
            "trials cannot inform (between chosen variables, or into them), BMA predicts like "
            "DP whenever the object is fully known, and differs only where features are unknown.")


def _mcmc(ctx) -> str:
    mc, names = ctx.facts["mcmc"], ctx.data.schema.names
    spread = mc["spread"] if mc is not None else None
    if spread is None:
        return ""
    rows = [(f"{names[j]} → {names[i]}", f"{ctx.structures['DP+MCMC'].edges[j][i]:.4f}",
             f"{spread[j][i]:.4f}")
            for j in range(len(names)) for i in range(len(names))
            if j != i and (spread[j][i] > 0 or ctx.structures["DP+MCMC"].edges[j][i] > 0)]
    rows.sort(key=lambda r: -float(r[2]))
    rounds = ", ".join(f"{r[0]}: {r[1]:.4f}" + (f" ({r[2]:.4f} from exact)" if len(r) > 2 and r[2] is not None else "")
                       for r in mc["rounds"] or [])
    status = ("converged: every spread is below the target" if mc["converged"] else
              "NOT converged: the bound on samples per chain was hit; the frequencies below are "
              "uncertain by about the spread shown" if mc["bound_hit"] else
              "fixed sample size (no target)")
    return ("## DP+MCMC convergence\n\n"
            f"{mc['chains']} chains with their own seeds from dispersed starts (the DP's MAP DAG, "
            "the empty graph, random DAGs), so a stuck chain shows as spread; spread = largest "
            "minus smallest chain estimate of an allowed edge's frequency; where the edge mask "
            "is acyclic the pooled frequencies are also compared with the exact uniform-prior "
            f"marginals. Target < {mc['tol']}; samples per "
            f"chain and largest spread after each round: {rounds}. **{status}** (largest: "
            f"{mc['worst_edge']}, {mc['max_spread']:.4f}).\n\n" +
            (md_table(["edge", "pooled frequency", "between-chain spread"], rows[:40], "lrr")
             + (f"\n\n({len(rows) - 40} more edges with a smaller spread in `report.json`.)"
                if len(rows) > 40 else "")
             if rows else "No edge was ever sampled."))


def _links(ctx) -> str:
    f = ctx.facts
    rows = []
    for m, links in f["link_strengths"].items():
        for parent, child, bits, pct in links:
            rows.append((m, f"{parent} → {child}", f"{bits:.4f}", f"{pct:.1f} %"))
    t1 = md_table(["network", "edge", "I(X;Y|Z) bits", "% of H(Y|Z)"], rows, "llrr")
    ur = f["uncertainty_reduction"]
    sums = {m: sum(l[3] for l in links if l[1] == ctx.data.schema.goal)
            for m, links in f["link_strengths"].items()}
    rows2 = [(m, f"{ur[m]:.1f} %", f"{sums[m]:.1f} %" if m in sums else "—",
              f"{THESIS['uncertainty_reduction'][m]:.2f} %" if m in THESIS["uncertainty_reduction"] else "—")
             for m in _nets(ctx) if m in ur]
    g = ctx.data.schema.goal
    if not _thesis(ctx):
        rows2 = [r[:3] for r in rows2]
    t2 = md_table(["network", f"1 − H({g} | rest) / H({g})", "Σ link strength %",
                   *(["thesis"] if _thesis(ctx) else [])], rows2)
    return ("## Link strengths and uncertainty reduction (4.4)\n\n"
            "True average link strength (Ebert-Uphoff): I(X; Y | Z) under the network's own "
            "distribution, Z the other parents of Y, and its share of H(Y | Z).\n\n" + t1 +
            "\n\nHow much of the goal's uncertainty each network removes given every other "
            "variable (BMA: weight-averaged over its members)." +
            (" The thesis does not define its per-network percentage precisely; the sum of the "
             "goal's edge percentages is shown beside it, without a verdict." if _thesis(ctx) else "")
            + "\n\n" + t2)


def _prediction(ctx) -> str:
    f, cv, s = ctx.facts, ctx.cv, ctx.data.schema
    feat_names = [s.names[v] for v in s.object_vars]
    thesis = _thesis(ctx)
    ORDER, THESIS_THREE = _nets(ctx), _three(ctx)    # noqa: N806 (the networks evaluated)
    rows = []
    for fr in cv.folds:
        rows.append([fr.object, *[c + 1 for c in fr.features],
                     *[_f(fr.kl[m]) + ("*" if fr.uniform[m] else "") for m in ORDER]])
    med = f["median_kl"]
    rows.append(["**median**", *[""] * len(feat_names), *[f"**{_f(med[m])}**" for m in ORDER]])
    if thesis:
        rows.append(["median in nats (× ln 2)", *[""] * len(feat_names),
                     *[_f(med[m] * 0.6931471805599453) for m in ORDER]])
        rows.append(["thesis median (unit not stated; likely nats)", *[""] * len(feat_names),
                     *[_f(THESIS["median_kl"][m]) if m in THESIS["median_kl"] else "" for m in ORDER]])
    t4 = md_table(["Object", *feat_names, *ORDER], rows, "l" + "c" * len(feat_names) + "r" * len(ORDER))
    st3, p3 = f["friedman_three"]
    st5, p5 = f["friedman_all"]
    t5 = md_table(["Topology", "Smaller", "Equal", *(["thesis Smaller", "thesis Equal"] if thesis else [])],
                  [(m, *f["table5_three"][m], *(THESIS["table5"][m] if thesis else ())) for m in THESIS_THREE])
    t5b = md_table(["Topology", "Smaller", "Equal"], [(m, *f["table5_all"][m]) for m in ORDER])
    us, nov = f["uniform_share"], f["novel_share"]
    tu = md_table(["network", "uniform objects", "novel predictions", *(["thesis uniform"] if thesis else [])],
                  [(m, _pct(us[m]), _pct(nov[m]),
                    *([_pct(THESIS["uniform_share"][m]) if m in THESIS["uniform_share"] else "—"]
                      if thesis else []))
                   for m in ORDER])
    figs = "\n".join(f"![{c}]({p})" for c, p in ctx.figures if "inference" in p)
    return "\n\n".join([
        f"## Predicting {s.goal} (5.2)",
        "### Table 4: KL divergences, leave one object out",
        "Object features as 1-based codes (" + "; ".join(
            f"{s.names[v]}: " + ", ".join(f"{k + 1} {st.name}" for k, st in enumerate(s.variables[v].states))
            for v in s.object_vars) + "). `*` marks an object whose predictions were all uniform "
        "(no similar object in training).",
        t4,
        f"Friedman test ({', '.join(THESIS_THREE)}): χ² = {_f(st3)}, p = {p_text(p3)}"
        f"{' (thesis: p < 0.01457)' if thesis else ''}. "
        f"Over all {_WORDS.get(len(ORDER), len(ORDER))} networks: χ² = {_f(st5)}, p = {p_text(p5)}. KLs within {KL_TIE:g} bits of each other are ranked as ties (mid-ranks, tie-corrected statistic).",
        f"### Table 5: ranking of topologies ({', '.join(THESIS_THREE)})",
        t5, f"The same count over all {_WORDS.get(len(ORDER), len(ORDER))} networks (DP and "
        "DP+MCMC often share a structure, so they tie):", t5b,
        "### Uniform predictions and novelty",
        "Uniform: share of held-out objects whose predictions were uniform for all actions. "
        "Novel: share of held-out (object, action) predictions with no training trial in "
        "their parent configuration — the prediction rests on the prior alone.",
        tu, figs])


def _calibration(ctx) -> str:
    cal, f = ctx.facts["calibration"], ctx.facts
    g = ctx.data.schema.goal
    names = list(cal)
    nets = [m for m in _nets(ctx) if m in cal]
    def tied(key, score):
        lo = min(score(m) for m in nets)
        return [m for m in nets if score(m) <= lo + 1e-12]
    win_ll = tied("log_loss", lambda m: cal[m]["log_loss"])
    win_br = tied("brier", lambda m: cal[m]["brier"])
    best_ll, best_br = " = ".join(win_ll), " = ".join(win_br)
    best_kl = " = ".join(tied("kl", lambda m: f["median_kl"][m]))
    thesis = _thesis(ctx)
    rows = []
    for m in names:
        c = cal[m]
        rows.append((m, f"{c['log_loss']:.4f}" + (" **best**" if m in win_ll else ""),
                     f"{c['brier']:.4f}" + (" **best**" if m in win_br else ""),
                     _f(f["median_kl"][m]) if m in f["median_kl"] else "—",
                     *([_f(THESIS["median_kl"][m]) if m in THESIS["median_kl"] else "—"] if thesis else [])))
    head = ["predictor", "log loss (bits / trial)", "Brier (per trial)", "median KL (Table 4)",
            *(["thesis median KL"] if thesis else [])]
    truth = ("" if "true distribution" not in cal else
             " The true distribution (the simulator's) is the floor no network can beat on average: "
             f"log loss {cal['true distribution']['log_loss']:.4f}, Brier "
             f"{cal['true distribution']['brier']:.4f}.")
    figs = "\n\n".join(f"![{c}]({p})" for c, p in ctx.figures if "calibration" in p)
    return ("## Calibration of the held-out predictions\n\n"
            f"Every held-out trial of the leave-one-object-out folds scored by the prediction of "
            f"its fold network for its object and action: log loss −log₂ Q({g} = observed) and "
            f"Brier score Σ (Q − observed indicator)², both averaged over "
            f"{cal[names[0]]['trials']} trials (lower is better), beside the uniform predictor"
            + (" and the true generating distribution" if "true distribution" in cal else "")
            + f". Best among the networks: log loss **{best_ll}**, Brier **{best_br}**, median KL "
            f"**{best_kl}**.{truth}\n\n" + md_table(head, rows) + ("\n\n" + figs if figs else ""))


def _files(ctx) -> str:
    figs = "\n".join(f"![{c}]({p})" for c, p in ctx.figures if "edges" in p)
    ex = ", ".join(f"`{p}`" for p in ctx.exports)
    return ("## Figures and files\n\n" + figs + "\n\nNetworks in BIF and XMLBIF (pgmpy, GeNIe, "
            "SamIam open them): " + ex + ". Key numbers: `report.json`.")
