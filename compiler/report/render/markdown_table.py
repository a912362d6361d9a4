"""GitHub-flavoured markdown tables whose cells cannot break the table, and p values that
never print as nan."""

from __future__ import annotations

from typing import Sequence

from graspaff.compiler.report.findings import ORDER, THESIS_THREE, is_thesis_schema

__all__ = ["cell", "md_table", "net_format", "networks", "p_text", "thesis", "thesis_three"]


def md_table(headers: Sequence[str], rows: Sequence[Sequence[object]], align: str | None = None) -> str:
    """A GitHub-flavoured markdown table; ``align`` has one of ``l r c`` per column."""
    align = align or "l" + "r" * (len(headers) - 1)
    if len(align) != len(headers):
        raise ValueError(f"{len(align)} alignments for {len(headers)} columns")
    marks = {"l": ":--", "r": "--:", "c": ":-:"}
    lines = ["| " + " | ".join(cell(h) for h in headers) + " |",
             "|" + "|".join(marks[a] for a in align) + "|"]
    for r in rows:
        if len(r) != len(headers):
            raise ValueError(f"a row of {len(r)} cells under {len(headers)} headers: {r!r}")
        lines.append("| " + " | ".join(cell(c) for c in r) + " |")
    return "\n".join(lines)


def cell(x: object) -> str:
    """One table cell: ``|`` escaped (it would end the cell), line breaks as spaces."""
    text = str(x).replace("\r", " ").replace("\n", " ")
    return text.replace("\\|", "|").replace("|", "\\|")


def p_text(p: float, nd: int = 4) -> str:
    """A p value, or "undefined (all tied)" where the test has no statistic."""
    return "undefined (all tied)" if p != p else f"{p:.{nd}g}"


def net_format(x: float, nd: int = 2) -> str:
    """A number with ``nd`` decimals, "—" for NaN."""
    return "—" if x != x else f"{x:.{nd}f}"


def thesis(ctx) -> bool:
    """The report is on the thesis's own schema."""
    return is_thesis_schema(ctx.data.schema)


def networks(ctx) -> tuple[str, ...]:
    """The networks evaluated (``--networks``), in the report's order."""
    return tuple(getattr(ctx, "networks", ORDER))


def thesis_three(ctx) -> tuple[str, ...]:
    """The thesis's three networks (DP, EN, K2) among those evaluated."""
    return tuple(m for m in THESIS_THREE if m in networks(ctx))
