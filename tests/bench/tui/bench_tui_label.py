"""Benchmark: key press → "recorded #id" in the labelling TUI, by store size.

Run: .venv/bin/python tests/bench/tui/bench_tui_label.py [--sizes 0,10000,300000] [--presses 30]
     [--old-commit 377cbc7 | --no-old]
     .venv/bin/python tests/bench/tui/bench_tui_label.py --tmux [--sizes 300000] [--busy 2]

``--tmux`` (issue 22): the real program in a tmux terminal (80×24) on a store of that many
trials, with ``--busy`` busy-looping processes beside it (a comma list: ``--busy 0,2``), the
key guard on; each key a ``send-keys`` through one tmux control-mode client that also reads
the pane's output: the time until it holds ``recorded #<new id>`` is key→recorded; beside it,
in the same run and terminal, the floor: a word echoed by ``cat``. ``--trace`` splits each
label into phases. See ``tmux/bench_tui_tmux.py``.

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

ROOT = Path(__file__).resolve().parents[3]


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
    """The tree of ``commit`` (``git archive``: no worktree, nothing in the repository
    changes) and a folder that imports it as ``graspaff``."""
    tree = tmp / "old"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", commit],
                             capture_output=True)
    if archive.returncode != 0:
        print(f"(old code not measured: git archive failed: {archive.stderr.decode().strip()})")
        return None
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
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
    p.add_argument("--busy", default="2",
                   help="busy processes beside it, a comma list of levels (--tmux)")
    p.add_argument("--trace", action="store_true",
                   help="split each label into phases (tests/bench/tui/tui_trace.py) (--tmux)")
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
        from bench_tui_tmux import main_tmux
        main_tmux(args, fill)
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench-tui-") as d:
        tmp = Path(d)
        old = None if args.no_old else _old_tree(args.old_commit, tmp)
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


if __name__ == "__main__":
    main()
