"""No secret ever printed (issue 35): one redaction (graspaff.store.url.shown) for every
store location a command prints, and a URL with a misspelt scheme refused in one line —
"did you mean postgresql://" — with its password masked, by every command that takes a
store, before anything could read it as a file name."""

from __future__ import annotations

import pytest

from graspaff.errors import StoreError
from graspaff.store.url import check_location, mask, password_of, secrets_in, shown

PW = "Sekr3t-pw"
BAD = {"misspelt scheme": f"postgresq://lab:{PW}@127.0.0.1:5432/lab",
       "one slash": f"postgresql:/lab:{PW}@127.0.0.1:5432/lab",
       "no slashes": f"postgres:lab:{PW}@127.0.0.1/lab",
       "another scheme": f"mysql://lab:{PW}@127.0.0.1/lab"}


@pytest.mark.parametrize("url", [*BAD.values(), f"postgresql://lab:{PW}@h/db",
                                 f"postgresql://h/db?user=lab&password={PW}&sslmode=require"])
def test_every_url_form_is_shown_without_its_password(url):
    assert PW not in shown(url) and "***" in shown(url)
    assert password_of(url) == PW
    assert secrets_in(["--store", url]) == [PW] and secrets_in([f"--store={url}"]) == [PW]


def test_paths_are_shown_as_they_are():
    for path in ("trials.sqlite", "/data/lab/trials.sqlite", "C:/lab/trials.sqlite",
                 "cup@home.sqlite", "./x:y.sqlite"):
        assert shown(path) == mask(path) == path
        check_location(path)


@pytest.mark.parametrize("form", sorted(BAD))
def test_a_misspelt_url_is_refused_in_one_line(form):
    with pytest.raises(StoreError) as e:
        check_location(BAD[form])
    text = str(e.value)
    assert "did you mean postgresql://" in text and PW not in text and "***" in text
    assert "\n" not in text


COMMANDS = [["store", "info", "{u}"], ["store", "import", "{csv}", "--store", "{u}"],
            ["store", "export", "{out}.csv", "--store", "{u}"],
            ["build", "--store", "{u}", "--out", "{out}.msgpack"],
            ["learn", "--data", "{u}"], ["simulate", "--store", "{u}"],
            ["follow", "--store", "{u}", "--table", "{out}.msgpack"],
            ["serve", "--store", "{u}", "--follow", "--table", "{out}.msgpack", "--duration", "0"],
            ["tui", "--store", "{u}"]]


@pytest.mark.parametrize("form", sorted(BAD))
@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: " ".join(c[:2]).replace("{u}", "URL"))
def test_every_command_refuses_a_misspelt_url_without_printing_its_password(cmd, form, tmp_path,
                                                                            capsys, bundled_csv):
    from graspaff.cli import main
    argv = [a.format(u=BAD[form], csv=bundled_csv, out=tmp_path / "x") for a in cmd]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert PW not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "did you mean postgresql://" in lines[0], lines
    assert list(tmp_path.iterdir()) == []   # nothing written, no file named after the URL


def test_the_cli_masks_a_password_a_library_message_would_quote(capsys):
    """The last line of defence: whatever the process writes, a command line's password
    never reaches stdout or stderr."""
    import sys

    from graspaff import cli
    old = sys.stdout, sys.stderr
    try:
        cli._mask_secrets(["store", "info", f"postgresql://lab:{PW}@h/db"])
        print(f"libpq said: password {PW} rejected")
        print(f"to stderr: {PW}", file=sys.stderr)
    finally:
        sys.stdout, sys.stderr = old
    out, err = capsys.readouterr()
    assert PW not in out + err and "password *** rejected" in out


def test_a_server_gone_while_opening_is_unavailable_not_a_bad_store(pg_cluster, schema, monkeypatch):
    """A connection the server closes between connect and the first query (a restart at
    that moment) is a reason to retry: StoreUnavailable, which the stations and the
    follower wait out, never 'not a usable trial store' (which they give up on)."""
    from graspaff.errors import StoreUnavailable
    from graspaff.store import TrialStore
    from graspaff.store.backends import PostgresDB
    url = pg_cluster.new_db()
    TrialStore(url, schema).close()

    def gone(self):
        raise StoreUnavailable("postgresql://…: the database cannot be reached (server closed "
                               "the connection unexpectedly)")
    monkeypatch.setattr(PostgresDB, "tables", gone)
    with pytest.raises(StoreUnavailable):
        TrialStore.open(url)
