"""The runtime's subcommands: ``graspaff query``, ``serve`` and ``client``, and the text
helpers they share (``humane``)."""
