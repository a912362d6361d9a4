"""The report's exploration figure: held-out log loss against trials, for the thesis's plan,
random trials and the exploring policy (NEXT), per schema, median and spread over seeds.

The data come from ``tests/bench/bench_exploration.py`` (its ``--out`` JSON). The report
includes the figure only if that file sits in the report folder as ``exploration.json``
(:func:`report_figures`); the bench can also draw it alone (``--figure``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspaff.compiler.report import figures   # by module: the report's figure checks replace save_figure

__all__ = ["DATA_NAME", "exploration_figure", "report_figures"]

DATA_NAME = "exploration.json"
_COLOURS = {"plan": "#444444", "random": "#1f77b4", "explore": "#d62728"}


def _band(curves):
    """(n, median, 10th, 90th percentile) over seeds, on the trial counts all seeds share."""
    n_min = min(len(c) for c in curves)
    xs = np.array([p[0] for p in curves[0][:n_min]])
    ys = np.array([[p[1] for p in c[:n_min]] for c in curves])
    return xs, np.median(ys, axis=0), np.percentile(ys, 10, axis=0), np.percentile(ys, 90, axis=0)


def exploration_figure(results: dict, path: str | Path) -> None:
    """One panel per schema: the three policies' median curves and their 10–90 % bands, the
    plan's final loss as a dotted line, the truth's entropy as the floor."""
    plt = figures._plt()
    names = list(results["schemas"])
    fig = figures._figure(plt, figsize=(4.2 * len(names), 3.6))
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        entry = results["schemas"][name]
        summ = entry["summary"]
        for pol in ("plan", "random", "explore"):
            xs, med, lo, hi = _band(entry["curves"][pol])
            ax.plot(xs, med, color=_COLOURS[pol], label=pol, lw=1.5)
            ax.fill_between(xs, lo, hi, color=_COLOURS[pol], alpha=0.15, lw=0)
        target = float(np.median([s["target"] for s in summ["seeds"]]))
        ax.axhline(target, color=_COLOURS["plan"], ls=":", lw=1)
        ax.axhline(summ["entropy_floor"], color="black", lw=0.8, ls="--")
        med = summ.get("saved_median")
        saved = "n/a" if med is None else f"{med:.0%}"
        ax.set_title(f"{name}: {summ['objects']} objects x {summ['actions']} actions\n"
                     f"trials saved by explore (median): {saved}")
        ax.set_xlabel("trials")
        ax.set_ylabel("held-out log loss (bits)")
        ax.legend(loc="upper right")
    fig.suptitle(f"Learning curves, median and 10-90 % over {len(summ['saved'])} seeds "
                 f"(structure: {results['settings'].get('structure', 'k2')})")
    figures.save_figure(fig, path)


def report_figures(out_dir: str | Path) -> list[tuple[str, str]]:
    """``(caption, relative path)`` of the exploration figure when the bench's data is in
    ``out_dir``; nothing otherwise."""
    out = Path(out_dir)
    data = out / DATA_NAME
    if not data.is_file():
        return []
    results = json.loads(data.read_text())
    (out / "figures").mkdir(parents=True, exist_ok=True)
    exploration_figure(results, out / "figures" / "fig_exploration.png")
    lines = []
    for name, entry in results["schemas"].items():
        s = entry["summary"]
        med = s.get("saved_median")
        lines.append(f"{name} {'n/a' if med is None else f'{med:.0%}'}"
                     + (f" (never reached in {s['never_reached']} seeds)" if s["never_reached"] else ""))
    cap = ("Choosing the trials: held-out log loss vs trials for the thesis plan, random "
           "trials and the exploring policy (NEXT); trials saved, median over seeds: "
           + "; ".join(lines))
    return [(cap, "figures/fig_exploration.png")]
