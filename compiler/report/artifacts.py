"""The report's files besides the markdown: the figures and the BIF/XMLBIF networks.

Both read only what the report evaluated (``ctx.networks``): figures of the held-out
predictions and of PDA at the catalog objects (answers read over the compact axes, at those
points), edge-marginal heatmaps (n × n), and the networks' CPTs; nothing here is over the
whole extended space.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspaff.atomic import atomic_write_text
from graspaff.compiler.infer.affordances import pda
from graspaff.compiler.infer.views import stability_view
from graspaff.compiler.learn.params import Ensemble
from graspaff.compiler.report import figures
from graspaff.compiler.report.heatmap import plot_edge_marginals
from graspaff.compiler.report.exploration import report_figures
from graspaff.compiler.pgmpy_adapter import bif_text, xmlbif_text

__all__ = ["FILE_TAG", "write_exports", "write_figures"]

# File stem of each network's figures and exports.
FILE_TAG = {"DP": "dp", "DP+MCMC": "dpmcmc", "K2": "k2", "EN": "en", "BMA": "bma"}


def _full_pda(model, schema) -> list[tuple[str, np.ndarray]]:
    stab = stability_view(model)
    r = schema.cards[schema.goal_index]
    acts = tuple(slice(0, schema.cards[v]) for v in schema.action_vars)
    return [(o.name, pda(stab[o.features + acts].reshape(-1, r), schema.weights))
            for o in schema.catalog]


def write_figures(ctx, out: Path, progress=None) -> None:
    """The PNG figures into ``out/figures`` (captions and paths into ``ctx.figures``)."""
    schema = ctx.data.schema
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    heat = [(name, fn, cap) for name, fn, cap in (
        ("DP", "fig13a_edges_dp.png", "Figure 13a: edge marginals, DP (interventional)"),
        ("DP observational", "fig13b_edges_dp_observational.png",
         "Figure 13b: edge marginals, DP, all variables observational"),
        ("DP+MCMC", "fig13c_edges_dpmcmc.png", "Edge marginals, DP+MCMC (sample frequencies)"))
        if name in ctx.structures]
    jobs = len(heat) + len(ctx.networks) + 4
    k = 0
    for name, fn, cap in heat:
        layered = ctx.structures[name].settings.get("layering", False)
        excluded = ~np.array(schema.allowed_edges(True), dtype=bool) if layered else None
        plot_edge_marginals(ctx.structures[name].edges, list(schema.names), fig_dir / fn, title=cap,
                            excluded=excluded)
        ctx.figures.append((cap, f"figures/{fn}"))
        k += 1
        if progress:
            progress("figures", k, jobs)
    numbers = {"DP": "14", "K2": "15", "EN": "16"}
    for m in ctx.networks:
        fn = (f"fig{numbers[m]}_" if m in numbers else "fig_") + f"inference_{FILE_TAG[m]}.png"
        cap = (f"Figure {numbers[m]}: " if m in numbers else "") + \
            f"{schema.goal} inferred by the {m} network per held-out object (left: held-out MLE, right: inferred)"
        figures.plot_inference(ctx.cv, m, schema, fig_dir / fn, cap)
        ctx.figures.append((cap, f"figures/{fn}"))
        k += 1
        if progress:
            progress("figures", k, jobs)
    for m, num in (("DP", "17"), ("EN", "18"), ("BMA", None)):
        # one panel per catalog object: a schema without a catalog has none to draw
        if m not in ctx.networks or not schema.catalog:
            continue
        fn = (f"fig{num}_" if num else "fig_") + f"affordances_{FILE_TAG[m]}.png"
        cap = (f"Figure {num}: " if num else "") + f"P(A | o) predicted by the {m} network (PDA, all data)"
        figures.plot_affordances(_full_pda(ctx.models[m], schema), schema, fig_dir / fn, cap)
        ctx.figures.append((cap, f"figures/{fn}"))
        k += 1
        if progress:
            progress("figures", k, jobs)
    cap = f"Calibration of the held-out predictions of {schema.goal}: reliability per predictor"
    figures.plot_reliability(ctx.facts["calibration"], schema, fig_dir / "fig_calibration.png", cap)
    ctx.figures.append((cap, "figures/fig_calibration.png"))
    ctx.figures.extend(report_figures(out))


def write_exports(ctx, out: Path, bma_export: int) -> None:
    """Every evaluated network as BIF and XMLBIF into ``out/networks`` (the BMA: its first
    ``bma_export`` members and their weights), at every size: a network file is its CPTs."""
    net_dir = out / "networks"
    for m in ctx.networks:
        model = ctx.models[m]
        if isinstance(model, Ensemble):
            weights = []
            for k, (w, member) in enumerate(model.members[:bma_export]):
                stem = f"bma/member_{k:02d}"
                _write_net(net_dir, stem, member, bif_text, xmlbif_text, ctx)
                weights.append({"member": stem, "weight": w, "exported": True})
            weights += [{"member": f"bma/member_{k:02d}", "weight": w, "exported": False}
                        for k, (w, _) in enumerate(model.members) if k >= bma_export]
            atomic_write_text(net_dir / "bma" / "weights.json", json.dumps(weights, indent=1) + "\n")
            ctx.exports.append("networks/bma/weights.json")
        else:
            _write_net(net_dir, FILE_TAG[m], model, bif_text, xmlbif_text, ctx)


def _write_net(net_dir: Path, stem: str, net, bif_text, xmlbif_text, ctx) -> None:
    for ext, fn in (("bif", bif_text), ("xmlbif", xmlbif_text)):
        path = net_dir / f"{stem}.{ext}"
        atomic_write_text(path, fn(net))
        ctx.exports.append(f"networks/{stem}.{ext}")
