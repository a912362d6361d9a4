"""The compiler's subcommands (``learn``, ``report``, ``build``, ``export-c``): argument
parsing and composition only; the work lives in the subpackages beside this one.
"""
