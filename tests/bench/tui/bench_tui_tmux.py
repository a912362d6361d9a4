"""key → "recorded #id" through tmux: the real ``graspaff tui`` in an 80×24 tmux pane.

Run through ``bench_tui_label.py --tmux`` (its options): for each store size a store is
filled once with that many random trials and copied for each run; each run starts a tmux
server with ``--busy`` busy-looping processes beside it, attaches one control-mode client
(:mod:`tmux_control`) and measures, in the same terminal:

* **the floor**: a word sent with ``send-keys`` to ``cat`` (terminal echo off, so the word
  comes back only once ``cat`` has read it and written it) until it is in the pane's output;
* **key→recorded**: the real program with the key guard on (defaults: window 0.4 s,
  auto-repeat 0.7 s); keys ``1``/``2``/``3`` in turn, 0.8 s apart (so each trial has been on
  screen for the window and no key is a repeat); from just before ``send-keys`` is written
  to the control client until the pane's output holds ``recorded #<new id>``. A key the
  guard refused (``NOT recorded``) is counted apart, never as a latency.

``--trace`` runs the program under ``tui_trace.py`` and splits each label into phases by its
stamps (same clock, CLOCK_MONOTONIC, in both processes): tmux and the input thread, the
event queue, the label action (the store's transaction, the redraw it asks for), waiting
for the frame, rendering it, the output thread, and tmux back to the client.
"""

from __future__ import annotations

import itertools
import os
import shlex
import shutil
import sqlite3
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tmux_control import Control  # noqa: E402

HERE = Path(__file__).resolve().parent
_runs = itertools.count()


def q(xs, p):
    """The ``p`` quantile (nearest rank) of ``xs``."""
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p * (len(xs) - 1))))]


def _tmux(sock: str, *args: str) -> str:
    return subprocess.run(["tmux", "-S", sock, *args], check=True, capture_output=True,
                          text=True, timeout=30).stdout


def _until(sock: str, pattern: str, timeout: float = 300.0) -> float:
    """Poll the pane until ``pattern`` shows; the time it did (perf_counter)."""
    import re
    end = time.perf_counter() + timeout
    while True:
        screen = _tmux(sock, "capture-pane", "-p", "-t", "b")
        if re.search(pattern, screen):
            return time.perf_counter()
        if time.perf_counter() > end:
            raise SystemExit(f"{pattern!r} not on screen after {timeout:g} s:\n{screen}")
        time.sleep(0.05)


def floor_loop(ctl: Control, presses: int) -> list[float]:
    """Seconds from ``send-keys`` to the word echoed by ``cat`` (terminal echo off)."""
    at = ctl.offset
    ctl.command("respawn-pane -k -t b 'stty -echo; echo READY; exec cat'")
    _, at, _ = ctl.wait((b"READY",), at)
    time.sleep(0.2)
    lat = []
    for k in range(presses):
        word = f"w{k}x"
        t = ctl.send(f"send-keys -t b {word} Enter")
        seen, at, _ = ctl.wait((word.encode(),), at)
        lat.append(seen - t)
        time.sleep(0.05)
    return lat


def tmux_side(size: int, presses: int, busy: int, tmp: Path, filled: Path,
              pythonpath: Path | None = None, tag: str = "new", trace: bool = False) -> dict:
    """One run: the floor, then key→recorded at ``size`` stored trials (a copy of ``filled``),
    ``busy`` busy processes beside; ``pythonpath``: run another version of graspaff."""
    run = next(_runs)
    store = tmp / f"tmux-{tag}-{size}-{run}.sqlite"
    shutil.copyfile(filled, store)
    # A socket per run: a server that is still exiting after kill-server is never reused.
    sock = str(tmp / f"tmux-{run}.sock")
    trace_file = tmp / f"trace-{run}.txt"
    load = os.getloadavg()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    ctl = None
    refused = 0
    try:
        _tmux(sock, "new-session", "-d", "-s", "b", "-x", "80", "-y", "24", "sleep 100000")
        ctl = Control(sock)
        floor = floor_loop(ctl, presses)
        head = [sys.executable] + ([str(HERE / "tui_trace.py"), str(trace_file)] if trace
                                   else ["-m", "graspaff"])
        argv = head + ["tui", "--store", str(store), "--operator", "bench",
                       "--table", str(tmp / "none.msgpack")]
        env = f"PYTHONPATH={shlex.quote(str(pythonpath))} " if pythonpath is not None else ""
        cmd = f"env -u COLUMNS -u LINES {env}{shlex.join(argv)}"
        ctl.command(f"respawn-pane -k -t b {shlex.quote(cmd)}")
        t = time.perf_counter()
        _until(sock, r"plan \d+/\d+")
        start_s = time.perf_counter() - t
        lat, sends = [], []
        db = sqlite3.connect(store)
        for k in range(presses):
            time.sleep(0.8)  # the trial has been on screen for the window; no key repeats
            before = db.execute("SELECT MAX(id) FROM trials").fetchone()[0] or 0
            at = ctl.offset
            t = ctl.send(f"send-keys -t b {'123'[k % 3]}")
            seen, at, hit = ctl.wait((f"recorded #{before + 1}".encode(), b"NOT recorded"), at)
            if hit == b"NOT recorded":
                refused += 1
                continue
            lat.append(seen - t)
            sends.append((t, seen))
        stored = db.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        db.close()
        if stored != size + len(lat):
            raise SystemExit(f"{stored - size} labels stored, {len(lat)} shown as recorded")
    finally:
        if ctl is not None:
            ctl.close()
        subprocess.run(["tmux", "-S", sock, "kill-server"], capture_output=True)
        for h in hogs:
            h.kill()
            h.wait()
        store.unlink(missing_ok=True)
    if not lat:
        raise SystemExit(f"every key was refused ({refused})")
    out = {"size": size, "busy": busy, "tag": tag, "load": load,
           "median_ms": 1000 * statistics.median(lat), "p95_ms": 1000 * q(lat, 0.95),
           "max_ms": 1000 * max(lat), "min_ms": 1000 * min(lat),
           "floor_median_ms": 1000 * statistics.median(floor),
           "floor_p95_ms": 1000 * q(floor, 0.95), "floor_max_ms": 1000 * max(floor),
           "start_s": start_s, "refused": refused, "n": len(lat)}
    if trace:
        out["phases"] = phases(trace_file, sends)
    return out


PHASES = (("tmux→key", "send", "key"), ("queue", "key", "keyq"), ("→action", "keyq", "act0"),
          ("guard", "act0", "tx0"), ("store tx", "tx0", "tx1"), ("redraw req", "tx1", "act1"),
          ("→frame", "act1", "disp0"), ("render", "disp0", "disp1"), ("output", "disp1", "out"),
          ("tmux→client", "out", "seen"))


def phases(trace_file: Path, sends: list[tuple[float, float]]) -> dict[str, list[float]]:
    """Per label, the seconds spent in each of :data:`PHASES` (from the trace's stamps)."""
    stamps = []
    for line in trace_file.read_text().splitlines():
        name, t, *detail = line.split(" ", 2)
        stamps.append((float(t), name, detail[0].strip() if detail else ""))
    stamps.sort()
    out: dict[str, list[float]] = {name: [] for name, _, _ in PHASES}
    out["key→next trial drawn"] = []
    for send, seen in sends:
        got = {"send": send, "seen": seen}
        order = [("key", ""), ("keyq", ""), ("act0", ""), ("tx0", ""), ("tx1", ""),
                 ("act1", ""), ("disp1", "R"), ("out", "")]
        t0 = send
        for name, mark in order:
            hit = next((t for t, n, d in stamps if t >= t0 - (0.001 if name == "key" else 0)
                        and n == name and (not mark or d == mark)), None)
            if hit is None:
                break
            got[name] = t0 = hit
        if "disp1" in got:  # the frame's own start: the last disp0 before its end
            got["disp0"] = max(t for t, n, _ in stamps if n == "disp0" and t <= got["disp1"])
        for name, a, b in PHASES:
            if a in got and b in got:
                out[name].append(got[b] - got[a])
        if "act1" in got:  # the frame with the next trial (the guard's window opens there)
            drawn = next((t for t, n, _ in stamps if t >= got["act1"] and n == "painted"), None)
            if drawn is not None:
                out["key→next trial drawn"].append(drawn - send)
    return out


def main_tmux(args, fill) -> None:
    """``bench_tui_label.py --tmux``: sizes × busy levels × rounds, then a summary."""
    import tempfile
    if shutil.which("tmux") is None:
        raise SystemExit("--tmux needs tmux")
    sizes = [int(s) for s in args.sizes.split(",")]
    levels = [int(b) for b in str(args.busy).split(",")]
    print(f"key → 'recorded #id' in a tmux pane (80×24), {args.presses} labels per run, "
          f"busy processes {levels}, {args.rounds} round(s); floor: the same loop echoing a "
          f"word through cat in the same run; target: median < 60 ms; load: 1-min load "
          f"average before the run (before its busy processes)\n")
    print(f"{'trials':>8} {'busy':>4} {'code':>5}  {'median':>7} {'p95':>5} {'max':>5}   "
          f"{'floor':>5} {'p95':>4} {'max':>4}  {'×floor':>6}  {'load':>5}  start  refused")
    results: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="bench-tui-tmux-") as d:
        tmp = Path(d)
        peer = None
        if not args.no_old:
            from bench_tui_label import _old_tree
            peer = _old_tree(args.peer, tmp)
        for n in sizes:
            filled = tmp / f"filled-{n}.sqlite"
            fill(filled, n)
            for _ in range(args.rounds):
                for busy in levels:
                    sides = [(None, "new")] + ([(peer, "peer")] if peer else [])
                    for pythonpath, tag in sides:
                        r = tmux_side(n, args.presses, busy, tmp, filled, pythonpath, tag,
                                      trace=args.trace)
                        results.append(r)
                        report(r)
            filled.unlink()
    summary(results)


def report(r: dict) -> None:
    print(f"{r['size']:>8} {r['busy']:>4} {r['tag']:>5}  {r['median_ms']:>4.0f} ms "
          f"{r['p95_ms']:>5.0f} {r['max_ms']:>5.0f}   {r['floor_median_ms']:>5.1f} "
          f"{r['floor_p95_ms']:>4.0f} {r['floor_max_ms']:>4.0f}  "
          f"{r['median_ms'] / max(r['floor_median_ms'], 0.1):>5.0f}×  {r['load'][0]:>5.2f}  "
          f"{r['start_s']:>4.1f}s  {r['refused']}", flush=True)
    for name, xs in r.get("phases", {}).items():
        if xs:
            print(f"{'':>14}  {name:<20} median {1000 * statistics.median(xs):6.1f} ms  "
                  f"p95 {1000 * q(xs, 0.95):6.1f}  max {1000 * max(xs):6.1f}")


def summary(results: list[dict]) -> None:
    print("\nsummary (per size and busy level, over the runs): median of the run medians "
          "[spread of run medians], worst p95, worst max; floor median [spread]")
    keys = sorted({(r["size"], r["busy"], r["tag"]) for r in results})
    for size, busy, tag in keys:
        rs = [r for r in results if (r["size"], r["busy"], r["tag"]) == (size, busy, tag)]
        med = [r["median_ms"] for r in rs]
        fl = [r["floor_median_ms"] for r in rs]
        loads = ", ".join(f"{r['load'][0]:.1f}" for r in rs)
        verdict = "" if tag != "new" else ("ok" if statistics.median(med) < 60
                                            else "ABOVE TARGET")
        print(f"{size:>8} busy {busy} {tag:>5}: {statistics.median(med):4.0f} ms "
              f"[{min(med):.0f}–{max(med):.0f}]  p95 ≤ {max(r['p95_ms'] for r in rs):.0f}  "
              f"max ≤ {max(r['max_ms'] for r in rs):.0f}   floor {statistics.median(fl):.1f} ms "
              f"[{min(fl):.1f}–{max(fl):.1f}]  loads {loads}  runs {len(rs)}  {verdict}")
    for size, busy in sorted({(r["size"], r["busy"]) for r in results}):
        med = {tag: statistics.median(r["median_ms"] for r in results
                                      if (r["size"], r["busy"], r["tag"]) == (size, busy, tag))
               for tag in ("new", "peer")
               if any((r["size"], r["busy"], r["tag"]) == (size, busy, tag) for r in results)}
        if len(med) == 2:
            print(f"{size:>8} busy {busy}  new / peer median of medians: "
                  f"{med['new'] / med['peer']:.2f}×")
