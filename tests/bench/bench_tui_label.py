"""Benchmark: key press → "recorded #id" in the labelling TUI, by store size.

Run: .venv/bin/python tests/bench/bench_tui_label.py [--sizes 0,10000,300000] [--presses 30]
     [--old-commit 377cbc7 | --no-old]
     .venv/bin/python tests/bench/bench_tui_label.py --tmux [--sizes 300000] [--busy 2]

``--tmux`` (issue 22): the real program in a tmux terminal (80×24) on a store of that many
trials, with ``--busy`` busy-looping processes beside it, the key guard on (defaults: the
window 0.4 s, auto-repeat 0.7 s): keys ``1``/``2``/``3`` in turn, 0.8 s apart (each trial
seen for the window), each a ``send-keys`` through one tmux control-mode client, which also
reads the pane's output as it is written: the time until the output holds
``recorded #<new id>`` is key→recorded. Median, p95 and max; beside it, in the same run and
terminal, the floor of that loop: a word echoed by ``cat``.

For each store size a fresh SQLite store is filled with that many random trials of the
grasp schema, a one-object plan is made, and the real app is driven by Textual's pilot at
80×24: the time from pressing ``1`` until the status line says ``recorded #<new id>`` is
measured per label (debounce off: the keys come back to back on purpose). The target is a
median under 50 ms at 10 000 and at 300 000 trials.

Beside it, in the same run, the same measurement on the code before issue 13 (git commit
``--old-commit``, checked out in a temporary worktree and imported from there in a
subprocess), which re-read and decoded the whole store after every label. Each side runs in
its own process, so neither warms the other's caches.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def fill(path: Path, n: int, seed: int = 0) -> None:
    """``n`` random trials of catalog objects (any graspaff version's store API)."""
    from graspaff.schema import default_schema
    from graspaff.store import TrialStore
    from graspaff.trials import Trial
    schema = default_schema()
    rng = random.Random(seed)
    cat = list(schema.catalog)
    rows = []
    for _ in range(n):
        obj = rng.choice(cat)
        codes = [0] * schema.n
        for i, f in zip(schema.object_vars, obj.features):
            codes[i] = f
        for i in schema.action_vars:
            codes[i] = rng.randrange(schema.variables[i].card)
        codes[schema.goal_index] = rng.randrange(schema.variables[schema.goal_index].card)
        rows.append(Trial(codes=tuple(codes), object=obj.name, operator="bench"))
    with TrialStore(path, schema) as store:
        store.add_trials(rows)


async def _drive(store_path: Path, presses: int) -> dict:
    from textual import events

    from graspaff.store import TrialStore
    from graspaff.tui.app import GraspaffApp
    from graspaff.tui.plan import Plan, PlanSettings
    from graspaff.tui.session import Session
    store = TrialStore(store_path)
    # The default plan: the whole catalog, 3-10 repetitions (1 124 items for the grasp schema).
    plan = Plan.create(store, PlanSettings(tuple(o.name for o in store.schema.catalog)))
    kw = {}
    import inspect
    if "guard" in inspect.signature(Session).parameters:  # the new code: no debounce
        from graspaff.tui.guard import KeyGuard
        off = {"repeat": 0.0} if "repeat" in inspect.signature(KeyGuard).parameters else {}
        kw["guard"] = KeyGuard(debounce=0.0, **off)  # keys back to back: both rules off
    t0 = time.perf_counter()
    session = Session(store, plan, operator="bench", **kw)
    start = time.perf_counter() - t0
    app = GraspaffApp(session)
    shown: list[tuple[float, str]] = []  # when a frame went to the terminal, with the status
    real_display = app._display
    status = None

    def display(screen, renderable):
        if status is not None:
            shown.append((time.perf_counter(), str(getattr(status.content, "plain",
                                                             status.content))))
        real_display(screen, renderable)
    app._display = display
    lat, via_pilot = [], []
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        status = app.label_screen.query_one("#status")
        shown.clear()

        def text() -> str:
            return str(getattr(status.content, "plain", status.content))
        for k in range(2 * presses):
            before = store.connection.execute("SELECT MAX(id) FROM trials").fetchone()[0] or 0
            want = f"recorded #{before + 1}"
            if k % 2:  # through the pilot (which sleeps in steps of 20 ms until idle)
                t0 = time.perf_counter()
                await pilot.press("1")
                via_pilot.append(time.perf_counter() - t0)
                assert text().startswith(want)
                continue
            # The key as the terminal driver delivers it; done when a frame with it is drawn.
            key = events.Key("1", "1")
            key.set_sender(app)
            t0 = time.perf_counter()
            app._driver.send_message(key)
            # Done at the first frame drawn with the new status line.
            while not any(t >= t0 and line.startswith(want) for t, line in shown[-8:]):
                await asyncio.sleep(0.0005)
            lat.append(next(t for t, line in shown if t >= t0 and line.startswith(want)) - t0)
            await pilot.pause()
    store.close()
    return {"median_ms": 1000 * statistics.median(lat), "max_ms": 1000 * max(lat),
            "pilot_ms": 1000 * statistics.median(via_pilot),
            "presses": presses, "start_s": start,
            "module": os.path.realpath(sys.modules["graspaff.tui.session"].__file__)}


def worker(args) -> None:
    path = Path(args.store)
    t0 = time.perf_counter()
    fill(path, args.size)
    out = asyncio.run(_drive(path, args.presses))
    out["fill_s"] = time.perf_counter() - t0 - 0
    print(json.dumps(out))


def _old_tree(commit: str, tmp: Path) -> Path | None:
    """A worktree of ``commit`` and a folder that imports it as ``graspaff``."""
    tree = tmp / "old"
    done = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree),
                           commit], capture_output=True, text=True)
    if done.returncode != 0:
        print(f"(old code not measured: git worktree failed: {done.stderr.strip()})")
        return None
    shim = tmp / "shim" / "graspaff"
    shim.mkdir(parents=True)
    for p in (tree / "graspaff").iterdir():
        (shim / p.name).symlink_to(p)
    for sub, folder in (("compiler", "compiler"), ("runtime", "runtime"), ("tui", "tui"),
                        ("tables", "tables")):
        if (tree / folder).exists():
            (shim / sub).symlink_to(tree / folder)
    return shim.parent


def run_side(size: int, presses: int, tmp: Path, pythonpath: Path | None, tag: str) -> dict:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    store = tmp / f"{tag}-{size}.sqlite"
    done = subprocess.run([sys.executable, __file__, "--worker", "--size", str(size),
                           "--presses", str(presses), "--store", str(store)],
                          capture_output=True, text=True, env=env, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"{tag} at {size}: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _tmux(sock: str, *args: str) -> str:
    return subprocess.run(["tmux", "-S", sock, *args], check=True, capture_output=True,
                          text=True, timeout=30).stdout


def _until(sock: str, pattern: str, timeout: float = 120.0) -> float:
    """Poll the pane until ``pattern`` shows; the time it did (perf_counter)."""
    import re
    end = time.perf_counter() + timeout
    while True:
        if re.search(pattern, _tmux(sock, "capture-pane", "-p", "-t", "b")):
            return time.perf_counter()
        if time.perf_counter() > end:
            raise SystemExit(f"{pattern!r} not on screen:\n" + _tmux(sock, "capture-pane", "-p",
                                                                     "-t", "b"))


class Control:
    """A tmux control-mode client: keys go in on its stdin, the pane's output comes back as
    ``%output`` lines, each stamped when it was read — no process per poll."""

    def __init__(self, sock: str):
        import threading
        self.proc = subprocess.Popen(["tmux", "-S", sock, "-C", "attach", "-t", "b"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        self.stream = bytearray()
        self.lines: list[tuple[float, int]] = []  # (when read, stream length after it)
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        self.send("refresh-client -C 80x24")

    def _read(self) -> None:
        # The pane's output, concatenated: under load a word may come back in pieces.
        for line in self.proc.stdout:
            if not line.startswith(b"%output "):
                continue
            payload = line.rstrip(b"\n").split(b" ", 2)[2] if line.count(b" ") >= 2 else b""
            with self.cond:
                self.stream += payload
                self.lines.append((time.perf_counter(), len(self.stream)))
                self.cond.notify_all()

    def send(self, command: str) -> float:
        t = time.perf_counter()
        self.proc.stdin.write(command.encode() + b"\n")
        return t

    @property
    def offset(self) -> int:
        with self.cond:
            return len(self.stream)

    def wait(self, needle: bytes, since: int, timeout: float = 60.0) -> tuple[float, int]:
        """When ``needle`` had fully appeared in the output after offset ``since``."""
        end = time.perf_counter() + timeout
        with self.cond:
            while True:
                p = self.stream.find(needle, since)
                if p >= 0:
                    stop = p + len(needle)
                    t = next(t for t, upto in self.lines if upto >= stop)
                    return t, stop
                if not self.cond.wait(max(0.0, end - time.perf_counter())):
                    raise SystemExit(f"{needle!r} not in the output")

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=10)


def tmux_side(size: int, presses: int, busy: int, tmp: Path, filled: Path,
              pythonpath: Path | None = None, tag: str = "new") -> dict:
    """key→recorded through tmux at ``size`` stored trials (a copy of ``filled``), ``busy``
    busy processes beside; ``pythonpath``: run another version of graspaff (the peer)."""
    import shutil
    store = tmp / f"tmux-{tag}-{size}.sqlite"
    shutil.copyfile(filled, store)
    fill_s = 0.0
    sock = str(tmp / f"tmux-{tag}.sock")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    ctl = None
    try:
        _tmux(sock, "new-session", "-d", "-s", "b", "-x", "80", "-y", "24")
        # The floor: tmux and the control client around a program that only echoes (cat).
        _tmux(sock, "respawn-pane", "-k", "-t", "b", "env -u COLUMNS -u LINES cat")
        time.sleep(0.5)
        ctl = Control(sock)
        floor, at = [], ctl.offset
        for k in range(presses):
            word = f"w{k}x"
            t = ctl.send(f"send-keys -t b {word} Enter")
            seen, at = ctl.wait(word.encode(), at)
            floor.append(seen - t)
            time.sleep(0.05)
        argv = [sys.executable, "-m", "graspaff", "tui", "--store", str(store), "--operator",
                "bench", "--table", str(tmp / "none.msgpack")]
        env = f"PYTHONPATH={pythonpath} " if pythonpath is not None else ""
        _tmux(sock, "respawn-pane", "-k", "-t", "b", f"env -u COLUMNS -u LINES {env}" +
              " ".join(argv))
        t = time.perf_counter()
        _until(sock, r"plan \d+/\d+")
        start_s = time.perf_counter() - t
        lat = []
        import sqlite3
        db = sqlite3.connect(store)
        for k in range(presses):
            time.sleep(0.8)  # the trial has been on screen for the window; no key repeats
            before = db.execute("SELECT MAX(id) FROM trials").fetchone()[0] or 0
            at = ctl.offset
            t = ctl.send(f"send-keys -t b {'123'[k % 3]}")
            seen, at = ctl.wait(f"recorded #{before + 1}".encode(), at)
            lat.append(seen - t)
        db.close()
    finally:
        if ctl is not None:
            ctl.proc.kill()
        subprocess.run(["tmux", "-S", sock, "kill-server"], capture_output=True)
        for h in hogs:
            h.kill()
            h.wait()

    def q(xs, p):
        xs = sorted(xs)
        return xs[min(len(xs) - 1, int(round(p * (len(xs) - 1))))]
    return {"median_ms": 1000 * statistics.median(lat), "p95_ms": 1000 * q(lat, 0.95),
            "max_ms": 1000 * max(lat), "min_ms": 1000 * min(lat),
            "floor_median_ms": 1000 * statistics.median(floor),
            "floor_p95_ms": 1000 * q(floor, 0.95), "start_s": start_s, "fill_s": fill_s}


def main_tmux(args) -> None:
    import shutil
    if shutil.which("tmux") is None:
        raise SystemExit("--tmux needs tmux")
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"key → 'recorded #id' in a tmux pane (80×24), {args.busy} busy processes, "
          f"{args.presses} labels per run; the guard's code against the code before it "
          f"(--peer {args.peer}), alternated {args.rounds}× on copies of one store; floor: the "
          f"same loop echoing a word through cat; target: median < 60 ms\n")
    print(f"{'trials':>8} {'code':>5}  {'median':>7} {'p95':>6} {'min':>6} {'max':>6}   "
          f"{'floor':>6} {'p95':>6}   {'start':>6}")
    with tempfile.TemporaryDirectory(prefix="bench-tui-tmux-") as d:
        tmp = Path(d)
        peer = None if args.no_old else _old_tree(args.peer, tmp)
        try:
            for n in sizes:
                filled = tmp / f"filled-{n}.sqlite"
                fill(filled, n)
                runs: dict[str, list[dict]] = {"guard": [], "peer": []}
                for _ in range(args.rounds):
                    runs["guard"].append(tmux_side(n, args.presses, args.busy, tmp, filled))
                    if peer is not None:
                        runs["peer"].append(tmux_side(n, args.presses, args.busy, tmp, filled,
                                                      peer, "peer"))
                for tag, rs in runs.items():
                    for r in rs:
                        verdict = "" if tag == "peer" else (
                            "ok" if r["median_ms"] < 60 else "ABOVE TARGET")
                        print(f"{n:>8} {tag:>5}  {r['median_ms']:>4.0f} ms {r['p95_ms']:>6.0f} "
                              f"{r['min_ms']:>6.0f} {r['max_ms']:>6.0f}   "
                              f"{r['floor_median_ms']:>6.0f} {r['floor_p95_ms']:>6.0f}   "
                              f"{r['start_s']:>5.1f}s   {verdict}", flush=True)
                if runs["peer"]:
                    g = statistics.median(r["median_ms"] for r in runs["guard"])
                    p = statistics.median(r["median_ms"] for r in runs["peer"])
                    print(f"{n:>8} ratio  guard / peer median of medians: {g / p:.2f}×")
        finally:
            if peer is not None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(tmp / "old")], capture_output=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="0,10000,300000")
    p.add_argument("--presses", type=int, default=30)
    p.add_argument("--old-presses", type=int, default=8,
                   help="labels measured on the old code (seconds each at 300 000)")
    p.add_argument("--old-commit", default="377cbc7")
    p.add_argument("--no-old", action="store_true")
    p.add_argument("--tmux", action="store_true",
                   help="issue 22: the real program through tmux, guard on, busy processes")
    p.add_argument("--busy", type=int, default=2, help="busy processes beside it (--tmux)")
    p.add_argument("--peer", default="5dbf145", help="the code before the guard (--tmux)")
    p.add_argument("--rounds", type=int, default=2, help="guard/peer alternations (--tmux)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--size", type=int, help=argparse.SUPPRESS)
    p.add_argument("--store", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args)
        return
    if args.tmux:
        main_tmux(args)
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench-tui-") as d:
        tmp = Path(d)
        old = None if args.no_old else _old_tree(args.old_commit, tmp)
        try:
            print(f"key → frame showing 'recorded #id' (Textual, headless 80×24), median of "
                  f"{args.presses} labels (old code: {args.old_presses}); target < 50 ms;\n"
                  f"'pilot': the same through pilot.press, which sleeps in 20 ms steps until "
                  f"the app is idle (its floor is ~40 ms)\n")
            print(f"{'trials':>8}  {'now':>8} {'max':>6} {'pilot':>6} {'start':>6}   "
                  f"{'before #13':>10} {'max':>6} {'pilot':>6}   ratio")
            for n in sizes:
                new = run_side(n, args.presses, tmp, None, "new")
                line = (f"{n:>8}  {new['median_ms']:>5.1f} ms {new['max_ms']:>6.0f} "
                        f"{new['pilot_ms']:>6.0f} {new['start_s']:>5.1f}s")
                if old is not None:
                    was = run_side(n, args.old_presses, tmp, old, "old")
                    assert "/old/" in was["module"], was["module"]
                    line += (f"   {was['median_ms']:>7.1f} ms {was['max_ms']:>6.0f} "
                             f"{was['pilot_ms']:>6.0f}   {was['median_ms'] / new['median_ms']:>5.1f}×")
                verdict = "ok" if new["median_ms"] < 50 else "ABOVE TARGET"
                print(line + f"   {verdict}", flush=True)
            if old is None:
                print("\nbefore issue 13 (measured earlier, same machine class): 37–40 ms "
                      "empty, 60 ms at 758, 124–218 ms at 9 600, ~3.6 s at 300 000")
        finally:
            if old is not None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(tmp / "old")], capture_output=True)


if __name__ == "__main__":
    main()
