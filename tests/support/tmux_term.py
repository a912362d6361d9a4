"""A real terminal for the TUI tests: a detached tmux session on a private server socket
under the test's ``tmp_path`` (nothing left behind), keys in, screen text out, SIGKILL.

tmux is driven through libtmux (server, session, pane: respawn, send-keys, capture-pane);
what is ours is the waiting (for text, for a settled screen, for the exit status) and the
store checks."""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from graspaff.store import TrialStore

TIMEOUT = 30.0  # generous: the machine is shared; polling returns as soon as text shows

needs_tmux = [
    pytest.mark.tmux,
    pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed"),
    pytest.mark.skipif(importlib.util.find_spec("libtmux") is None,
                       reason="could not import libtmux (pip install -e '.[test]')"),
]


class Terminal:
    """One tmux session (``width`` × ``height``) running one command at a time, driven through
    libtmux (its own server on a socket under the test's folder)."""

    def __init__(self, workdir, width: int = 80, height: int = 24):
        import libtmux
        self.sock = str(workdir / "tmux.sock")
        self.name = "tui"
        self.workdir = workdir
        self.server = libtmux.Server(socket_path=self.sock)
        self.session = self.server.new_session(session_name=self.name, x=width, y=height,
                                               attach=False)
        self.session.set_option("remain-on-exit", "on")
        self.pane = self.session.active_window.active_pane

    def run(self, argv: list[str]) -> None:
        # Without COLUMNS/LINES (pytest exports them): the program must ask the terminal.
        # The exit status is written to a file by a shell around it (tmux's own
        # #{pane_dead_status} is sometimes never filled in).
        self._status = self.workdir / f"exit-{time.monotonic_ns()}"
        cmd = (f"cd {shlex.quote(str(self.workdir))} && env -u COLUMNS -u LINES "
               f"{shlex.join(argv)}; echo $? > {shlex.quote(str(self._status))}")
        self.pane.respawn(shell=cmd, kill=True)

    def resize(self, width: int, height: int) -> None:
        self.session.active_window.resize(width=width, height=height)

    def screen(self, joined: bool = False) -> str:
        """The visible text; ``joined``: lines the terminal wrapped are joined again."""
        return "\n".join(self.pane.capture_pane(join_wrapped=joined)) + "\n"

    def history(self, lines: int = 200) -> str:
        """The visible text and up to ``lines`` lines scrolled above it, wrapped lines joined
        (what a program printed before it exited, if the screen since filled)."""
        return "\n".join(self.pane.capture_pane(start=-lines, join_wrapped=True)) + "\n"

    def keys(self, *keys: str) -> None:
        for k in keys:  # one at a time: an Escape followed by a key would read as alt+key
            self.pane.send_keys(k, enter=False)

    def burst(self, *keys: str) -> None:
        """Several keys in one write (as a bouncing switch or key repeat delivers them)."""
        self.pane.cmd("send-keys", *keys)

    def wait_for(self, pattern: str, timeout: float = TIMEOUT) -> re.Match:
        end = time.monotonic() + timeout
        while True:
            m = re.search(pattern, self.screen())
            if m:
                return m
            if time.monotonic() > end:
                raise AssertionError(f"{pattern!r} not on screen after {timeout} s:\n{self.screen()}")
            time.sleep(0.03)

    def settled(self, quiet: float = 0.3, timeout: float = TIMEOUT) -> str:
        """The screen once it stops changing for ``quiet`` seconds."""
        end = time.monotonic() + timeout
        last = self.screen()
        while time.monotonic() < end:
            time.sleep(quiet)
            now = self.screen()
            if now == last:
                return now
            last = now
        return last

    def _pane(self, fmt: str) -> str:
        return "".join(self.pane.display_message(fmt, get_text=True)).strip()

    def pid(self) -> int:
        """The program's process id (the shell around it waits for it)."""
        shell = self._pane("#{pane_pid}")
        end = time.monotonic() + TIMEOUT
        while True:
            kids = subprocess.run(["pgrep", "-P", shell], capture_output=True, text=True)
            pids = [int(p) for p in kids.stdout.split()]
            if pids:
                return pids[0]
            if time.monotonic() > end:
                raise AssertionError(f"no program running in the pane:\n{self.screen()}")
            time.sleep(0.02)

    def dead(self) -> bool:
        return self._pane("#{pane_dead}") == "1"

    def exit_status(self, timeout: float = TIMEOUT) -> int:
        """The exit status of the program started by :meth:`run`, once it has ended."""
        end = time.monotonic() + timeout
        while True:
            if self._status.exists() and self._status.read_text().strip():
                return int(self._status.read_text())
            if time.monotonic() > end:
                raise AssertionError(f"still running:\n{self.screen()}")
            time.sleep(0.05)

    def sigkill(self) -> None:
        """SIGKILL the program (not the shell around it) and wait until it is gone."""
        pid = self.pid()
        os.kill(pid, signal.SIGKILL)
        end = time.monotonic() + TIMEOUT
        while os.path.exists(f"/proc/{pid}") and not self._zombie(pid):
            if time.monotonic() > end:
                raise AssertionError("the TUI did not die")
            time.sleep(0.02)

    @staticmethod
    def _zombie(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            return True

    def close(self) -> None:
        if self.server.is_alive():
            self.server.kill()
        if os.path.exists(self.sock):
            os.unlink(self.sock)


def tui_argv(store, *extra: str, objects: str = "cup,dvd", reps: int = 1,
             operator: str | None = "tmux") -> list[str]:
    """``graspaff tui`` on ``store`` with a small plan and no table (unless ``extra`` says)."""
    argv = [sys.executable, "-m", "graspaff", "tui", "--store", str(store), "--objects",
            objects, "--reps-min", str(reps), "--reps-max", str(reps),
            "--table", str(store.parent / "t.msgpack")]
    if operator is not None:
        argv += ["--operator", operator]
    return argv + list(extra)


def shown_ids(screen: str) -> set[int]:
    """Every trial id the screen claims is recorded: the status line and the labels table."""
    ids = {int(m) for m in re.findall(r"recorded #(\d+)", screen)}
    in_table = re.search(r"Latest labels(.*?)╰", screen, re.S)
    if in_table:
        ids |= {int(m) for m in re.findall(r"│ (\d+)\s{2,}\S", in_table.group(1))}
    return ids


def banner(screen: str) -> list[str]:
    """The trial's banner and its object/action lines (what a restart must show again)."""
    out = []
    for line in screen.splitlines():
        m = re.search(r"TRIAL (item \d+/\d+|off plan)\s+(.*?)(\s+◀ NEW TRIAL)?\s*[│┃]", line)
        if m:
            out.append(f"{m.group(1)} {m.group(2)}")
        m = re.match(r"[│┃] (object|grasp|probe)\s{2,}(.*?)\s*(◀ changed)?\s*[│┃]$", line)
        if m:
            out.append(f"{m.group(1)} {m.group(2)}")
    return out


def check_store(path, shown: set[int]) -> set[int]:
    """The store opens cleanly and holds every label the screen showed as recorded: each is
    effective, or was retracted on purpose (undo, or a note's correction)."""
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    reasons = dict(db.execute("SELECT trial, reason FROM retractions"))
    rows = {r[0] for r in db.execute("SELECT id FROM trials")}
    db.close()
    with TrialStore.open(path) as store:
        effective = {t.trial_id for t in store.effective_trials()}
    assert shown <= rows, ("shown as recorded but not in the store", shown - rows)
    for tid in shown - effective:
        assert reasons.get(tid) in ("undo", "note changed"), (tid, reasons.get(tid))
    return effective


@pytest.fixture()
def term(tmp_path):
    """A :class:`Terminal` (tmux server under ``tmp_path``), closed after the test."""
    t = Terminal(tmp_path)
    try:
        yield t
    finally:
        t.close()
