"""Where a store lives: a SQLite file path or a ``postgresql://`` URL, and how it is shown.

A URL's password is never printed or logged: every message names the store through
:func:`shown`, which replaces the password (and a ``password=`` query parameter) by ``***``.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import urlsplit

__all__ = ["is_url", "password_of", "scrub", "shown"]

_SCHEMES = ("postgresql://", "postgres://")


def is_url(where: object) -> bool:
    """Whether ``where`` names a PostgreSQL store (``postgresql://…`` or ``postgres://…``)."""
    return isinstance(where, str) and where.lower().startswith(_SCHEMES)


def password_of(url: str) -> str | None:
    """The password in ``url`` (userinfo or ``password=`` parameter), or ``None``."""
    try:
        pw = urlsplit(url).password
    except ValueError:
        pw = None
    m = re.search(r"[?&]password=([^&]*)", url)
    return pw or (m.group(1) if m else None)


def shown(where: str | Path) -> str:
    """``where`` as it may be printed: a URL with its password replaced by ``***``."""
    text = str(where)
    if not is_url(text):
        return text
    text = re.sub(r"^([a-zA-Z]+://[^/@?#]*?:)[^/@?#]*@", r"\1***@", text)
    return re.sub(r"([?&]password=)[^&]*", r"\1***", text)


def scrub(message: str, url: str | None) -> str:
    """``message`` with ``url`` shown masked and any occurrence of its password removed."""
    if not url or not is_url(url):
        return message
    message = message.replace(url, shown(url))
    pw = password_of(url)
    if pw:
        message = message.replace(pw, "***")
    return message
