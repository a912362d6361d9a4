"""The compiler's subcommands (``learn``, ``report``, ``build``, ``export-c``): argument
parsing and composition only; the work lives in the subpackages beside this one.

Their imports of graspaff's own modules sit inside the functions on purpose: they buy
start-up time (``graspaff --help`` and every other command import none of this one's work).
"""
