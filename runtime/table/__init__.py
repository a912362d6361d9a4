"""The compiled table: its file format (``format``), the loader and the constant-time lookups
(``lookup``), query specs (``spec``), hot reload (``reload``) and where a command finds the
table (``location``). Standard library and msgpack only."""
