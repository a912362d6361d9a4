"""What the compiler writes: the compiled table's payload (``tables``) and its read-back check
(``verify``: every answer through the runtime against the exact one), the build's change
summary (``table_diff``) and the C99 export with its toolchain checks (``export_c``,
its private parts in ``_c/``, ``c_toolchain``).

Imports ``infer`` for the compact answers' types and the runtime's format module; never
``evaluate`` or ``report``.
"""
