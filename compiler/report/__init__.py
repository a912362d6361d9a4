"""``graspaff report``: assembles the evaluation into report.md (``assemble``, ``markdown``),
checks each thesis finding (``findings``, ``thesis_tables``), varies the settings
(``sensitivity``) and draws the figures (``figures``, ``heatmap``).

Imports ``learn``, ``infer`` and ``evaluate``; never ``emit``.
"""
