"""Rendering the report: ``markdown`` (report.md from the computed facts), ``markdown_robust``
(the robustness section), ``markdown_table`` (tables whose cells always match their header)
and ``html`` (report.html, self-contained, figures embedded)."""
