"""The report's exploration figure: held-out log loss against trials for the stored
next-trial choice and its baselines (the thesis-sized design, round-robin, random, the
oracle), one panel per schema × structure learner, median and 10–90 % band over seeds.

The data come from ``tests/bench/learn/bench_exploration.py`` (its ``--out`` JSON). The report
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
_COLOURS = {"design": "#444444", "round_robin": "#2ca02c", "random": "#1f77b4",
            "choice": "#d62728", "oracle": "#9467bd"}


def _band(curves):
    """(n, median, 10th, 90th percentile) over seeds, on the trial counts all seeds share."""
    n_min = min(len(c) for c in curves)
    xs = np.array([p[0] for p in curves[0][:n_min]])
    ys = np.array([[p[1] for p in c[:n_min]] for c in curves])
    return xs, np.median(ys, axis=0), np.percentile(ys, 10, axis=0), np.percentile(ys, 90, axis=0)


def _saving(entry) -> str:
    s = entry.get("saving_median")
    return "never" if s is None else f"{s:+.0%}"


def exploration_figure(results: dict, path: str | Path) -> None:
    """One panel per run: every policy's median curve and 10–90 % band, round-robin's
    target (its loss at the design length, averaged over seeds) dotted, the truth's entropy
    dashed; the title quotes the median trials saved against the design length."""
    plt = figures._plt()
    runs = results["runs"]
    cols = min(2, len(runs))
    rows = (len(runs) + cols - 1) // cols
    fig = figures._figure(plt, figsize=(6.0 * cols, 4.0 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())
    for ax, run in zip(axes, runs):
        summ = run["summary"]
        for pol, curves in run["curves"].items():
            xs, med, lo, hi = _band(curves)
            ax.plot(xs, med, color=_COLOURS.get(pol, "#888888"), label=pol, lw=1.4)
            ax.fill_between(xs, lo, hi, color=_COLOURS.get(pol, "#888888"), alpha=0.12, lw=0)
        ax.axhline(summ["target"], color=_COLOURS["round_robin"], ls=":", lw=1)
        ax.axhline(summ["entropy_floor"], color="black", lw=0.8, ls="--")
        for b in summ["budgets"]:
            ax.axvline(b, color="#bbbbbb", lw=0.6)
        pols = summ["policies"]
        ax.set_title(f"{summ['schema']}, structure {summ['structure']} "
                     f"({len(summ['seeds'])} seeds, design {summ['design_length']} trials)\n"
                     + ", ".join(f"{p} {_saving(pols[p])}" for p in pols if p != "design"),
                     fontsize=9)
        ax.set_xlabel("trials")
        ax.set_ylabel("held-out log loss (bits)")
        # from the floor to the medians at the first budget point: the early spikes of a
        # few labels would flatten what the budgets compare
        first = summ["budgets"][0]
        tops = [float(np.median([dict(map(tuple, c))[first] for c in cs]))
                for cs in run["curves"].values()]
        span = max(tops + [summ["target"]]) - summ["entropy_floor"]
        ax.set_ylim(summ["entropy_floor"] - 0.05 * span, summ["entropy_floor"] + 1.15 * span)
        ax.legend(loc="upper right", fontsize=7)
    for ax in axes[len(runs):]:
        ax.set_visible(False)
    fig.suptitle("Choosing the trials: held-out log loss, median and 10-90 % over seeds\n"
                 "titles: median trials saved to reach round-robin's design-length loss",
                 fontsize=10)
    figures.save_figure(fig, path)


def report_figures(out_dir: str | Path) -> list[tuple[str, str]]:
    """``(caption, relative path)`` of the exploration figure when the bench's data is in
    ``out_dir``; nothing otherwise."""
    out = Path(out_dir)
    data = out / DATA_NAME
    if not data.is_file():
        return []
    results = json.loads(data.read_text())
    if "runs" not in results:          # the bench's output before the baselines existed
        return []
    (out / "figures").mkdir(parents=True, exist_ok=True)
    exploration_figure(results, out / "figures" / "fig_exploration.png")
    lines = []
    for run in results["runs"]:
        s = run["summary"]
        ch = s["policies"].get("choice", {})
        lines.append(f"{s['schema']}/{s['structure']} choice {_saving(ch)}"
                     + (f" (never in {ch['never']} seeds)" if ch.get("never") else ""))
    cap = ("Choosing the trials: held-out log loss vs trials for the stored next-trial choice, "
           "the thesis-sized design, round-robin, random trials and the oracle; trials saved "
           "against the design length to reach round-robin's loss there, median over seeds: "
           + "; ".join(lines))
    return [(cap, "figures/fig_exploration.png")]
