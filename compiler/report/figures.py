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

__all__ = ["MIN_PT", "plot_affordances", "plot_inference", "plot_reliability", "save_figure"]

MIN_PT = 9
_RC = {"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "xtick.labelsize": MIN_PT,
       "ytick.labelsize": MIN_PT, "legend.fontsize": MIN_PT, "legend.title_fontsize": MIN_PT,
       "figure.titlesize": 12}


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
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _cols(n: int, max_cols: int) -> int:
    """Columns for ``n`` panels: near-square, at most ``max_cols``."""
    return max(1, min(max_cols, math.ceil(math.sqrt(n))))


def _action_names(schema, index: int) -> str:
    from graspaff.compiler.infer.affordances import action_codes
    return " / ".join(schema.variables[v].states[c].name
                      for v, c in zip(schema.action_vars, action_codes(schema, index)))


def plot_inference(cv, name: str, schema, path: str | Path, title: str) -> None:
    """Figures 14–16: per held-out object, the MLE P (left) beside the inferred Q (right).

    Rows of each heat map are the actions tried on the object (by state name), columns the
    goal's states; colour is probability.
    """
    plt = _plt()
    folds = cv.folds
    cols = _cols(len(folds), 4)
    rows = math.ceil(len(folds) / cols)
    goal = schema.variable(schema.goal)
    n_act = max(len(f.actions) for f in folds)
    label_w = max(len(_action_names(schema, int(a))) for f in folds for a in f.actions)
    panel_w = 0.5 * goal.card + 0.4
    fig = _figure(plt, figsize=(cols * (2 * panel_w + 0.09 * label_w + 0.6) + 1.2,
                                rows * (0.28 * n_act + 1.6) + 0.8))
    fig.suptitle(title, fontsize=12)
    axes = fig.subplots(rows, 2 * cols, squeeze=False)
    im = None
    for k in range(rows * cols):
        axp, axq = axes[k // cols][2 * (k % cols)], axes[k // cols][2 * (k % cols) + 1]
        if k >= len(folds):
            axp.axis("off")
            axq.axis("off")
            continue
        f = folds[k]
        labels = [_action_names(schema, int(a)) for a in f.actions]
        for ax, mat, tag in ((axp, f.p, f"{f.object}\nMLE"), (axq, f.q[name], f"KL {f.kl[name]:.2f}\ninferred")):
            im = ax.imshow(mat, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
            ax.set_xticks(range(goal.card))
            ax.set_xticklabels(goal.state_names, rotation=45, ha="right")
            ax.set_yticks(range(len(labels)))
            ax.set_yticklabels(labels if ax is axp else [])
            ax.set_title(tag)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.5, label=f"P({schema.goal})")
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
    cols = _cols(len(rows), 6)
    nrows = math.ceil(len(rows) / cols)
    label_len = max(len(s.name) for s in avars[0].states)
    fig = _figure(plt, figsize=(cols * max(2.6, 0.45 * n_outer * max(1, n_inner) ** 0.5 + 1.0) + 0.5,
                                nrows * (2.2 + 0.075 * label_len) + 1.2))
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
    fig.suptitle(title, fontsize=12)
    if n_inner > 1:
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=min(n_inner, 4),
                   title=" / ".join(v.name for v in avars[1:]))
    save_figure(fig, path)


def plot_reliability(cal: Mapping[str, dict], schema, path: str | Path, title: str) -> None:
    """Reliability diagram: per predictor, observed frequency against mean predicted
    probability in each probability bin (one point per non-empty bin, its area the number of
    (trial, state) pairs), beside the diagonal of perfect calibration; a second panel shows
    how many predictions fall in each bin."""
    plt = _plt()
    fig = _figure(plt, figsize=(10.5, 4.6))
    ax, axh = fig.subplots(1, 2, width_ratios=(1.3, 1))
    ax.plot([0, 1], [0, 1], color="0.6", ls="--", lw=1, label="perfectly calibrated")
    markers = "osD^v<>px*"
    n = len(cal)
    for k, (name, c) in enumerate(cal.items()):
        pred, obs, w = c["reliability"]
        ok = w > 0
        ax.plot(pred[ok], obs[ok], marker=markers[k % len(markers)], ms=5, lw=1.2,
                label=f"{name} (log loss {c['log_loss']:.3f}, Brier {c['brier']:.3f})")
        bins = np.arange(len(w))
        axh.bar(bins + (k - (n - 1) / 2) * 0.8 / n, w, 0.8 / n, label=name)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel(f"predicted P({schema.goal} = state)")
    ax.set_ylabel("observed frequency")
    ax.set_title("reliability")
    ax.legend(loc="lower right", fontsize=MIN_PT)
    nb = len(next(iter(cal.values()))["reliability"][2])
    axh.set_xticks(range(nb))
    axh.set_xticklabels([f"{k / nb:.1f}–{(k + 1) / nb:.1f}" for k in range(nb)], rotation=60, ha="right")
    axh.set_xlabel("predicted probability bin")
    axh.set_ylabel("(trial, state) pairs")
    axh.set_title("predictions per bin")
    axh.legend(fontsize=MIN_PT)
    fig.suptitle(title, fontsize=12)
    save_figure(fig, path)
