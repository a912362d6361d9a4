"""The runtime's subcommands: ``graspaff query``, ``serve`` and ``client``, and the text
helpers they share (``humane``) and the text of an answer (``answer_text``).

Their imports of graspaff's own modules sit inside the functions on purpose: they buy
start-up time (``graspaff --help`` and every other command import none of this one's work).
"""
