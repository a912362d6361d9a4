"""Edge-marginal heat map like thesis Figure 13: row = parent (y axis), column = child (x axis).

Colour is P(row → column); with few variables each cell also shows its value. The PNG is
rendered off-screen (matplotlib's Agg backend, no display needed) into memory and written
atomically, so a failed render never leaves a torn file.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import numpy as np

from graspaff.atomic import atomic_write_bytes

__all__ = ["edge_marginals_figure", "plot_edge_marginals", "render_edge_marginals"]


A4_TEXT_WIDTH_IN = 6.3   # as in graspaff.compiler.report.figures: no text under 8 pt at print
MIN_PT = 8


def edge_marginals_figure(edges: np.ndarray, names: Sequence[str], *, title: str = "Edge marginals",
                          annotate: bool | None = None, excluded: np.ndarray | None = None):
    """The matplotlib figure of the heat map (see :func:`render_edge_marginals`)."""
    # An explicit Agg canvas: no pyplot, no global backend switch, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    e = np.asarray(edges, dtype=float)
    n = len(names)
    if e.shape != (n, n):
        raise ValueError(f"edges must be {n} × {n} for {n} names, got {e.shape}")
    ex = np.zeros((n, n), dtype=bool) if excluded is None else np.asarray(excluded, dtype=bool)
    np.fill_diagonal(ex, False)
    annotate = n <= 12 if annotate is None else annotate
    label = 0.075 * max((len(x) for x in names), default=1)
    width = min(A4_TEXT_WIDTH_IN, max(3.5, 0.5 * n + label + 1.6))
    fig = Figure(figsize=(width, width - 0.9 + 0.3 * (title.count(" ") > 6)),
                 layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    shown = np.ma.masked_array(e, mask=ex | np.eye(n, dtype=bool))   # no self-loops: blank
    im = ax.imshow(shown, cmap="viridis", vmin=0.0, vmax=1.0, interpolation="nearest")
    if ex.any():                                   # excluded cells: light grey, hatched
        ax.imshow(np.ma.masked_array(np.ones_like(e), mask=~ex), cmap="Greys", vmin=0, vmax=5,
                  interpolation="nearest")
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticklabels(names, rotation=45, ha="right", fontsize=MIN_PT)
    ax.set_yticklabels(names, fontsize=MIN_PT)
    ax.set_xlabel("child (edge to)", fontsize=9)
    ax.set_ylabel("parent (edge from)", fontsize=9)
    ax.set_title(title + ("\ngrey \"excl.\": excluded by the schema's layering, never learned"
                          if ex.any() else ""), fontsize=9, wrap=True)
    if annotate:
        for j in range(n):
            for i in range(n):
                if j == i:
                    continue
                if ex[j, i]:
                    ax.text(i, j, "excl.", ha="center", va="center", fontsize=MIN_PT, color="0.25")
                else:
                    ax.text(i, j, f"{e[j, i]:.2f}", ha="center", va="center", fontsize=MIN_PT,
                            color="black" if e[j, i] > 0.6 else "white")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    cb.set_label("P(parent → child)", fontsize=9)
    cb.ax.tick_params(labelsize=MIN_PT)
    return fig


def render_edge_marginals(edges: np.ndarray, names: Sequence[str], *, title: str = "Edge marginals",
                          annotate: bool | None = None, dpi: int = 150,
                          excluded: np.ndarray | None = None) -> bytes:
    """PNG bytes of the heat map of ``edges`` (``edges[j, i]`` = P(j → i)), values in [0, 1].

    ``annotate`` writes the probability into each cell (default: when n ≤ 12); ``excluded``
    (n × n booleans, e.g. the edges layering forbids) are drawn grey and marked "excl."
    instead of a probability of 0.00.
    """
    fig = edge_marginals_figure(edges, names, title=title, annotate=annotate, excluded=excluded)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def plot_edge_marginals(edges: np.ndarray, names: Sequence[str], path: str | Path, *,
                        title: str = "Edge marginals", annotate: bool | None = None,
                        excluded: np.ndarray | None = None) -> Path:
    """Write the heat map of :func:`render_edge_marginals` to ``path`` (PNG, atomically)."""
    data = render_edge_marginals(edges, names, title=title, annotate=annotate, excluded=excluded)
    p = Path(path)
    atomic_write_bytes(p, data)
    return p
