"""``report.html``: the rendered ``report.md`` as one self-contained page.

The markdown is rendered by markdown-it-py (CommonMark plus GFM tables, the same renderer the
tests parse the tables with), and every figure the report links under ``figures/`` is
embedded as a ``data:image/png;base64`` URI, so the page opens in any browser with no
Markdown viewer, no network and no sibling files. A figure the page links but that is not on
disk is an error (it would be a broken image), not a silent gap.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

__all__ = ["render_html", "markdown_parser"]

_CSS = """body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:62em;
margin:2em auto;padding:0 1em;line-height:1.45;color:#111}
table{border-collapse:collapse;margin:1em 0;font-size:.9em}
th,td{border:1px solid #bbb;padding:.2em .5em;vertical-align:top}
th{background:#f0f0f0}tr:nth-child(even) td{background:#fafafa}
img{max-width:100%;height:auto;display:block;margin:1em 0}
blockquote{border-left:4px solid #bbb;margin-left:0;padding-left:1em;color:#333}
code{background:#f4f4f4;padding:0 .2em}"""


def markdown_parser():
    """The CommonMark parser with GFM tables used for ``report.html`` and its tests."""
    from markdown_it import MarkdownIt
    return MarkdownIt("commonmark", {"html": False}).enable("table")


def render_html(markdown: str, base: str | Path, title: str) -> str:
    """The page for ``markdown``; image sources are resolved against ``base`` and embedded."""
    md = markdown_parser()
    tokens = md.parse(markdown)
    base = Path(base)
    for tok in tokens:
        for child in tok.children or ():
            if child.type != "image":
                continue
            src = child.attrGet("src") or ""
            if src.startswith("data:"):
                continue
            path = base / src
            if not path.is_file():
                raise FileNotFoundError(f"report.md links {src}, which is not in {base}")
            data = base64.b64encode(path.read_bytes()).decode("ascii")
            child.attrSet("src", f"data:image/png;base64,{data}")
    body = md.renderer.render(tokens, md.options, {})
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            f"{body}</body>\n</html>\n")
