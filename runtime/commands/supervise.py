"""The follower of ``graspaff serve --follow``, supervised: noticed, reaped, restarted.

:class:`Supervisor` runs ``graspaff follow`` as a child process and a thread that blocks in
``wait()`` on it, so its exit — a crash, a SIGKILL, an OOM kill — is noticed the moment it
happens: one log line (how it ended, after how long), the child reaped (never a zombie),
and a new one started after a backoff that doubles with every exit in a row (``backoff``
seconds at first — 0.2 s — at most ``max_backoff``); a follower that ran ``healthy`` seconds starts
the count again. A follower that keeps failing (``give_up`` exits in a row, each before it
ran ``healthy`` seconds) is *reported* — an ERROR line, and ``state`` = ``"failing"`` in
INFO — and tried again only every ``max_backoff`` seconds, never in a tight loop.

A restart costs a process start plus the imports of numpy, scipy and the learners
(seconds on a loaded controller PC), so the supervisor keeps a **standby**: a second
follower started with ``--standby``, loaded and waiting on its stdin. When the follower
exits the standby is told to go at once (one line on its stdin) after the backoff, and a
new standby is started behind it; the new follower's first table then takes one parameter
update (it refits the structures its predecessor saved). A standby that died is replaced.

Meanwhile the server keeps answering from the last table it loaded. With ``listener``
(the server's TCP listening socket, by fd) every follower inherits that socket
(:data:`LISTEN_ENV`): one whose server died answers on it until a successor takes over
(cmd_follow), so a server's crash does not stop the answers. :meth:`status` is what
INFO and the logs say about staleness: the supervision (state, restarts, last exit) and the
follower's status file (:data:`STATUS_SUFFIX`, written by :mod:`graspaff.compiler.follow`:
the store's newest label as the follower last saw it, whether the store was reachable).

Standard library only (the runtime's rule): the child is the one that needs numpy.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

__all__ = ["LISTEN_ENV", "STATUS_SUFFIX", "Supervisor", "exit_text", "read_status", "staleness"]

STATUS_SUFFIX = ".follow.json"   # the same name as graspaff.compiler.follow.STATUS_SUFFIX
LISTEN_ENV = "GRASPAFF_FOLLOW_LISTEN"   # the inherited listening socket's fd (cmd_follow)


def exit_text(code: int | None) -> str:
    """``exit 1`` or ``killed by SIGKILL`` for a child's return code."""
    if code is None:
        return "running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit {code}"


def read_status(table: str | os.PathLike) -> dict | None:
    """The follower's status file next to ``table``, or ``None`` (none, or unreadable)."""
    try:
        d = json.loads(Path(str(table) + STATUS_SUFFIX).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


class Supervisor:
    """One supervised follower process (see the module). ``cmd`` is its command line,
    ``shown`` the same as it may be logged (the store's password masked)."""

    def __init__(self, cmd: Sequence[str], table: str | os.PathLike, *, shown: str = "",
                 logger: logging.Logger | None = None, backoff: float = 0.2,
                 max_backoff: float = 30.0, healthy: float = 60.0, give_up: int = 5,
                 popen: Callable = subprocess.Popen, standby: bool = True,
                 listener: int | None = None):
        self.cmd, self.table, self.shown = list(cmd), Path(table), shown or "graspaff follow"
        self.log = logger or logging.getLogger("graspaff.serve")
        self.backoff, self.max_backoff = float(backoff), float(max_backoff)
        self.healthy, self.give_up = float(healthy), int(give_up)
        self._popen = popen
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.child: subprocess.Popen | None = None
        self.state = "starting"      # running | restarting | failing | stopped
        self.restarts = 0            # children started after the first
        self.failures = 0            # exits in a row, each before `healthy` seconds
        self.last_exit: str | None = None
        self.last_exit_at: float | None = None
        self.next_try_at: float | None = None
        self._thread: threading.Thread | None = None
        self.standby: subprocess.Popen | None = None
        self.use_standby = standby   # a warm follower ready (``cmd`` takes --standby)
        # the server's listening socket (its fd), inherited by every follower: one whose
        # server died answers on it until a successor takes over (cmd_follow)
        self.listener = listener

    # --- the child -------------------------------------------------------------------------
    def _env(self) -> dict:
        # the follower ends itself when this process dies (a SIGKILLed server leaves no
        # orphan writing the table beside the next server's follower): cmd_follow watches
        env = {**os.environ, "GRASPAFF_FOLLOW_PARENT": str(os.getpid())}
        if self.listener is not None:
            env[LISTEN_ENV] = str(self.listener)
        return env

    def _start(self, cmd, stdin):
        extra = {} if self.listener is None else {"pass_fds": (self.listener,)}
        return self._popen(cmd, stdin=stdin, env=self._env(), **extra)

    def _spawn(self) -> subprocess.Popen:
        sb, self.standby = self.standby, None
        if sb is not None and sb.poll() is None:
            try:   # the warm standby takes over: one line on its stdin
                sb.stdin.write(b"go\n")
                sb.stdin.flush()
                sb.stdin.close()
                child = sb
            except OSError:
                child = None
        else:
            child = None
        if child is None:
            child = self._start(self.cmd, subprocess.DEVNULL)
        with self._lock:
            self.child, self.state, self._started = child, "running", time.monotonic()
        self._spawn_standby()
        return child

    def _spawn_standby(self) -> None:
        """Start a standby follower (loaded, waiting on its stdin) once the running one has
        written its first table — never competing with its start for the CPU; advice only."""
        if not self.use_standby or self._stop.is_set():
            return
        child = self.child
        threading.Thread(target=self._standby_after, args=(child,), name="graspaff-standby",
                         daemon=True).start()

    def _standby_after(self, child) -> None:
        deadline = time.monotonic() + 60
        while not self._stop.is_set() and self.child is child and child.poll() is None:
            if (read_status(self.table) or {}).get("pid") == child.pid or time.monotonic() > deadline:
                break
            self._stop.wait(0.1)
        if self._stop.is_set() or self.child is not child or child.poll() is not None:
            return
        try:
            sb = self._start([*self.cmd, "--standby"], subprocess.PIPE)
            with self._lock:
                if self._stop.is_set() or self.standby is not None:
                    extra = sb
                else:
                    self.standby, extra = sb, None
            if extra is not None:   # stopped meanwhile: nothing to stand by for
                extra.stdin.close()
                extra.wait()
        except OSError as exc:
            self.log.warning("no standby follower: %s", exc)
            self.standby = None

    def start_first(self, timeout: float = 600.0, *, wait: bool = True) -> None:
        """Start the follower and (``wait``) wait for its first table (the structures are
        learned first: seconds); raises :class:`RuntimeError` naming how it ended if it
        stopped before, and :class:`TimeoutError` after ``timeout``. Then supervision
        starts. Without ``wait`` (a table is there to serve meanwhile) it starts at once."""
        before = self.table.stat().st_mtime_ns if self.table.exists() else None
        child = self._spawn()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not wait or (self.table.exists() and self.table.stat().st_mtime_ns != before):
                self._thread = threading.Thread(target=self._watch, name="graspaff-supervisor",
                                                daemon=True)
                self._thread.start()
                return
            if child.poll() is not None:
                self.state = "stopped"
                raise RuntimeError(f"the follower stopped ({exit_text(child.returncode)}) "
                                   f"before its first table")
            time.sleep(0.05)
        self.stop()
        raise TimeoutError(f"the follower wrote no table within {timeout:.0f} s")

    def _watch(self) -> None:
        """The supervision thread: wait on the child, report, reap, back off, restart."""
        while not self._stop.is_set():
            child = self.child
            code = child.wait()          # returns the moment it exits; reaps it
            if self._stop.is_set():
                return
            ran = time.monotonic() - self._started
            self.failures = 1 if ran >= self.healthy else self.failures + 1
            delay = min(self.max_backoff, self.backoff * 2 ** (self.failures - 1))
            failing = self.failures >= self.give_up
            if failing:
                delay = self.max_backoff
            with self._lock:
                self.last_exit, self.last_exit_at = exit_text(code), time.time()
                self.state = "failing" if failing else "restarting"
                self.next_try_at = time.time() + delay
            if failing:
                self.log.error("the follower keeps failing (%d exits in a row, the last %s after "
                               "%.1f s): answers stay at the last table; next try in %.0f s (%s)",
                               self.failures, self.last_exit, ran, delay, self.shown)
            else:
                self.log.warning("the follower stopped (%s after %.1f s); restart %d in %.1f s",
                                 self.last_exit, ran, self.restarts + 1, delay)
            if self._stop.wait(delay):
                return
            try:
                self._spawn()
            except OSError as exc:       # cannot even start it: counts as a failure
                self.log.error("the follower could not be started: %s", exc)
                self.child = _Exited(1)
                self._started = time.monotonic()
                continue
            if self._stop.is_set():      # stop() came while it started: end it here
                self.child.terminate()
                self.child.wait()
                return
            self.restarts += 1
            self.log.info("follower restarted (pid %d, restart %d)", self.child.pid, self.restarts)

    # --- what INFO says --------------------------------------------------------------------
    def status(self, served=None) -> dict:
        """Supervision and staleness for INFO: ``served`` is the table served now (its
        provenance names the last label it holds)."""
        with self._lock:
            out = {"follower": self.state, "restarts": self.restarts,
                   "last_exit": self.last_exit,
                   "pid": None if self.child is None or self.state != "running" else self.child.pid}
        out.update(staleness(self.table, served))
        out["current"] = out["current"] and self.state == "running"
        return out

    def stop(self, timeout: float = 10.0) -> None:
        """Stop supervising and end the child (SIGTERM, then SIGKILL), reaped; a standby
        is told there is nothing to do (end of its input) and reaped too."""
        self._stop.set()
        sb, self.standby = self.standby, None
        if sb is not None:
            try:
                sb.stdin.close()
            except (OSError, AttributeError):
                pass
            try:
                sb.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                sb.kill()
                sb.wait()
        child = self.child
        if child is not None and child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        self.state = "stopped"
        if self._thread is not None:
            self._thread.join(timeout=2)


def staleness(table, served) -> dict:
    """How stale ``served`` (the table served now: its provenance names the last label it
    holds) is against the follower's status file beside ``table`` (``None``: none): the INFO fields
    ``served_*``, ``store_*``, ``checked_s_ago`` and ``current``."""
    prov = getattr(served, "provenance", None) or {}
    update = (prov.get("params") or {}).get("update") or {}
    out = {"served_trials": prov.get("n_trials")}
    out["served_last_trial"] = update.get("last_trial")
    out["served_last_at"] = update.get("last_recorded_at")
    st = (read_status(table) if table else None) or {}
    out["store_newest_trial"] = st.get("store_newest_trial")
    out["store_newest_at"] = st.get("store_newest_at")
    out["store_reachable"] = st.get("store_reachable")
    checked = st.get("checked_at")
    out["checked_s_ago"] = None if checked is None else round(max(0.0, time.time() - checked), 3)
    newest, served_id = out["store_newest_trial"], out["served_last_trial"]
    out["current"] = newest is not None and served_id is not None and served_id >= newest
    return out


class _Exited:
    """A child that could not be started: exits at once with ``code``."""

    def __init__(self, code: int):
        self.returncode, self.pid = code, -1

    def wait(self, timeout=None):
        return self.returncode

    def poll(self):
        return self.returncode

    def terminate(self):
        pass

    kill = terminate
