"""The query protocol, with no I/O: the message table (``wire``), frozen messages
(``messages``), the codec (``codec``, the public face), the responder (request + table →
answers, ``responder``) with its precompiled hot path (``fastpath``), JSON lines
(``jsonlines``), schema identity (``identity``) and the DBC renderer (``dbc``)."""
