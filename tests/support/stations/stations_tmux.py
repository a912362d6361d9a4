"""The judged sweep's stations as real TUIs (``graspaff tui --store URL --station S``), one
tmux window each on a private tmux server, driven by keys and read from the screen
(``stations_sweep.judged_sweep(..., tmux=True)``; ``bench_station_faults.py --judged --tmux``).

A driver thread per station looks at its pane every ``look`` seconds (``capture-pane``):

* ``TRIAL item P/N`` on screen and no dialog: it logs ``try P``, presses a label key (1-3)
  and waits for the status line to change to ``recorded #ID`` (logged ``ackid ID P``) or
  ``journaled jN`` (the uid read from the station's journal file at once: ``ackj N UID P``);
* ``DATABASE UNREACHABLE`` then gone: a reconnect — it logs how long until the pane's
  ``plan D/N`` equals SQL's count of done items (``sync ok S D`` or ``sync FAIL …``, limit
  5 s), pressing nothing meanwhile. The other stations go on labelling (~4 items a second)
  and a TUI re-reads the done items at its heartbeat (every ``ttl/5`` = 3 s, its screen
  ticks every second), so "equal" is: D equals SQL's count as sampled (every 0.1 s) at some
  moment of the last :data:`FRESH` seconds — the pane shows the database's progress, at
  most one heartbeat old, not a count of its own that SQL never had;
* ``Waiting for the database`` is logged ``waiting``; ``The plan is complete`` with the
  database reachable and nothing journaled ends the TUI (``q``) and the driver (``done``).

Every screen that differs from the previous one is appended to ``S.pane`` (the password grep
reads it). A SIGKILL kills the TUI's Python process (the pane's shell's child) and starts the
TUI again in the same pane (``respawn-pane -k``).
"""

from __future__ import annotations

import os
import random
import re
import shlex
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

FRESH = 4.0   # seconds: one TUI heartbeat (3 s) and one screen tick (1 s)
_ITEM = re.compile(r"TRIAL item (\d+)/(\d+)")
_PLAN = re.compile(r"plan (\d+)/(\d+)")
_ACK = re.compile(r"recorded #(\d+)|journaled j(\d+)")


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_bytes().rsplit(b")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


class TuiFleet:
    """The stations' TUIs in one tmux server (socket ``tmp/tmux.sock``), window ``S`` each."""

    def __init__(self, tmp: Path, url_of, names, done_items, *, look: float = 0.25,
                 pause: float = 0.3, width: int = 100, height: int = 30):
        self.tmp, self.url_of, self.names = tmp, url_of, list(names)
        self.done_items = done_items        # () -> SQL's done items of the plan (a count)
        self.look, self.pause = look, pause
        self.sock = str(tmp / "tmux.sock")
        self.logs = {n: tmp / f"{n}.log" for n in names}
        self.stop = threading.Event()
        self.finished: set[str] = set()
        self.respawned: set[str] = set()    # killed and started again: not a reconnect
        self.kills = 0
        self._lock = threading.Lock()
        self._tmux("new-session", "-d", "-s", "sweep", "-n", "idle", "-x", str(width),
                   "-y", str(height), "sleep 100000")
        self._tmux("set-option", "-g", "remain-on-exit", "on")
        for n in names:
            self._tmux("new-window", "-d", "-t", "sweep", "-n", n, self._cmd(n))
        self.threads = {n: threading.Thread(target=self._drive, args=(n,), daemon=True)
                        for n in names}
        for t in self.threads.values():
            t.start()

    def _tmux(self, *args, check=True) -> str:
        r = subprocess.run(["tmux", "-S", self.sock, *args], capture_output=True, text=True,
                           timeout=30)
        if check and r.returncode != 0:
            raise RuntimeError(f"tmux {args[0]}: {r.stderr.strip()}")
        return r.stdout

    def _cmd(self, n: str) -> str:
        argv = [sys.executable, "-m", "graspaff", "tui", "--store", self.url_of(n), "--station", n,
                "--journal", str(self.tmp / f"journal-{n}.sqlite"), "--operator", n,
                "--debounce", "0", "--repeat", "0"]
        status = self.tmp / f"{n}.exit"
        return (f"cd {shlex.quote(str(self.tmp))} && env -u COLUMNS -u LINES {shlex.join(argv)}; "
                f"echo $? >> {shlex.quote(str(status))}")

    def screen(self, n: str) -> str:
        return self._tmux("capture-pane", "-p", "-t", f"sweep:{n}", check=False)

    def _pane_pid(self, n: str) -> int | None:
        out = self._tmux("display-message", "-p", "-t", f"sweep:{n}", "#{pane_pid}", check=False)
        return int(out) if out.strip().isdigit() else None

    def tui_pid(self, n: str) -> int | None:
        pid = self._pane_pid(n)
        kids = _children(pid) if pid else []
        return kids[0] if kids else None

    def live(self, n: str) -> bool:
        return n not in self.finished

    def kill(self, n: str) -> bool:
        """SIGKILL station ``n``'s TUI and start it again in its pane; False if none ran."""
        with self._lock:
            pid = self.tui_pid(n)
            if pid is None:
                return False
            os.kill(pid, signal.SIGKILL)
            time.sleep(0.05)
            self._tmux("respawn-pane", "-k", "-t", f"sweep:{n}", self._cmd(n))
            self.respawned.add(n)
            self.kills += 1
            return True

    def close(self) -> None:
        self.stop.set()
        for t in self.threads.values():
            t.join(timeout=10)
        self._tmux("kill-server", check=False)

    # --- one station's driver -----------------------------------------------------------------
    def _drive(self, n: str) -> None:
        rng = random.Random(f"tmux-{n}")
        log = open(self.logs[n], "a")
        pane = open(self.tmp / f"{n}.pane", "a")
        last_screen, last_ack, offline = "", None, False

        def say(line):
            log.write(line + "\n")
            log.flush()

        def look():
            nonlocal last_screen
            s = self.screen(n)
            if s != last_screen:
                pane.write(f"--- {time.time():.3f}\n{s}")
                pane.flush()
                last_screen = s
            return s

        say("start tmux")
        while not self.stop.is_set():
            with self._lock:
                s = look()
            down = "DATABASE UNREACHABLE" in s
            if n in self.respawned:   # a new TUI: it reads the store at its start
                self.respawned.discard(n)
                offline = down = False
            if offline and not down:   # reconnected: the pane's progress against SQL
                self._synced(n, look, say)
            offline = down
            ack = _ACK.search(s)
            ack = ack.group(0) if ack else None
            if "The plan is complete" in s and not down:
                self._tmux("send-keys", "-t", f"sweep:{n}", "q", check=False)
                time.sleep(1.0)
                if "The plan is complete" in look() or not self.tui_pid(n):
                    self.finished.add(n)
                    say("done")
                    break
                continue
            if "Waiting for the database" in s:
                say("waiting")
            item = _ITEM.search(s)
            if item is None or "Waiting" in s:
                self.stop.wait(self.look)
                continue
            pos = int(item.group(1))
            say(f"try {pos}")
            self._tmux("send-keys", "-t", f"sweep:{n}", str(rng.randrange(1, 4)), check=False)
            t0 = time.monotonic()
            while not self.stop.is_set() and time.monotonic() - t0 < 20:
                s = look()
                m = _ACK.search(s)
                if m and m.group(0) != ack and m.group(0) != last_ack:
                    last_ack = m.group(0)
                    if m.group(1):
                        say(f"ackid {m.group(1)} {pos}")
                    else:
                        say(f"ackj {m.group(2)} {self._journal_uid(n, int(m.group(2)))} {pos}")
                    break
                if self.tui_pid(n) is None:   # killed meanwhile
                    break
                time.sleep(0.05)
            self.stop.wait(self.pause)
        log.close()
        pane.close()

    def _journal_uid(self, n: str, seq: int) -> str:
        try:
            with sqlite3.connect(f"file:{self.tmp / f'journal-{n}.sqlite'}?mode=ro", uri=True,
                                 timeout=5) as c:
                row = c.execute("SELECT uid FROM pending WHERE seq = ?", (seq,)).fetchone()
            return row[0] if row else "?"
        except sqlite3.Error:
            return "?"

    def _synced(self, n, look, say, limit: float = 5.0) -> None:
        """After a reconnect: how long until the pane's plan progress equals SQL's."""
        since = time.monotonic()
        samples: list[tuple[float, int]] = []
        m = sql = None
        while time.monotonic() - since <= limit:
            m = _PLAN.search(look())
            try:
                sql = self.done_items()
                samples.append((time.monotonic(), sql))
            except Exception:  # noqa: BLE001 — the database away again: look again
                sql = None
            fresh = {v for t, v in samples if t >= time.monotonic() - FRESH}
            if m and int(m.group(1)) in fresh:
                say(f"sync ok {time.monotonic() - since:.3f} {m.group(1)}")
                return
            time.sleep(0.1)
        say(f"sync FAIL {time.monotonic() - since:.3f} pane {m.group(1) if m else '?'} sql {sql}")


def read_tui_logs(logs, store, plan):
    """The TUI drivers' logs as the process stations' are read: ``acked[n][uid] = item``
    (a ``recorded #ID`` is the uid of trial ID — ``None`` if the store lacks it, counted in
    ``lost``; a ``journaled jN`` the uid read from the journal), ``tried[n]`` = acked plus
    the labels the store holds linked under station n (one committed before a SIGKILL took
    its acknowledgement off the screen); and the counts of journaled, syncs, waits."""
    by_pos = {it.position + 1: it.id for it in plan.items}
    uid_of = dict(store.connection.execute("SELECT id, uid FROM trials WHERE uid IS NOT NULL"))
    acked = {n: {} for n in logs}
    out = {"journaled": 0, "syncs": [], "sync_fail": 0, "waits": 0, "lost": 0}
    for n, path in logs.items():
        for line in Path(path).read_text().splitlines():
            p = line.split(" ")
            if p[0] == "ackid":
                uid = uid_of.get(int(p[1]))
                if uid is None:
                    out["lost"] += 1
                else:
                    acked[n][uid] = by_pos.get(int(p[2]))
            elif p[0] == "ackj":
                out["journaled"] += 1
                acked[n][p[2]] = by_pos.get(int(p[3]))
            elif p[0] == "sync":
                if p[1] == "ok":
                    out["syncs"].append(float(p[2]))
                else:
                    out["sync_fail"] += 1
            elif p[0] == "waiting":
                out["waits"] += 1
    tried = {n: dict(a) for n, a in acked.items()}
    for uid, station, item in store.connection.execute(
            "SELECT uid, station, plan_item FROM trials WHERE uid IS NOT NULL AND plan_item IS NOT NULL"):
        if station in tried:
            tried[station].setdefault(uid, item)
    return acked, tried, out
