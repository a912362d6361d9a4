"""The core's subcommands (``demo``, ``simulate``, ``store``, ``docs``): argument parsing and
the one line each prints; :mod:`graspaff.cli` dispatches to them by name."""
