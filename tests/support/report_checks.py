"""Independent checks of a rendered report (imported as ``from report_checks import ...``):
a tie-aware Friedman test by hand, the tables of report.md as a CommonMark renderer sees
them, the printed size of every figure text at A4 text width, and the ``checked_figures``
fixture that checks every figure a test saves (import it into the test module)."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

A4_TEXT_WIDTH_IN = 6.3        # 210 mm - 2 x 25 mm margins
TIE = 1e-9


def tie_aware_friedman(rows, tol: float = TIE) -> tuple[float, float]:
    """Friedman's chi-square with mid-ranks and the tie correction, values within ``tol`` of
    each other tied (written from the textbook formula, not from scipy's)."""
    from scipy.stats import chi2
    x = np.asarray(rows, dtype=float)
    n, k = x.shape
    ranks = np.zeros_like(x)
    ties = 0.0
    for i, row in enumerate(x):
        order = sorted(range(k), key=lambda j: row[j])
        groups, cur = [], [order[0]]
        for j in order[1:]:
            if row[j] - row[cur[-1]] <= tol:
                cur.append(j)
            else:
                groups.append(cur)
                cur = [j]
        groups.append(cur)
        pos = 1
        for g in groups:
            for j in g:
                ranks[i, j] = pos + (len(g) - 1) / 2
            pos += len(g)
            ties += len(g) ** 3 - len(g)
    r = ranks.sum(axis=0)
    stat = 12.0 / (n * k * (k + 1)) * float((r ** 2).sum()) - 3.0 * n * (k + 1)
    denom = 1.0 - ties / (n * k * (k * k - 1))
    if denom <= 0:
        return float("nan"), float("nan")
    stat /= denom
    return stat, float(chi2.sf(stat, k - 1))


def _split(line: str) -> list[str]:
    """Cells of one table line, split on unescaped pipes."""
    body = line.strip()
    assert body.startswith("|") and body.endswith("|") and not body.endswith("\\|"), line
    return [c.strip() for c in re.split(r"(?<!\\)\|", body[1:-1])]


def tables(markdown: str) -> list[dict]:
    """Every table markdown-it finds: ``head`` and ``rows`` (cell texts as rendered) and
    the source lines; asserts that each source row has exactly the header's cell count."""
    from graspaff.compiler.report.render.html import markdown_parser
    tokens = markdown_parser().parse(markdown)
    lines = markdown.splitlines()
    out, k = [], 0
    while k < len(tokens):
        tok = tokens[k]
        if tok.type != "table_open":
            k += 1
            continue
        a, b = tok.map
        src = lines[a:b]
        head = _split(src[0])
        for line in src[2:]:
            assert len(_split(line)) == len(head), (len(_split(line)), len(head), line)
        rows, row, cells = [], None, []
        k += 1
        while tokens[k].type != "table_close":
            t = tokens[k]
            if t.type == "tr_open":
                row = []
            elif t.type == "inline":
                row.append(t.content)
            elif t.type == "tr_close":
                rows.append(row)
            k += 1
        out.append({"head": rows[0], "rows": rows[1:], "source": src, "line": a})
        assert len(rows) - 1 == len(src) - 2, "markdown-it lost a row"
        for r in rows:
            assert len(r) == len(rows[0]), r
        k += 1
    return out


def table_after(markdown: str, heading: str) -> dict:
    """The first table after the first line that starts with ``heading``."""
    start = next(i for i, l in enumerate(markdown.splitlines()) if l.startswith(heading))
    return next(t for t in tables(markdown) if t["line"] > start)


def images(markdown: str) -> list[str]:
    """The sources of every image markdown-it parses (a broken reference is not an image)."""
    from graspaff.compiler.report.render.html import markdown_parser
    out = []
    for tok in markdown_parser().parse(markdown):
        for child in tok.children or ():
            if child.type == "image":
                out.append(child.attrGet("src"))
    return out


def small_texts(fig, min_pt: float = 8.0) -> list[tuple[str, float]]:
    """Visible texts of ``fig`` that print under ``min_pt`` points when the figure is scaled
    to the A4 text width (never enlarged)."""
    from matplotlib.text import Text
    fig.canvas.draw()
    scale = min(1.0, A4_TEXT_WIDTH_IN / fig.get_figwidth())
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    return [(t.get_text(), t.get_fontsize() * scale) for t in texts
            if t.get_fontsize() * scale < min_pt - 1e-9]


def assert_reviewable(out) -> str:
    """What a reviewer checks on any schema: every table parses with its cells, every image
    resolves, no "nan" anywhere, report.html embeds every figure. Returns report.md."""
    md = (out / "report.md").read_text()
    tables(md)
    srcs = images(md)
    assert len(srcs) == md.count("![")
    for src in srcs:
        assert (out / src).is_file(), src
    assert not re.search(r"\bnan\b", md, re.I), re.search(r".{40}\bnan\b.{40}", md, re.I)
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(srcs) and 'src="figures/' not in page
    return md


def check_figure_text(fig):
    """Every visible text ≥ 8 pt when printed at A4 text width; no two titles overlap."""
    from matplotlib.text import Text
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    small = small_texts(fig)                      # printed at A4 text width
    assert not small, small[:5]
    titles = [t for t in texts if t is getattr(fig, "_suptitle", None)]
    for ax in fig.axes:
        titles += [t for t in (ax.title, ax._left_title, ax._right_title) if t.get_text().strip()]
    boxes = [t.get_window_extent(r) for t in titles]
    for leg in fig.legends:                       # figure legends must not cover a title either
        titles.append(leg.get_title())
        boxes.append(leg.get_window_extent(r))
    for (a, ta), (b, tb) in itertools.combinations(zip(boxes, titles), 2):
        assert not a.overlaps(b), (ta.get_text(), tb.get_text())
    # legends sit outside the data: no legend box overlaps an axes that shows data
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    for leg in legends:
        box = leg.get_window_extent(r)
        for ax in fig.axes:
            if ax.axison and ax.get_label() != "<colorbar>":
                assert not box.overlaps(ax.get_window_extent(r)), "a legend covers the data"


@pytest.fixture()
def checked_figures(monkeypatch):
    from graspaff.compiler.report import figures
    seen = []
    real = figures.save_figure

    def save(fig, path):
        check_figure_text(fig)
        seen.append(str(path))
        real(fig, path)
    monkeypatch.setattr(figures, "save_figure", save)
    from graspaff.compiler.report import heatmap
    real_heat = heatmap.edge_marginals_figure

    def heat(*a, **kw):
        fig = real_heat(*a, **kw)
        check_figure_text(fig)
        seen.append("heatmap")
        return fig
    monkeypatch.setattr(heatmap, "edge_marginals_figure", heat)
    return seen
