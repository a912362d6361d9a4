"""Errors of the runtime: bad table files, bad queries and bad protocol frames.

::

    GraspaffError                      (graspaff.errors)
    ├── TableError                     a table file cannot be served
    │   ├── TableReadError             the file cannot be read (missing, permissions, ...)
    │   ├── TruncatedTableError        the file ends before the table does
    │   ├── CorruptTableError          not valid msgpack, trailing bytes, inconsistent blocks
    │   ├── NotATableError             valid msgpack, but not a graspaff table
    │   ├── TableVersionError          a format version this runtime does not read
    │   ├── ChecksumError              the payload does not match its SHA-256
    │   ├── TableLimitError            a field or the file exceeds the loader's limits
    │   ├── MissingBlockError          a required field or block is absent
    │   └── StrideMismatchError        the mixed-radix strides do not match the schema
    ├── QueryError                     a query names something the table does not have
    │   ├── UnknownObject              not a catalog object
    │   ├── UnknownVariable            not a variable of the schema (or of that role)
    │   ├── ValueOutOfRange            a code, state, action or weight outside what is allowed
    │   └── UnknownNetwork             no network of that name or index
    ├── ProtocolError                  a frame cannot be decoded; carries its wire error code
    └── SchemaMismatch                 the server's table is for another schema than the client's

Every class carries a short machine ``code`` (the socket/CAN protocol sends it) and a
message naming the field, the bad value and what is allowed. Table errors name the file
(or ``<bytes>``) they were raised for.
"""

from __future__ import annotations

import enum

from graspaff.errors import GraspaffError, describe

__all__ = ["ChecksumError", "CorruptTableError", "MissingBlockError", "NotATableError",
           "ProtocolError", "QueryError", "SchemaMismatch", "StrideMismatchError", "TableError", "TableLimitError",
           "TableReadError", "TableVersionError", "TruncatedTableError", "UnknownNetwork",
           "UnknownObject", "UnknownVariable", "ValueOutOfRange"]


class TableError(GraspaffError):
    """A compiled table cannot be loaded; nothing of it is served."""

    code = "bad_table"

    def __init__(self, message: str, *, source: str | None = None):
        self.reason, self.source = message, source
        super().__init__(f"{source}: {message}" if source else message)

    def with_source(self, source: str) -> "TableError":
        """The same error naming ``source`` (the loader layers add the path)."""
        err = type(self).__new__(type(self))
        TableError.__init__(err, self.reason, source=source)
        return err


class TableReadError(TableError):
    """The file could not be read at all."""

    code = "unreadable"


class TruncatedTableError(TableError):
    """The data ends before the table does (a partial copy or an interrupted write)."""

    code = "truncated"


class CorruptTableError(TableError):
    """The bytes are not a well-formed table: bad msgpack, wrong types, trailing data, rows
    that do not sum to the fixed-point scale, block sizes that do not match their shape."""

    code = "corrupt"


class NotATableError(TableError):
    """Valid msgpack that does not declare the graspaff table format."""

    code = "not_a_table"


class TableVersionError(TableError):
    """A table format version other than the one this runtime reads."""

    code = "version"


class ChecksumError(TableError):
    """The payload's SHA-256 differs from the one recorded in the container."""

    code = "checksum"


class TableLimitError(TableError):
    """The file, a string, a binary field or a count is larger than the loader accepts."""

    code = "limit"


class MissingBlockError(TableError):
    """A required field, network block or block reference is missing."""

    code = "missing_block"


class StrideMismatchError(TableError):
    """The stored mixed-radix strides or block shapes do not follow from the schema."""

    code = "stride_mismatch"


class QueryError(GraspaffError):
    """A query the table cannot answer as asked; the message names field and allowed values."""

    code = "bad_query"

    def __init__(self, message: str, *, field: str | None = None, value: object = None,
                 allowed: str | None = None):
        self.field, self.value, self.allowed, self.reason = field, value, allowed, message
        super().__init__(describe(message, field, value, allowed))


class UnknownObject(QueryError):
    """The object name is not in the table's catalog."""

    code = "unknown_object"


class UnknownVariable(QueryError):
    """A feature or action variable name that the schema does not have."""

    code = "unknown_variable"


class ValueOutOfRange(QueryError):
    """A code, state name, action index or weight vector outside the allowed range."""

    code = "out_of_range"


class UnknownNetwork(QueryError):
    """No network of that name or index in the table."""

    code = "unknown_network"


class ErrorCode(enum.IntEnum):
    """Why a request was refused (the ``code`` byte of an ERROR frame). It lives here, beside
    :class:`ProtocolError` which carries one, so that the error tree imports nothing above it;
    it is exported from :mod:`graspaff.runtime.protocol.wire` with the protocol's other numbers
    (not in this module's ``__all__``, which lists the error classes)."""

    UNKNOWN_MESSAGE = 1      # id offset is not a request this protocol defines
    BAD_LENGTH = 2           # payload is not exactly 8 bytes
    VALUE_OUT_OF_RANGE = 3   # a field holds a value outside its range (field index, value)
    UNKNOWN_NETWORK = 4      # network id >= number of networks in the table
    NO_TABLE = 5             # no table is loaded (yet, or the last load failed)
    UNKNOWN_OBJECT = 6       # catalog object id >= catalog size
    INTERNAL = 7             # the runtime failed unexpectedly (logged by the server)


class ProtocolError(GraspaffError):
    """A frame that the query protocol refuses; carries what the ERROR frame reports: the
    :class:`ErrorCode`, the request's seq and id offset, the index of
    the offending field in the request's field list and its value (255 / 0: not applicable).
    Raised by the codec (``protocol.py``), answered as an ERROR frame by the responder."""

    def __init__(self, code, message: str, *, seq: int = 0, request: int = 0xFF,
                 field_index: int = 0xFF, value: int = 0):
        self.code, self.seq, self.request = ErrorCode(code), seq, request
        self.field_index, self.value = field_index, value
        super().__init__(message)



class SchemaMismatch(GraspaffError):
    """The server answers from a table of another schema than the one the client encodes
    with: its answers would be read with the wrong variables and states. ``ours`` and
    ``theirs`` are the two schemas' descriptions (name and/or digest prefix)."""

    code = "schema_mismatch"

    def __init__(self, message: str, *, ours: str = "", theirs: str = ""):
        self.ours, self.theirs = ours, theirs
        super().__init__(message)
