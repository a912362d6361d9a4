"""The core's subcommands (``demo``, ``simulate``, ``store``, ``docs``): argument parsing and
the one line each prints; :mod:`graspaff.cli` dispatches to them by name.

Their imports of graspaff's own modules sit inside the functions on purpose: they buy
start-up time (``graspaff --help`` and every other command import none of this one's work).
"""
