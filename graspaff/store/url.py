"""Where a store lives: a SQLite file path or a ``postgresql://`` URL, and how it is shown.

A URL's password is never printed or logged. There is one redaction, :func:`shown`: every
message, log line, progress line, screen and INFO answer that names a store location names
it through it (the password — in the userinfo or a ``password=`` parameter — becomes
``***``). It masks what *looks like* a URL too, whatever its scheme, so a location with a
misspelt scheme (``postgresq://user:SECRET@…``, ``postgresql:/…``) is masked as well; and
:func:`check_location` refuses such a location in one line ("did you mean postgresql://")
before anything could treat it as a file path and print it whole. :func:`secrets_in` lists
the passwords of a command line, for the CLI's last line of defence
(:class:`graspaff.cli` masks them in everything the process writes to stdout and stderr).
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from urllib.parse import unquote, urlsplit

from graspaff.errors import StoreError

__all__ = ["check_location", "is_url", "looks_like_url", "mask", "password_of", "scrub",
           "secrets_in", "shown"]

_SCHEMES = ("postgresql://", "postgres://")
# "scheme:" then "/" (postgresql:/…, postgresql://…) or a userinfo "…@" (postgresql:u:p@h):
# a scheme of two letters or more, so a Windows drive ("C:\…") is never one.
_URLISH = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]+):(?://?|[^/\s]*@)")
# user:password@ in a userinfo, after the scheme's ':' or '/' (any number of slashes)
_USERINFO = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]+:/*[^/:@?#\s]*):([^@?#\s]*)@")
_PARAM = re.compile(r"([?&;\s]password=)([^&\s]*)", re.IGNORECASE)


def is_url(where: object) -> bool:
    """Whether ``where`` names a PostgreSQL store (``postgresql://…`` or ``postgres://…``)."""
    return isinstance(where, str) and where.lower().startswith(_SCHEMES)


def looks_like_url(where: object) -> bool:
    """Whether ``where`` reads as a URL of any scheme (``name:/…``, ``name://…``,
    ``name:…@…``) rather than a file path."""
    return isinstance(where, str) and bool(_URLISH.match(where.strip()))


def password_of(url: str) -> str | None:
    """The password in a URL-looking ``url`` (userinfo or ``password=`` parameter), or
    ``None``; also for a misspelt scheme."""
    if not isinstance(url, str):
        return None
    m = _USERINFO.match(url.strip())
    pw = m.group(2) if m else None
    if pw is None and is_url(url):
        try:
            pw = urlsplit(url).password
        except ValueError:
            pw = None
    q = _PARAM.search(url)
    return pw or (q.group(2) if q else None) or None


def mask(text: str) -> str:
    """``text`` with the password of a URL-looking location replaced by ``***``."""
    text = str(text)
    if not looks_like_url(text) and "password=" not in text.lower():
        return text
    text = _USERINFO.sub(r"\1:***@", text.strip(), count=1) if looks_like_url(text) else text
    return _PARAM.sub(r"\1***", text)


def shown(where: str | Path) -> str:
    """``where`` as it may be printed: a URL (any scheme) with its password as ``***``."""
    return mask(str(where))


def scrub(message: str, url: str | None) -> str:
    """``message`` with ``url`` shown masked and any occurrence of its password removed."""
    if not url:
        return message
    message = message.replace(url, shown(url))
    pw = password_of(url)
    if pw:
        message = message.replace(pw, "***")
        if unquote(pw) != pw:
            message = message.replace(unquote(pw), "***")
    return message


def secrets_in(argv) -> list[str]:
    """The passwords found in the URL-looking items of a command line (``--store=URL`` too),
    longest first: what must never appear in the process's output."""
    out = set()
    for item in argv or ():
        item = str(item)
        for part in (item, item.partition("=")[2]):
            pw = password_of(part) if looks_like_url(part) or "password=" in part.lower() else None
            if pw and len(pw) >= 3:
                out.update({pw, unquote(pw)})
    return sorted(out, key=len, reverse=True)


def check_location(where: str | Path, what: str = "store") -> None:
    """Raise :class:`StoreError` (one line, the password masked) when ``where`` looks like a
    URL but is not a ``postgresql://`` one: a misspelt scheme must not be taken for a file
    name (and printed whole)."""
    text = str(where).strip()
    if is_url(text) or not looks_like_url(text):
        return
    scheme = _URLISH.match(text).group(1)
    close = difflib.get_close_matches(scheme.lower(), ["postgresql", "postgres"], n=1, cutoff=0.5)
    if scheme.lower() in ("postgresql", "postgres"):
        why = f"{scheme}: needs two slashes"
    elif close:
        why = f"unknown scheme {scheme!r}"
    else:
        why = f"unknown scheme {scheme!r} (a store is a SQLite file or a postgresql:// URL)"
    raise StoreError(f"{shown(text)}: not a {what} location: {why}; did you mean "
                     f"postgresql://USER:PASSWORD@HOST:PORT/DB ?")
