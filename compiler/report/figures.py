"""The report's PNG figures: held-out MLE vs inferred goal (Figures 14–16), the affordance
distributions P(A | o) per object (Figures 17–18) and the reliability diagram of the
held-out predictions.

Edge-marginal heat maps (Figure 13) are drawn by :mod:`graspaff.compiler.report.heatmap`. matplotlib
runs headless (Agg); each PNG is rendered to memory and written atomically, without a
timestamp, so the same inputs give the same bytes. Every text is at least :data:`MIN_PT`
points at the saved size (figures are saved at their drawn size, no scaling), titles sit in
a constrained layout so that they never overprint the panels, and actions are named by
their states, not codes.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from graspaff.atomic import atomic_write_bytes
from graspaff.compiler.infer.affordances import action_codes

__all__ = ["MIN_PT", "plot_affordances", "plot_inference", "plot_reliability", "printed_points", "save_figure", "A4_TEXT_WIDTH_IN"]

# A4 (210 mm) with 25 mm margins leaves 160 mm = 6.3 in of text width. Every figure is drawn
# at most that wide with no text below MIN_PT, so printed at text width no text is under 8 pt.
A4_TEXT_WIDTH_IN = 6.3
MIN_PT = 8
_RC = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "xtick.labelsize": MIN_PT,
       "ytick.labelsize": MIN_PT, "legend.fontsize": MIN_PT, "legend.title_fontsize": MIN_PT,
       "figure.titlesize": 10}


def printed_points(fig, size: float) -> float:
    """The size in points that text of ``size`` prints at when ``fig`` is scaled to the A4
    text width (figures narrower than the text width print at their own size)."""
    return size * min(1.0, A4_TEXT_WIDTH_IN / fig.get_figwidth())


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _figure(plt, **kw):
    with plt.rc_context(_RC):
        return plt.figure(layout="constrained", **kw)


def save_figure(fig, path: str | Path) -> None:
    """Render ``fig`` as PNG into ``path`` atomically and close it."""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=150, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _cols(n: int, max_cols: int) -> int:
    """Columns for ``n`` panels: near-square, at most ``max_cols``."""
    return max(1, min(max_cols, math.ceil(math.sqrt(n))))


def _action_names(schema, index: int) -> str:
    return " / ".join(schema.variables[v].states[c].name
                      for v, c in zip(schema.action_vars, action_codes(schema, index)))


def plot_inference(cv, name: str, schema, path: str | Path, title: str) -> None:
    """Figures 14–16: per held-out object one heat map, the held-out MLE P (left block) beside
    the inferred Q (right block); rows are the actions (by state name, named once per row of
    panels: every panel lists the same actions, blank where an object was not tried with
    one), columns the goal's states; colour is probability.
    """
    plt = _plt()
    folds = cv.folds
    goal = schema.variable(schema.goal)
    acts = sorted({int(a) for f in folds for a in f.actions})
    labels = [_action_names(schema, a) for a in acts]
    label_w = 0.062 * max(len(t) for t in labels) + 0.25          # inches at 8 pt
    panel_w = 0.17 * (2 * goal.card + 1) + 0.2
    cols = max(1, min(len(folds), int((A4_TEXT_WIDTH_IN - label_w - 0.2) // panel_w)))
    rows = math.ceil(len(folds) / cols)
    state_h = 0.062 * max(len(s) for s in goal.state_names) + 0.15
    fig = _figure(plt, figsize=(A4_TEXT_WIDTH_IN,
                                rows * (0.16 * len(acts) + 0.42) + state_h + 0.9))
    fig.suptitle(title if "left" in title else
                 title + " (each panel: held-out MLE on the left, inferred on the right)", wrap=True)
    axes = fig.subplots(rows, cols, squeeze=False)
    im = None
    where = {a: k for k, a in enumerate(acts)}
    for k in range(rows * cols):
        ax = axes[k // cols][k % cols]
        if k >= len(folds):
            ax.axis("off")
            continue
        f = folds[k]
        mat = np.full((len(acts), 2 * goal.card + 1), np.nan)
        for j, a in enumerate(f.actions):
            mat[where[int(a)], :goal.card] = f.p[j]
            mat[where[int(a)], goal.card + 1:] = f.q[name][j]
        im = ax.imshow(np.ma.masked_invalid(mat), vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
        ax.set_xticks([*range(goal.card), *range(goal.card + 1, 2 * goal.card + 1)])
        bottom = k + cols >= len(folds)             # lowest panel of its column
        ax.set_xticklabels(list(goal.state_names) * 2 if bottom else [], rotation=90)
        ax.set_yticks(range(len(acts)))
        ax.set_yticklabels(labels if k % cols == 0 else [])
        ax.set_title(f"{f.object}, KL {f.kl[name]:.2f}", fontsize=MIN_PT)
        ax.tick_params(length=2)
        for side in ("top", "right", "bottom", "left"):
            ax.spines[side].set_visible(False)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.6, aspect=30,
                     label=f"P({schema.goal})", location="bottom")
    save_figure(fig, path)


def plot_affordances(rows: Sequence[tuple[str, np.ndarray]], schema, path: str | Path,
                     title: str) -> None:
    """Figures 17–18: PDA ``P(A | o)`` per object; ``rows`` are (object, PDA over all actions).

    Bars are grouped by the first action variable (x axis, by state name) and coloured by the
    others (legend), as in the thesis; where an action variable has no influence the bars of
    a group are equal.
    """
    plt = _plt()
    avars = [schema.variables[v] for v in schema.action_vars]
    shape = [v.card for v in avars]
    n_outer = shape[0]
    n_inner = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    inner_names = [" / ".join(avars[1 + k].states[c].name for k, c in enumerate(cs))
                   for cs in np.ndindex(*shape[1:])] if len(shape) > 1 else [None]
    palette = ["#8a2be2", "#1f77b4", "#2ca02c", "#ff7f0e", "#d62728", "#7f7f7f", "#8c564b",
               "#e377c2", "#17becf", "#bcbd22"]
    panel = max(1.45, 0.12 * n_outer * n_inner + 0.5)
    cols = max(1, min(len(rows) or 1, int((A4_TEXT_WIDTH_IN - 0.4) // panel)))
    nrows = math.ceil(len(rows) / cols)
    label_len = max(len(s.name) for s in avars[0].states)
    fig = _figure(plt, figsize=(A4_TEXT_WIDTH_IN,
                                nrows * (1.5 + 0.07 * label_len) + 1.0 + 0.2 * min(n_inner, 8)))
    axes = fig.subplots(nrows, cols, squeeze=False, sharey=True)
    width = 0.8 / n_inner
    ymax = max(float(np.max(p)) for _, p in rows) if rows else 1.0
    for k in range(nrows * cols):
        ax = axes[k // cols][k % cols]
        if k >= len(rows):
            ax.axis("off")
            continue
        name, p = rows[k]
        grid = np.asarray(p).reshape(n_outer, n_inner)
        for j in range(n_inner):
            ax.bar(np.arange(n_outer) + (j - (n_inner - 1) / 2) * width, grid[:, j], width,
                   color=palette[j % len(palette)], label=inner_names[j])
        ax.set_xticks(range(n_outer))
        ax.set_xticklabels(avars[0].state_names, rotation=45, ha="right")
        ax.set_ylim(0, min(1.0, ymax * 1.1))
        ax.set_title(name)
        if k % cols == 0:
            ax.set_ylabel("P(A | o)")
        if k + cols >= len(rows):                  # lowest panel of its column
            ax.set_xlabel(avars[0].name)
    fig.suptitle(title, wrap=True)
    if n_inner > 1:
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=min(n_inner, 3),
                   title=" / ".join(v.name for v in avars[1:]))
    save_figure(fig, path)


def plot_reliability(cal: Mapping[str, dict], schema, path: str | Path, title: str) -> None:
    """Reliability diagram: per predictor, observed frequency against mean predicted
    probability in each probability bin (one marker per non-empty bin), beside the diagonal of
    perfect calibration, each predictor with its own colour, marker and line style (the
    uniform predictor, a single point, drawn large and on top); below, the number of
    (trial, state) pairs of every predictor in every bin, written on the bins. The legend
    sits outside the axes."""
    plt = _plt()
    names = list(cal)
    nb = len(next(iter(cal.values()))["reliability"][2])
    fig = _figure(plt, figsize=(A4_TEXT_WIDTH_IN, 4.6 + 0.25 * len(names)))
    grid = fig.subplot_mosaic([["rel", "key"], ["cnt", "cnt"]], width_ratios=(1.0, 0.9),
                              height_ratios=(3.2, 0.45 + 0.22 * len(names)))
    ax, axh, key = grid["rel"], grid["cnt"], grid["key"]
    key.axis("off")
    ax.plot([0, 1], [0, 1], color="0.55", ls=":", lw=1, label="perfectly calibrated", zorder=1)
    markers = "osD^v<>p*h"
    styles = ["-", "--", "-.", (0, (3, 1, 1, 1)), (0, (5, 2)), (0, (1, 1)), "-", "--", "-.", ":"]
    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf",
               "#7f7f7f", "#e377c2", "#bcbd22"]
    counts = np.zeros((len(names), nb))
    # predictors with the same reliability curve (e.g. DP+MCMC and BMA predicting like DP)
    # are drawn once, their names joined, rather than hiding each other
    same: dict[str, list[str]] = {}
    for name in names:
        pred, obs, w = cal[name]["reliability"]
        first = next((m for m in same if np.array_equal(w, cal[m]["reliability"][2])
                      and abs(cal[name]["log_loss"] - cal[m]["log_loss"]) <= 1e-9
                      and abs(cal[name]["brier"] - cal[m]["brier"]) <= 1e-9
                      and np.allclose(np.nan_to_num(pred), np.nan_to_num(cal[m]["reliability"][0]),
                                      rtol=0, atol=1e-9)
                      and np.allclose(np.nan_to_num(obs), np.nan_to_num(cal[m]["reliability"][1]),
                                      rtol=0, atol=1e-9)), None)
        if first:
            same[first].append(name)
        else:
            same[name] = [name]
    for k, name in enumerate(names):
        c = cal[name]
        pred, obs, w = c["reliability"]
        counts[k] = w
        if name not in same:
            continue
        ok = w > 0
        label = (f"{' = '.join(same[name])} (log loss {c['log_loss']:.3f}, "
                 f"Brier {c['brier']:.3f})")
        if name == "uniform":
            ax.plot(pred[ok], obs[ok], marker="*", ms=16, ls="none", color="black",
                    markeredgecolor="white", zorder=10, label=label)
        else:
            ax.plot(pred[ok], obs[ok], marker=markers[k % len(markers)], ms=5, lw=1.3,
                    ls=styles[k % len(styles)], color=colours[k % len(colours)],
                    markerfacecolor="none" if k % 2 else colours[k % len(colours)],
                    zorder=3 + k, label=label)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel(f"predicted P({schema.goal} = state), mean in bin")
    ax.set_ylabel("observed frequency")
    handles, labels = ax.get_legend_handles_labels()
    key.legend(handles, [t.replace(" (log", "\n(log") for t in labels], loc="center left",
               frameon=False, borderaxespad=0)
    axh.imshow(counts, cmap="Greys", aspect="auto", vmin=0, vmax=max(1.0, 3 * counts.max()))
    for k in range(len(names)):
        for b in range(nb):
            axh.text(b, k, f"{int(counts[k, b])}", ha="center", va="center", fontsize=MIN_PT)
    axh.set_yticks(range(len(names)))
    axh.set_yticklabels(names)
    axh.set_xticks(range(nb))
    axh.set_xticklabels([f"{k / nb:.1f}–{(k + 1) / nb:.1f}".replace("0.", ".") for k in range(nb)])
    axh.set_xlabel("predicted probability bin; written on it: (trial, state) pairs per predictor")
    fig.suptitle(title, wrap=True)
    save_figure(fig, path)
