"""The thesis's evaluation: leave-one-object-out KL and Friedman (``loo``), link strengths
(``linkstrength``) and the measured meanings of unknown (``unknown_eval``).

Imports ``learn`` and ``infer``; never ``report`` or ``emit``.
"""
