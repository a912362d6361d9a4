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

__all__ = ["plot_edge_marginals", "render_edge_marginals"]


def render_edge_marginals(edges: np.ndarray, names: Sequence[str], *, title: str = "Edge marginals",
                          annotate: bool | None = None, dpi: int = 120) -> bytes:
    """PNG bytes of the heat map of ``edges`` (``edges[j, i]`` = P(j → i)), values in [0, 1].

    ``annotate`` writes the probability into each cell (default: when n ≤ 12).
    """
    # An explicit Agg canvas: no pyplot, no global backend switch, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    e = np.asarray(edges, dtype=float)
    n = len(names)
    if e.shape != (n, n):
        raise ValueError(f"edges must be {n} × {n} for {n} names, got {e.shape}")
    annotate = n <= 12 if annotate is None else annotate
    size = max(4.5, 0.55 * n + 2.5)
    fig = Figure(figsize=(size + 1.0, size))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(e, cmap="viridis", vmin=0.0, vmax=1.0, interpolation="nearest")
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticklabels(names, rotation=45, ha="right")
    ax.set_yticklabels(names)
    ax.set_xlabel("child (edge to)")
    ax.set_ylabel("parent (edge from)")
    ax.set_title(title)
    if annotate:
        for j in range(n):
            for i in range(n):
                if j != i:
                    ax.text(i, j, f"{e[j, i]:.2f}", ha="center", va="center", fontsize=9,
                            color="black" if e[j, i] > 0.6 else "white")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="P(parent → child)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def plot_edge_marginals(edges: np.ndarray, names: Sequence[str], path: str | Path, *,
                        title: str = "Edge marginals", annotate: bool | None = None) -> Path:
    """Write the heat map of :func:`render_edge_marginals` to ``path`` (PNG, atomically)."""
    data = render_edge_marginals(edges, names, title=title, annotate=annotate)
    p = Path(path)
    atomic_write_bytes(p, data)
    return p
