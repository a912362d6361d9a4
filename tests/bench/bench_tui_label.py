"""Benchmark: key press → "recorded #id" in the labelling TUI, by store size.

Run: .venv/bin/python tests/bench/bench_tui_label.py [--sizes 0,10000,300000] [--presses 30]
     [--old-commit 377cbc7 | --no-old]
     .venv/bin/python tests/bench/bench_tui_label.py --tmux [--sizes 300000] [--busy 2]

``--tmux`` (issue 22): the real program in a tmux terminal (80×24) on a store of that many
trials, with ``--busy`` busy-looping processes beside it, the key guard on (defaults: the
window 0.4 s, auto-repeat 0.7 s): keys ``1``/``2``/``3`` in turn, 0.8 s apart (each trial
seen for the window), one ``tmux send-keys`` each; the time until ``capture-pane`` shows
``recorded #<new id>`` is key→recorded. Median, p95 and max; beside it, in the same run and
terminal, the floor of that loop: a key echoed by ``cat`` until it is on screen.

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
    shown: list[float] = []  # when a frame went to the (headless) terminal
    real_display = app._display

    def display(screen, renderable):
        shown.append(time.perf_counter())
        real_display(screen, renderable)
    app._display = display
    lat, via_pilot = [], []
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        status = app.label_screen.query_one("#status")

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
            while not text().startswith(want):
                await asyncio.sleep(0.0005)
            handled = time.perf_counter()
            while not shown or shown[-1] < handled:
                await asyncio.sleep(0.0005)
            lat.append(shown[-1] - t0)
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


def tmux_side(size: int, presses: int, busy: int, tmp: Path) -> dict:
    """key→recorded through tmux at ``size`` stored trials, ``busy`` busy processes beside."""
    import shutil
    if shutil.which("tmux") is None:
        raise SystemExit("--tmux needs tmux")
    store = tmp / f"tmux-{size}.sqlite"
    t0 = time.perf_counter()
    fill(store, size)
    fill_s = time.perf_counter() - t0
    sock = str(tmp / "tmux.sock")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        _tmux(sock, "new-session", "-d", "-s", "b", "-x", "80", "-y", "24")
        # The floor: tmux, send-keys and capture-pane polling around a program that only echoes.
        _tmux(sock, "respawn-pane", "-k", "-t", "b", "env -u COLUMNS -u LINES cat")
        time.sleep(0.5)
        floor = []
        for k in range(presses):
            word = f"w{k}x"
            t = time.perf_counter()
            _tmux(sock, "send-keys", "-t", "b", word)
            floor.append(_until(sock, word) - t)
            _tmux(sock, "send-keys", "-t", "b", "Enter")  # short lines: no wrap
        argv = [sys.executable, "-m", "graspaff", "tui", "--store", str(store), "--operator",
                "bench", "--table", str(tmp / "none.msgpack")]
        _tmux(sock, "respawn-pane", "-k", "-t", "b", "env -u COLUMNS -u LINES " +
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
            t = time.perf_counter()
            _tmux(sock, "send-keys", "-t", "b", "123"[k % 3])
            lat.append(_until(sock, rf"recorded #{before + 1}\b") - t)
        db.close()
    finally:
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
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"key → 'recorded #id' on a tmux screen (80×24), guard on, {args.busy} busy "
          f"processes, {args.presses} labels per size; floor: the same loop echoing a key "
          f"through cat; target: median < 60 ms\n")
    print(f"{'trials':>8}  {'median':>7} {'p95':>6} {'min':>6} {'max':>6}   {'floor':>6} "
          f"{'p95':>6}   {'start':>6}   ratio")
    with tempfile.TemporaryDirectory(prefix="bench-tui-tmux-") as d:
        for n in sizes:
            r = tmux_side(n, args.presses, args.busy, Path(d))
            verdict = "ok" if r["median_ms"] < 60 else "ABOVE TARGET"
            print(f"{n:>8}  {r['median_ms']:>4.0f} ms {r['p95_ms']:>6.0f} {r['min_ms']:>6.0f} "
                  f"{r['max_ms']:>6.0f}   {r['floor_median_ms']:>6.0f} {r['floor_p95_ms']:>6.0f}"
                  f"   {r['start_s']:>5.1f}s   {r['median_ms'] / r['floor_median_ms']:>4.1f}× "
                  f"floor   {verdict}", flush=True)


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
