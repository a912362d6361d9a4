"""Exact answers from learned networks: which axes an answer depends on (``relevance``),
variable elimination (``elimination``), the compact stability / PDA / PEA / support answers
(``inference``), the meanings of an unknown feature (``unknowns``), credible intervals
(``uncertainty``) and the thesis's affordance summaries (``affordances``).

Imports ``learn`` (networks and their counts), never ``evaluate``, ``report`` or ``emit``.
"""
