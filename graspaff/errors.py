"""Errors a user of the core (schema, trial files, trial store) can cause.

::

    GraspaffError
    ├── InputError            a file the user gave is wrong; names file, line, column, value
    │   ├── SchemaError       the schema file
    │   └── TrialDataError    a trial CSV
    ├── StoreError            the trial store (wrong version, other schema, ...)
    │   ├── StoreUnavailable  the database cannot be reached now (network, server restart)
    │   └── LeaseLost         another terminal took this store or station over
    └── MissingExtraError     a subcommand needs an extra that is not installed

Every message says what was wrong and what would have been allowed; the CLI prints the
message and exits non-zero, never a traceback.
"""

from __future__ import annotations

__all__ = ["GraspaffError", "InputError", "MissingExtraError", "SchemaError", "StoreError",
           "LeaseLost", "StoreUnavailable", "TrialDataError", "describe"]


def describe(message: str, where: str | None = None, value: object = None,
             allowed: str | None = None) -> str:
    """The one shape of every user-facing error: ``where: message (got value); allowed: ...``."""
    text = (f"{where}: " if where else "") + message
    if value is not None:
        text += f" (got {value!r})"
    if allowed is not None:
        text += f"; allowed: {allowed}"
    return text


class GraspaffError(Exception):
    """Base of every error graspaff raises on purpose."""


class InputError(GraspaffError):
    """A user-supplied file is wrong. Carries where and what, for the message."""

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 column: str | None = None, value: object = None, allowed: str | None = None):
        self.file, self.line, self.column = file, line, column
        self.value, self.allowed, self.reason = value, allowed, message
        where = []
        if file is not None:
            where.append(str(file))
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(describe(message, ", ".join(where) or None, value, allowed))


class SchemaError(InputError):
    """The schema file is malformed or inconsistent."""


class TrialDataError(InputError):
    """A trial CSV is malformed: unknown or missing column, bad code, duplicate id, ..."""


class StoreError(GraspaffError):
    """The trial store cannot be used as asked (version, schema mismatch, unknown trial)."""


class StoreUnavailable(StoreError):
    """The store's database cannot be reached right now; retrying later may succeed.

    A write that raised this may or may not have been committed: writes carry
    client-generated ids, so retrying them never duplicates."""


class LeaseLost(StoreError):
    """This terminal's lease on the store (or its station) was taken over by another one."""


class MissingExtraError(GraspaffError):
    """A subcommand needs an optional dependency group that is not installed."""

    def __init__(self, command: str, extra: str, missing: str):
        self.command, self.extra, self.missing = command, extra, missing
        super().__init__(
            f"'graspaff {command}' needs the [{extra}] extra ({missing} is not installed); "
            f"install it with: pip install 'graspaff[{extra}]'")
