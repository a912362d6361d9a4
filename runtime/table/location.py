"""Where the compiled table is: one rule for every command that reads or writes one.

``build``, ``query``, ``serve``, ``export-c`` and ``tui`` all ask this module, so a table
that ``build`` wrote is the table ``query`` answers from, whatever the working directory:

1. ``--table FILE`` (``build`` also takes ``--out``), if given;
2. else the ``GRASPAFF_TABLE`` environment variable, if set and not empty;
3. else the per-user data directory, ``$XDG_DATA_HOME/graspaff/table.msgpack``
   (``~/.local/share/graspaff/table.msgpack`` when ``XDG_DATA_HOME`` is unset) — where
   ``build`` writes by default; a reader uses it when it exists;
4. else (readers only) the table shipped inside the package.

``demo`` is the one exception, and on purpose: it shows the shipped data end to end, so it
never reads rules 2 and 3 (a user's own build must not change what the demo does or make it
rebuild behind their back). It uses ``--table FILE`` if given, else the shipped table, and
writes only into its own work folder (:func:`table_for_demo`).

Every command prints the :class:`TableLocation` it used (path and which rule chose it).
Standard library only: the controller runtime uses it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from graspaff.runtime.table.lookup import default_table_path
from graspaff.errors import InputError

__all__ = ["ENV_VAR", "RULE", "TableLocation", "table_for_demo", "table_for_reading",
           "table_for_writing", "user_table_path"]

ENV_VAR = "GRASPAFF_TABLE"
USER_FILE = "table.msgpack"

#: The rule in one line, for ``--help`` texts (docs/cli.md "Which table" says the same).
RULE = ("--table FILE, else $GRASPAFF_TABLE, else the table 'graspaff build' wrote in "
        "$XDG_DATA_HOME/graspaff, else the shipped table")


@dataclass(frozen=True)
class TableLocation:
    """A table path and the rule that chose it (``--table``, ``GRASPAFF_TABLE``,
    ``user data dir`` or ``shipped``)."""

    path: Path
    source: str

    def __str__(self) -> str:
        return f"{self.path} (from {self.source})"


def user_table_path() -> Path | None:
    """``$XDG_DATA_HOME/graspaff/table.msgpack`` (XDG default: ``~/.local/share``);
    ``None`` when neither ``XDG_DATA_HOME`` nor a home folder is known (a service account)."""
    base = os.environ.get("XDG_DATA_HOME") or ""
    if os.path.isabs(base):  # XDG: a relative value is invalid and ignored
        return Path(base) / "graspaff" / USER_FILE
    try:
        return Path.home() / ".local" / "share" / "graspaff" / USER_FILE
    except (RuntimeError, KeyError):
        return None


def _explicit(explicit: str | os.PathLike | None, flag: str) -> TableLocation | None:
    if explicit:
        return TableLocation(Path(explicit), flag)
    env = os.environ.get(ENV_VAR)
    if env:
        return TableLocation(Path(env), ENV_VAR)
    return None


def table_for_reading(explicit: str | os.PathLike | None = None, *,
                      flag: str = "--table") -> TableLocation:
    """The table a reader uses: ``--table``, ``GRASPAFF_TABLE``, the user's table if it
    exists, else the shipped one (which may itself be missing in a stripped install)."""
    loc = _explicit(explicit, flag)
    if loc is not None:
        return loc
    user = user_table_path()
    if user is not None and user.is_file():
        return TableLocation(user, "user data dir")
    return TableLocation(Path(default_table_path()), "shipped")


def table_for_writing(explicit: str | os.PathLike | None = None, *,
                      flag: str = "--table") -> TableLocation:
    """The table a writer replaces: ``--table``, ``GRASPAFF_TABLE``, else the user's table.

    Only the per-user data directory is created when missing; an explicit path's folder
    must exist (a typo should not silently make folders)."""
    loc = _explicit(explicit, flag)
    if loc is not None:
        return loc
    user = user_table_path()
    if user is None:
        raise InputError("no per-user data directory (no XDG_DATA_HOME and no home folder)",
                         allowed=f"--table FILE or {ENV_VAR}")
    try:
        user.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the per-user data directory: {exc.strerror or exc}",
                         file=str(user.parent),
                         allowed=f"a writable XDG_DATA_HOME, or --table FILE / {ENV_VAR}") from None
    return TableLocation(user, "user data dir")


def table_for_demo(explicit: str | os.PathLike | None = None) -> TableLocation:
    """The table ``demo`` starts from: ``--table`` if given, else the shipped one.

    Never ``GRASPAFF_TABLE`` or the per-user table: the demo shows the shipped data, and a
    table the user built must not change its answers (nor make it rebuild silently)."""
    if explicit:
        return TableLocation(Path(explicit), "--table")
    return TableLocation(Path(default_table_path()), "shipped")
